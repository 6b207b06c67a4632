"""Stage I+ (the data flywheel, issue #23 item 4): the round-1 training store, Stage 0 ∪ D^succ.

Why a store of its own: the round-1 Base and +Comp nflows must be trained exactly like round 0's
(`ragrasp.models.training.train_model`: same config, seed, schedule and object split) so that the only
difference is the data. train_model reads one grasp store, so the union is materialised once as a
store: every *training* scene's shard holds its Stage 0 grasps followed by its D^succ grasps (the
model-generated successes of Stage I, source ``model``). The held-out scenes' Stage 0 shards are
copied unchanged, for the validation-loss curve only (round 0 logs the same one); no held-out
object ever gets a D^succ grasp, and a D^succ holding any scene outside the training split is refused
before anything is written (it would put held-out or test data into training).

The data key (`training_cache_key` of the default config over the training scenes, the formula the
learning stage's split uses) changes with every grasp that changes, so the round-1 training tasks'
cache keys and run folders do too.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from ragrasp.atomic import publish_dir, write_text
from ragrasp.dataset.describe import generator_info, write_description
from ragrasp.dataset.shard import Rejections, ShardData
from ragrasp.dataset.store import list_shards, read_shard, write_shard
from ragrasp.models.data import training_cache_key
from ragrasp.models.train_config import TrainConfig

__all__ = ["RoundData", "SUMMARY_NAME", "merge_shards", "stage1_yield", "union_store", "write_round_report"]

#: The union store's record of what it holds (per training scene: Stage 0 / D^succ valid grasps).
SUMMARY_NAME = "round1_data.json"


@dataclass(frozen=True)
class RoundData:
    """The round-1 training store: where, its data key, the split (round 0's) and the grasp counts
    (valid grasps of the training scenes: from Stage 0, from D^succ, and in the store)."""

    root: Path
    data_key: str
    train_scenes: tuple[str, ...]
    val_scenes: tuple[str, ...]
    n_stage0: int
    n_dsucc: int
    n_train: int


def _object(scene_id: str) -> str:
    return scene_id.split("/")[0]


def merge_shards(base: ShardData, extra: ShardData | None) -> ShardData:
    """``base``'s grasps followed by ``extra``'s (same scene), verdicts and metrics kept per grasp;
    rejected records are not copied (a training store holds grasps only)."""
    if extra is None:
        attrs = {"stage": "flywheel", "parts": {"stage0": len(base), "dsucc": 0}}
        return dataclasses.replace(base, rejected=Rejections(), attrs=attrs)
    if extra.scene_id != base.scene_id:
        raise ValueError(f"merge_shards: {extra.scene_id} is not {base.scene_id}")
    cat = lambda k: np.concatenate([getattr(base, k), getattr(extra, k)])  # noqa: E731
    arrays = {k: cat(k) for k in ("pregrasp", "grasp", "squeeze", "type_id", "record_id", "source", "evaluated",
                                  "success", "source_success", "fail_stage")}  # fmt: skip
    metrics = {k: np.concatenate([base.metrics[k], extra.metrics[k]]) for k in base.metrics}
    attrs = {"stage": "flywheel", "parts": {"stage0": len(base), "dsucc": len(extra)}}
    return ShardData(base.object_id, base.scale, metrics=metrics, attrs=attrs, **arrays)


def union_store(dataset_root: str | os.PathLike, succ_root: str | os.PathLike, train_scenes, val_scenes,
                out_root: str | os.PathLike) -> RoundData:  # fmt: skip
    """Write the round-1 store at ``out_root`` (replaced atomically as a whole): training scenes =
    Stage 0 ∪ D^succ, validation scenes = Stage 0 as is; plus `SUMMARY_NAME`. ValueError, before any
    write, when the split overlaps or D^succ holds a scene outside ``train_scenes``."""
    train, val = sorted(train_scenes), sorted(val_scenes)
    shared = {_object(s) for s in train} & {_object(s) for s in val}
    if shared:
        raise ValueError(f"flywheel: objects {sorted(shared)[:3]} are both training and held-out objects")
    succ = list_shards(succ_root)
    stray = sorted(set(succ) - set(train))
    if stray:
        raise ValueError(f"flywheel: D^succ {succ_root} holds {len(stray)} scene(s) outside the training split "
                         f"(e.g. {stray[0]!r}); round 1 trains on training scenes only")  # fmt: skip
    out = Path(out_root)
    rows: list[dict] = []

    def build(tmp: Path) -> None:
        have = set(succ)
        for sid in train:
            base = read_shard(dataset_root, sid)
            extra = read_shard(succ_root, sid) if sid in have else None
            write_shard(tmp, merge_shards(base, extra))
            rows.append({"scene_id": sid, "stage0": int(base.valid_mask().sum()),
                         "dsucc": int(extra.valid_mask().sum()) if extra is not None else 0})  # fmt: skip
        for sid in val:
            write_shard(tmp, read_shard(dataset_root, sid))
        write_description(tmp, generator_info("flywheel", {"stage0_root": str(dataset_root), "succ_root": str(succ_root),
                                                           "train_scenes": len(train), "val_scenes": len(val)}))  # fmt: skip

    publish_dir(out, build, overwrite=True, is_complete=lambda: False)
    n0, n1 = sum(r["stage0"] for r in rows), sum(r["dsucc"] for r in rows)
    data = RoundData(out, training_cache_key(TrainConfig(), out, train), tuple(train), tuple(val), n0, n1, n0 + n1)
    summary = {**{k: v for k, v in dataclasses.asdict(data).items() if k != "root"}, "scenes": rows,
               "stage0_root": str(dataset_root), "succ_root": str(succ_root)}  # fmt: skip
    write_text(json.dumps(summary, indent=1) + "\n", out / SUMMARY_NAME)
    return data


def stage1_yield(ledger_path: str | os.PathLike) -> dict:
    """Stage I's yield from its attempt ledger: evaluated attempts, successes and their share (%)."""
    t = pq.read_table(ledger_path, columns=["n_evaluated", "n_success"]).to_pydict()
    n, k = int(sum(t["n_evaluated"])), int(sum(t["n_success"]))
    return {"evaluated": n, "successes": k, "yield_pct": 100.0 * k / n if n else float("nan")}


def write_round_report(data: RoundData, ledger0: str | os.PathLike, ledger1: str | os.PathLike,
                       out_dir: str | os.PathLike) -> dict:  # fmt: skip
    """``flywheel.json`` / ``flywheel.md`` in ``out_dir``: what round 1 trained on (valid grasps of the
    training scenes from Stage 0 and from D^succ) and Stage I's yield with the round-0 and the round-1
    +Comp model, the figures that say whether the second round produced more successes."""
    out_dir = Path(out_dir)
    y0, y1 = stage1_yield(ledger0), stage1_yield(ledger1)
    summary = {"train_scenes": len(data.train_scenes), "n_stage0": data.n_stage0, "n_dsucc": data.n_dsucc,
               "n_train": data.n_train, "data_key": data.data_key, "stage1_round0": y0, "stage1_round1": y1}  # fmt: skip
    write_text(json.dumps(summary, indent=1) + "\n", out_dir / "flywheel.json")
    pct = lambda y: f"{y['yield_pct']:.1f} % ({y['successes']} of {y['evaluated']})"  # noqa: E731
    md = ["## Stage I+ (flywheel): round-1 data and Stage I yield", "",
          f"Round 1 trains on {data.n_train} valid grasps of the {len(data.train_scenes)} training scenes: "
          f"{data.n_stage0} from Stage 0 and {data.n_dsucc} model-generated successes (D^succ).", "",
          "| Stage I with | yield (successes / evaluated attempts) |", "|---|---|",
          f"| round-0 +Comp model (D^succ) | {pct(y0)} |", f"| round-1 +Comp model (D^succ₁) | {pct(y1)} |", ""]  # fmt: skip
    write_text("\n".join(md), out_dir / "flywheel.md")
    return summary
