"""Our evaluator's verdicts on stored grasps, written back the way Stage 0 shards hold them.

Why: an imported store (or any store with grasps our evaluator never judged) must become training
data with the right success rates. Stage 0 keeps a validated grasp as a stored grasp (evaluated,
success, its metrics) and files every evaluator failure as a rejected attempt (``rejected.stage =
'evaluator'``, reason = the fail stage), which the manifest counts in ``n_evaluated``; so a store
validated here is indistinguishable downstream (split, training, retrieval bank, DAS prior) from a
Stage 0 store. Each grasp is evaluated at most once: already-evaluated grasps are left alone, so a
re-run evaluates nothing and a sampled run (``n``) can be topped up later. The failing pose leaves
the store (as in Stage 0); its record id names the source file it came from.

Shards are rewritten atomically (`write_shard(..., overwrite=True)`), one at a time, and the
manifest is rebuilt at the end; an interrupted run loses no verdict already written.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pyarrow as pa

from ragrasp.dataset.describe import write_description
from ragrasp.dataset.manifest import EVALUATOR_STAGE
from ragrasp.dataset.schema import METRIC_FIELDS
from ragrasp.dataset.shard import Rejections, ShardData
from ragrasp.dataset.store import list_shards, read_shard, write_shard
from ragrasp.errors import StoreError

__all__ = ["ShardVerdicts", "StoreEvaluation", "apply_verdicts", "evaluate_shard", "evaluate_store", "evaluate_store_objects",
           "pending"]


def pending(data: ShardData) -> np.ndarray:
    """Indices of the grasps our evaluator has not judged yet."""
    return np.flatnonzero(~data.evaluated)


def _take(data: ShardData, idx: np.ndarray) -> ShardData:
    """The grasps `idx` of `data` (rejections and attrs kept)."""
    return replace(data, pregrasp=data.pregrasp[idx], grasp=data.grasp[idx], squeeze=data.squeeze[idx],
                   type_id=data.type_id[idx], record_id=data.record_id[idx], source=data.source[idx],
                   evaluated=data.evaluated[idx], success=data.success[idx], source_success=data.source_success[idx],
                   fail_stage=data.fail_stage[idx], metrics={k: v[idx] for k, v in data.metrics.items()})  # fmt: skip


def apply_verdicts(data: ShardData, index: np.ndarray, table: pa.Table) -> ShardData:
    """`data` with the evaluator rows `table` (one per grasp of `index`, same order) applied:
    successes stay (evaluated, metrics), failures become ``evaluator`` rejections (reason = fail stage)."""
    index = np.asarray(index, dtype=int)
    if table.num_rows != len(index):
        raise StoreError(f"shard {data.scene_id}: {table.num_rows} evaluator rows for {len(index)} grasps")
    rid = np.asarray(table.column("record_id").to_pylist(), dtype=str) if "record_id" in table.column_names else None
    if rid is not None and len(rid) and not np.array_equal(rid, data.record_id[index]):
        raise StoreError(f"shard {data.scene_id}: evaluator rows are not in the order of the grasps they judge")
    ok = np.asarray(table.column("success").to_pylist(), dtype=bool)
    stage = [s or "" for s in table.column("fail_stage").to_pylist()]
    evaluated, success = data.evaluated.copy(), data.success.copy()
    evaluated[index], success[index] = True, ok
    fail_stage = data.fail_stage.tolist()
    for i, s in zip(index, stage):
        fail_stage[i] = s
    metrics = {k: v.copy() for k, v in data.metrics.items()}
    for k in METRIC_FIELDS:
        metrics[k][index] = table.column(k).to_numpy(zero_copy_only=False)
    failed = index[~ok]
    rows = [{"record_id": str(data.record_id[i]), "type_id": int(data.type_id[i]), "stage": EVALUATOR_STAGE,
             "reason": fail_stage[i] or "failed",
             "detail": f"source {data.source[i]}, source_success {int(data.source_success[i])}"}
            for i in failed]  # fmt: skip
    old = data.rejected
    rejected = Rejections(np.r_[old.record_id, [r["record_id"] for r in rows]],
                          np.r_[old.type_id, [r["type_id"] for r in rows]].astype(np.int16),
                          np.r_[old.stage, [r["stage"] for r in rows]], np.r_[old.reason, [r["reason"] for r in rows]],
                          np.r_[old.detail, [r["detail"] for r in rows]])  # fmt: skip
    attrs = dict(data.attrs)
    meta = table.schema.metadata or {}
    if b"protocol_hash" in meta:
        attrs["protocol_hash"] = meta[b"protocol_hash"].decode()
    out = replace(data, evaluated=evaluated, success=success, fail_stage=np.array(fail_stage, dtype=object),
                  metrics=metrics, rejected=rejected, attrs=attrs)  # fmt: skip
    return _take(out, np.setdiff1d(np.arange(len(data)), failed))  # `replace` re-runs the shard's checks


@dataclass(frozen=True)
class ShardVerdicts:
    """What evaluating one shard did: grasps judged now, how many passed, agreement with the source."""

    scene_id: str
    n_grasps: int  # grasps in the shard before
    n_judged: int  # judged now
    n_success: int
    n_flagged: int  # judged now and carrying a source flag (1 / 0)
    n_agree: int
    results: pa.Table | None = None


def evaluate_shard(data: ShardData, lookup, protocol=None, *, index: np.ndarray | None = None, workers: int = 1,
                   executor=None) -> tuple[ShardData, ShardVerdicts]:  # fmt: skip
    """Evaluate the grasps `index` of `data` (default: every pending one) and apply the verdicts."""
    idx = pending(data) if index is None else np.asarray(index, dtype=int)
    idx = idx[~data.evaluated[idx]]
    if not len(idx):
        return data, ShardVerdicts(data.scene_id, len(data), 0, 0, 0, 0)
    from ragrasp.sim.evaluator import evaluate_grasp_set  # MuJoCo only when something is judged

    table = evaluate_grasp_set(data.to_grasp_set(idx), lookup, protocol, workers=workers, executor=executor)
    ok = np.asarray(table.column("success").to_pylist(), dtype=bool)
    flags = data.source_success[idx]
    flagged = flags >= 0
    agree = int((ok[flagged] == (flags[flagged] == 1)).sum())
    return apply_verdicts(data, idx, table), ShardVerdicts(data.scene_id, len(data), len(idx), int(ok.sum()),
                                                          int(flagged.sum()), agree, table)  # fmt: skip


@dataclass
class StoreEvaluation:
    """Verdicts of one `evaluate_store` call over a dataset root."""

    root: Path
    n_total: int = 0  # stored grasps before
    n_already: int = 0  # already judged before (left alone)
    shards: list[ShardVerdicts] = field(default_factory=list)

    @property
    def n_judged(self) -> int:
        return sum(s.n_judged for s in self.shards)

    @property
    def n_success(self) -> int:
        return sum(s.n_success for s in self.shards)

    def results(self) -> pa.Table | None:
        tables = [s.results for s in self.shards if s.results is not None]
        return pa.concat_tables(tables) if tables else None

    def line(self) -> str:
        """One line: judged now (of how many), passed, agreement with the source's flags, already judged."""
        n, ok = self.n_judged, self.n_success
        flagged = sum(s.n_flagged for s in self.shards)
        agree = sum(s.n_agree for s in self.shards)
        rate = f"{ok / n:.1%}" if n else "n/a"
        agreement = (f"agreement with the source's success flags {agree / flagged:.1%} ({agree}/{flagged})"
                     if flagged else "no source success flags to compare")  # fmt: skip
        return (f"evaluated {n} of {self.n_total} stored grasps in {len(self.shards)} shards: {ok} pass ({rate}), "
                f"{n - ok} filed as rejected attempts (stage {EVALUATOR_STAGE!r}); {agreement}; {self.n_already} "
                f"already evaluated, left alone; verdicts written under {self.root}")  # fmt: skip


def _sample(counts: list[int], n: int | None, seed: int) -> list[np.ndarray]:
    """Per shard, which of its pending grasps to judge: all, or a seeded sample of `n` over the store."""
    if n is None or n >= sum(counts):
        return [np.arange(c) for c in counts]
    pick = np.sort(np.random.default_rng(seed).choice(sum(counts), size=n, replace=False))
    edges = np.cumsum([0, *counts])
    return [pick[(pick >= a) & (pick < b)] - a for a, b in zip(edges[:-1], edges[1:])]


def evaluate_store(root: str | os.PathLike, lookup, protocol=None, *, n: int | None = None, seed: int = 0,
                   scene_ids: Iterable[str] | None = None, workers: int = 1,
                   on_shard: Callable[[ShardVerdicts], None] | None = None,
                   update_manifest: bool = True) -> StoreEvaluation:  # fmt: skip
    """Judge the pending grasps of every complete shard under `root` (or `scene_ids`) and write the
    verdicts back; `n`: a seeded sample of `n` pending grasps over the whole store instead of all.

    `lookup(object_id, scale)` gives the object (e.g. `ObjectSet.get`); an unknown object fails
    before any simulation. Raises StoreError for a root without complete shards. `update_manifest`
    False leaves the manifest and the store's description (`ragrasp.dataset.describe`) to the caller (a fan-out of one call per shard builds it once, after)."""
    root = Path(root)
    sids = list_shards(root) if scene_ids is None else list(scene_ids)
    if not sids:
        raise StoreError(f"{root}: no complete grasp shard under {root / 'shards'} to evaluate")
    shards = [read_shard(root, sid) for sid in sids]
    for s in shards:  # unknown objects first: nothing is simulated or written for a store we cannot judge
        lookup(s.object_id, s.scale)
    report = StoreEvaluation(root, sum(len(s) for s in shards), sum(int(s.evaluated.sum()) for s in shards))
    todo = [pending(s) for s in shards]
    picks = _sample([len(t) for t in todo], n, seed)
    executor = None
    if workers > 1 and sum(len(p) for p in picks):
        from ragrasp.sim.evaluator import worker_pool

        executor = worker_pool(workers)
    try:
        for data, idx, pick in zip(shards, todo, picks):
            new, verdicts = evaluate_shard(data, lookup, protocol, index=idx[pick], workers=workers, executor=executor)
            if verdicts.n_judged:
                write_shard(root, new, overwrite=True)
            report.shards.append(verdicts)
            if on_shard is not None:
                on_shard(verdicts)
    finally:
        if executor is not None:
            executor.shutdown()
    if update_manifest:
        write_description(root)  # manifest + description; the generator stays the one that wrote the grasps
    return report


def evaluate_store_objects(root: str | os.PathLike, objects_cfg, protocol=None, *, n: int | None = None, seed: int = 0,
                           scene_ids: Iterable[str] | None = None, workers: int = 1,
                           on_shard: Callable[[ShardVerdicts], None] | None = None) -> StoreEvaluation:  # fmt: skip
    """`evaluate_store` against a profile's object set (`ObjectSetConfig`): every shard's (object id,
    scale) is matched to a scene first (`ragrasp.dataset.object_match`: one error naming every
    unmatched id and its expected mesh file), then the set is built and the store judged."""
    from ragrasp.dataset.object_match import check_scenes
    from ragrasp.dataset.zarr_io import open_shard
    from ragrasp.dataset.store import shard_dir
    from ragrasp.objects.library import build_object_set

    root = Path(root)
    sids = list_shards(root) if scene_ids is None else list(scene_ids)
    if not sids:
        raise StoreError(f"{root}: no complete grasp shard under {root / 'shards'} to evaluate")
    pairs = []
    for sid in sids:
        attrs = open_shard(shard_dir(root, sid))[1]
        pairs.append((str(attrs["object_id"]), float(attrs["scale"])))
    check_scenes(pairs, objects_cfg, root)
    objects = build_object_set(objects_cfg)
    return evaluate_store(root, objects.get, protocol, n=n, seed=seed, scene_ids=sids, workers=workers,
                          on_shard=on_shard)  # fmt: skip
