"""Stage 0: the typed grasp synthesizer ("Dexonomy-lite", specs/grasp_synthesis.md §3.2).

Per object x scale scene and grasp type, `n_inits` attempts run through the stages

    fit -> refine -> contact_groups -> qp -> pregrasp -> label -> evaluator

1. fit: surface points x 8 rolls x template variants are fitted rigidly onto the object's
   analytic SDF (`fit.py`); inits passing the 3.2 cm / 32 deg / skeleton-collision filters are
   thinned to `n_inits` by farthest-point sampling over their object-frame contacts (missing
   ones are rejected here with the dominant filter as reason);
2. refine: MuJoCo contact springs with the object pinned (`refine.py`); rejected on joint limits
   (more than `joint_tol` past them; within it the pose is settled again with the joints held
   inside their ranges (`refine.settle`), so every stored grasp lies inside the hand's limits) and
   on hand-object or hand-hand penetration, read
   in the test scene at the (clipped) grasp pose;
3. contact_groups: the actual MuJoCo contacts (|dist| < 2 mm) at the grasp pose in the test
   scene must cover every required group of the type (`labels.py`), else the label is dropped;
4. qp: the contact-force QP on those contacts (mu 0.6 / 0.02) must close (`qp.py`);
5. squeeze = grasp + J^T (s f_QP) / (kp rowsum) + the gap-closing offset (`squeeze.py`; s = 20,
   measured: s = 10 validated 87 of 193 evaluated candidates on a 10-scene subset, s = 20 142);
   pregrasp by inflated margin with >= 2 cm clearance (`pregrasp.py`);
6. label: the evaluator's approach (pre-grasp -> grasp -> squeeze) is run once in the test scene
   and the contacts that carry load (> `label_force` N) at the squeezed state must satisfy the
   type's rule, required *and* forbidden zones (`type_rules.py`: no palm in a pinch, tips for
   Tripod, pads for Prismatic, ...); a power grasp that fails gets one more try with a squeeze
   whose wrist presses the palm in (`palm_push`), and the squeeze that passed is the one stored;
   else the attempt is rejected, never relabelled;
7. evaluator: the foundation's judge (`evaluate_grasp_set`, 1 worker); only successes are kept.
   Every validated grasp also records which *other* types' rules its loaded contacts satisfy
   (`SynthesisResult.also_satisfies`, the yield report's overlap table).

Every rejected attempt is a row (type_id, stage, reason); the result is deterministic per seed.
The stages themselves live in `stages.py` (one function each); this module only walks them and
lets the `Ledger` (`ledger.py`) own the counts, wall times and rejections.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from ragrasp.dataset.schema import TYPE_NAMES
from ragrasp.objects.asset import ObjectAsset
from ragrasp.sim.grasp_set import GraspSet
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.synthesis.config import SynthesisConfig
from ragrasp.synthesis.ledger import Ledger
from ragrasp.synthesis.stages import CANDIDATE_STAGES, Candidate, SynthesisContext, evaluate_candidates, fit_candidates
from ragrasp.synthesis.templates import DEFAULT_TYPES, templates_for

__all__ = ["STAGES", "SynthesisResult", "synthesize_scene", "type_name"]

STAGES: tuple[str, ...] = ("fit", *(name for name, _ in CANDIDATE_STAGES), "evaluator")


@dataclass
class SynthesisResult:
    """Validated grasps of one scene, their types and metrics, and every rejected attempt."""

    scene_id: str
    grasps: GraspSet  # validated only (pregrasp / grasp / squeeze)
    type_ids: np.ndarray  # (N,) Dexonomy type id per validated grasp
    variants: np.ndarray  # (N,) template variant key per validated grasp
    metrics: pa.Table  # evaluator rows of the validated grasps (+ type_id)
    rejections: pa.Table  # one row per rejected attempt: REJECTION_COLUMNS
    attempts: dict[int, int]  # type -> attempts
    passed: dict[int, dict[str, int]]  # type -> stage -> attempts that passed it
    seconds: dict[str, float]  # wall time per stage
    evaluated: GraspSet | None = None  # every candidate that reached the evaluator
    evaluated_types: np.ndarray | None = None  # (M,) their type ids
    evaluated_metrics: pa.Table | None = None  # the full evaluator table (successes and failures)
    also_satisfies: list[tuple[int, ...]] = field(default_factory=list)  # per validated grasp: every type
    #   whose label rule its loaded contacts satisfy (its own type included)
    type_seconds: dict[int, dict[str, float]] = field(default_factory=dict)  # type -> stage -> wall time
    #   (the batched evaluator's time shared out by each type's simulation steps)

    def __len__(self) -> int:
        return len(self.type_ids)


def synthesize_scene(
    asset: ObjectAsset,
    types: tuple[int, ...] | list[int] = DEFAULT_TYPES,
    n_inits: int = 8,
    seed: int = 0,
    protocol: EvalProtocol | None = None,
    config: SynthesisConfig | None = None,
) -> SynthesisResult:
    """Synthesize and validate typed grasps for one object x scale scene (module docstring)."""
    protocol = protocol or EvalProtocol()
    cfg = config or SynthesisConfig()
    types = tuple(dict.fromkeys(int(t) for t in types))
    for tid in types:
        templates_for(tid)  # unknown types fail before any work, naming the authored ones
    if cfg.blas_threads is None:
        return _synthesize(asset, types, n_inits, seed, protocol, cfg)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=cfg.blas_threads, user_api="blas"):
        return _synthesize(asset, types, n_inits, seed, protocol, cfg)


def _synthesize(asset: ObjectAsset, types: tuple[int, ...], n_inits: int, seed: int, protocol: EvalProtocol,
                cfg: SynthesisConfig) -> SynthesisResult:  # fmt: skip
    ctx = SynthesisContext.build(asset, cfg, protocol, seed)
    ledger = Ledger(asset.scene_id, STAGES)
    survivors: list[Candidate] = []
    for tid in types:
        ledger.open_type(tid, n_inits)
        with ledger.timed("fit", tid):
            cands, reason = fit_candidates(tid, n_inits, ctx)
        ledger.passes(tid, "fit", len(cands))
        for k in range(len(cands), n_inits):
            ledger.reject(tid, k, "fit", reason)
        for c in cands:
            survivors.extend(_run_stages(c, ctx, ledger))
    with ledger.timed("evaluator"):
        result = _result(asset, ctx, ledger, survivors)
    if result.evaluated_metrics is not None:
        # the batched evaluator's time, shared out by each type's simulation steps
        steps = result.evaluated_metrics.column("steps").to_pylist()
        weights: dict[int, float] = {}
        for t, n in zip(result.evaluated_types.tolist(), steps):
            weights[int(t)] = weights.get(int(t), 0.0) + float(n)
        ledger.share("evaluator", weights)
    result.seconds, result.type_seconds = dict(ledger.seconds), {t: dict(v) for t, v in ledger.type_seconds.items()}
    return result


def _run_stages(c: Candidate, ctx: SynthesisContext, ledger: Ledger) -> list[Candidate]:
    """Walk one candidate through `CANDIDATE_STAGES`; [] once a stage rejects it."""
    for name, stage in CANDIDATE_STAGES:
        with ledger.timed(name, c.type_id):
            out = stage(c, ctx)
        if not ledger.record(c.type_id, c.attempt, name, out):
            return []
        c = out
    return [c]


def _result(asset: ObjectAsset, ctx: SynthesisContext, ledger: Ledger, survivors: list[Candidate]) -> SynthesisResult:
    """Evaluate the survivors (one batched call) and assemble the scene's result from the ledger."""
    sid = asset.scene_id
    if not survivors:
        empty = GraspSet(np.zeros(0, str), np.zeros(0), np.zeros((0, 29)), np.zeros((0, 29)), np.zeros((0, 29)))
        metrics = pa.table({"record_id": pa.array([], pa.string()), "success": pa.array([], pa.bool_()),
                            "type_id": pa.array([], pa.int64())})  # fmt: skip
        return SynthesisResult(sid, empty, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=str), metrics,
                               ledger.rejection_table(), ledger.attempts, ledger.passed, ledger.seconds)  # fmt: skip
    cand, table, verdicts = evaluate_candidates(survivors, ctx)
    keep = [i for i, (c, v) in enumerate(zip(survivors, verdicts)) if ledger.record(c.type_id, c.attempt, "evaluator", v)]
    idx = np.array(keep, dtype=int)
    type_ids = np.array([survivors[i].type_id for i in keep], dtype=np.int64)
    metrics = table.take(pa.array(idx, pa.int64())).append_column("type_id", pa.array(type_ids, pa.int64()))
    variants = np.array([survivors[i].variant for i in keep], dtype=str)
    return SynthesisResult(sid, cand.subset(idx), type_ids, variants, metrics, ledger.rejection_table(),
                           ledger.attempts, ledger.passed, ledger.seconds, cand, np.array([c.type_id for c in survivors], dtype=np.int64),
                           table, [survivors[i].satisfies for i in keep])  # fmt: skip


def type_name(type_id: int) -> str:
    return TYPE_NAMES[int(type_id)]
