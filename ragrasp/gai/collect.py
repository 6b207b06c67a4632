"""Stage I (paper eqs. 6-8): the model-generated success set D^succ and its attempt ledger.

For one training scene: the +Comp flow generates ``n_pred`` grasps per grasp type (each the top
``n_pred`` of ``n_pred * candidates_factor`` candidates by likelihood: the same way the deployed model
samples, so D^succ holds what the inference model actually produces), *every* one is simulated with
the MuJoCo evaluator, and the successes become the scene's shard in the D^succ dataset root
(source ``model``, in the model's rank order). The failures are kept as the shard's rejected attempts
(stage = the evaluator's failing stage), and the shard's ``ledger`` attribute holds, per type,
``n_generated`` / ``n_evaluated`` / ``n_success``: the denominators the type selector (Stage II)
needs are *all evaluated attempts*, not only the stored successes.

The loop is Stage 0's, reused rather than copied: the evaluator stage (`ragrasp.synthesis.stages.judge`),
the attempt `Ledger` (stages ``generate`` -> ``eval``; its counts are the ledger rows, its rejections
the shard's rejected rows) and the store's shard writer. A scene whose shard is complete is left
alone (a rerun resumes); `read_ledger` gathers the ledger rows
of every shard into one table (the contract of `ragrasp.das`).
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pyarrow as pa
import torch

from ragrasp.dataset.manifest import EVALUATOR_STAGE
from ragrasp.dataset.schema import type_folder
from ragrasp.dataset.shard import make_shard
from ragrasp.dataset.store import is_complete, list_shards, read_shard, write_shard
from ragrasp.gai.conditioning import SceneClouds
from ragrasp.gai.config import Stage1Config
from ragrasp.seeds import derive_seed
from ragrasp.sim.grasp_set import GraspSet
from ragrasp.synthesis.ledger import Ledger, Rejection
from ragrasp.synthesis.stages import judge

__all__ = ["LEDGER_COLUMNS", "collect_scene", "ledger_table", "read_ledger"]

LEDGER_COLUMNS = ("scene_id", "object_id", "scale", "type_id", "n_generated", "n_evaluated", "n_success")
#: Stage I's attempt ledger stages: every generated grasp is evaluated; rejections say ``evaluator``,
#: the stage name Stage 0 and the dataset manifest use, so a manifest over D^succ counts them as evaluated.
STAGE1_STAGES = ("generate", EVALUATOR_STAGE)


def collect_scene(model, tag: str, clouds: SceneClouds, asset, type_ids: Iterable[int], cfg: Stage1Config,
                  succ_root: str | os.PathLike, protocol=None, *, workers: int = 1, overwrite: bool = False) -> list[dict]:  # fmt: skip
    """Generate, evaluate and store one training scene; returns its ledger rows (one per type).

    Shares Stage 0's evaluator stage (`judge`) and attempt `Ledger` (stages ``generate`` -> ``evaluator``);
    the shard goes through the same store writer (`make_shard` / `write_shard`)."""
    sid = asset.scene_id
    if not overwrite and is_complete(succ_root, sid):
        return list(read_shard(succ_root, sid).attrs["ledger"])
    types = tuple(int(t) for t in type_ids)
    if not types:
        raise ValueError(f"collect_scene {sid}: no grasp types to generate")
    gen = [torch.Generator().manual_seed(derive_seed(cfg.seed + 1, sid))]
    out = model.sample(clouds([sid]), torch.tensor([types]), n=cfg.n_pred * cfg.candidates_factor, keep=cfg.n_pred,
                       generator=gen, complete=False)  # fmt: skip
    arrays = out.numpy()  # (1, T, n_pred, ...)
    flat = lambda k: arrays[k][0].reshape(len(types) * cfg.n_pred, -1)  # noqa: E731
    tids = np.repeat(np.asarray(types), cfg.n_pred)
    ranks = np.tile(np.arange(cfg.n_pred), len(types))
    rid = lambda t, r: f"{tag}:{type_folder(t)}:{r:03d}"  # noqa: E731
    rids = np.asarray([rid(t, r) for t, r in zip(tids, ranks)])
    n = len(tids)
    grasps = GraspSet(np.repeat(asset.object_id, n), np.full(n, asset.scale), flat("pregrasp"), flat("grasp"),
                      flat("squeeze"), rids, source=sid)  # fmt: skip
    ledger = Ledger(sid, STAGE1_STAGES)
    for t in types:
        ledger.open_type(t, cfg.n_pred)
        ledger.passes(t, "generate", int((tids == t).sum()))
    table, ok = judge(grasps, asset, protocol, workers)
    for t, r, good, why in zip(tids, ranks, ok, table.column("fail_stage").to_pylist()):
        ledger.record(int(t), int(r), EVALUATOR_STAGE, None if good else Rejection(why or "failed"))
    rows = [{"scene_id": sid, "object_id": asset.object_id, "scale": float(asset.scale), "type_id": t,
             "n_generated": ledger.attempts[t], "n_evaluated": ledger.passed[t]["generate"],
             "n_success": ledger.passed[t][EVALUATOR_STAGE]} for t in types]  # fmt: skip
    keep = np.flatnonzero(ok)
    rejected = [{"record_id": rid(t, k), "type_id": t, "stage": stage, "reason": reason}
                for _, t, k, stage, reason in ledger.rows]  # fmt: skip
    log_prob = arrays["log_prob"][0].reshape(-1)
    shard = make_shard(asset.object_id, asset.scale, flat("pregrasp")[keep], flat("grasp")[keep], flat("squeeze")[keep],
                       tids[keep], source="model", record_id=rids[keep], evaluation=table.take(keep),
                       rejected=rejected,
                       attrs={"model": tag, "stage": "stage1", "ledger": rows, "seed": int(cfg.seed),
                              "n_pred": int(cfg.n_pred), "n_candidates": int(cfg.n_pred * cfg.candidates_factor),
                              "log_prob": [float(log_prob[i]) for i in keep]})  # fmt: skip
    write_shard(succ_root, shard, overwrite=True)
    return rows


def ledger_table(rows: Iterable[dict]) -> pa.Table:
    """The attempt ledger as a table (columns `LEDGER_COLUMNS`), sorted by scene and type."""
    rows = sorted(rows, key=lambda r: (r["scene_id"], r["type_id"]))
    types = {"scale": pa.float64(), "scene_id": pa.string(), "object_id": pa.string()}
    return pa.table({c: pa.array([r[c] for r in rows], type=types.get(c, pa.int64())) for c in LEDGER_COLUMNS})


def read_ledger(succ_root: str | os.PathLike) -> pa.Table:
    """Ledger rows of every complete shard of a D^succ root."""
    rows = [r for sid in list_shards(Path(succ_root)) for r in read_shard(succ_root, sid).attrs.get("ledger", [])]
    return ledger_table(rows)
