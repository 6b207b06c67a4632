"""Stage 0: the typed grasp synthesizer ("Dexonomy-lite", specs/grasp_synthesis.md §3.2).

Per object x scale scene and grasp type, `n_inits` attempts run through the stages

    fit -> refine -> contact_groups -> qp -> pregrasp -> label -> evaluator

1. fit: surface points x 8 rolls x template variants are fitted rigidly onto the object's
   analytic SDF (`fit.py`); inits passing the 3.2 cm / 32 deg / skeleton-collision filters are
   thinned to `n_inits` by farthest-point sampling over their object-frame contacts (missing
   ones are rejected here with the dominant filter as reason);
2. refine: MuJoCo contact springs with the object pinned (`refine.py`); rejected on joint limits
   (more than `joint_tol` past them; within it the joints are clipped onto the range, so every
   stored grasp lies inside the hand's limits) and on hand-object or hand-hand penetration, read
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
   Tripod, pads for Prismatic, ...); else the attempt is rejected, never relabelled;
7. evaluator: the foundation's judge (`evaluate_grasp_set`, 1 worker); only successes are kept.
   Every validated grasp also records which *other* types' rules its loaded contacts satisfy
   (`SynthesisResult.also_satisfies`, the yield report's overlap table).

Every rejected attempt is a row (type_id, stage, reason); the result is deterministic per seed.
"""

from __future__ import annotations

import time
import zlib
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa

from ragrasp.hand.kinematics import joint_limits
from ragrasp.objects.asset import ObjectAsset
from ragrasp.sim.evaluator import evaluate_grasp_set, lookup_from
from ragrasp.sim.grasp_set import GraspSet
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.sim.scene import GraspScene
from ragrasp.synthesis.fit import FitConfig, farthest_point_selection, fit_type
from ragrasp.synthesis.labels import missing_groups, query_contacts
from ragrasp.synthesis.pregrasp import PregraspConfig, inflate_pregrasp
from ragrasp.synthesis.qp import solve_contact_qp
from ragrasp.synthesis.refine import RefineConfig, SynthesisScene, refine
from ragrasp.synthesis.sdf import ObjectSDF, sample_surface
from ragrasp.synthesis.squeeze import squeeze_pose
from ragrasp.synthesis.templates import DEFAULT_TYPES, TYPE_NAMES, templates_for
from ragrasp.synthesis.type_rules import rule_for, satisfied_types, squeezed_zones

STAGES: tuple[str, ...] = ("fit", "refine", "contact_groups", "qp", "pregrasp", "label", "evaluator")
REJECTION_COLUMNS = ("scene_id", "type_id", "attempt", "stage", "reason")


@dataclass(frozen=True)
class SynthesisConfig:
    fit: FitConfig = field(default_factory=FitConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    pregrasp: PregraspConfig = field(default_factory=PregraspConfig)
    fps_pool: int = 4  # FPS picks n_inits out of the best fps_pool * n_inits fitted inits
    max_penetration: float = 0.001  # [m] hand-object / hand-hand at the grasp pose
    joint_tol: float = 0.02  # [rad]
    touch: float = 0.002  # [m] contact-group and QP contacts
    qp_mu: float = 0.6
    qp_mu_t: float = 0.02
    qp_tol: float = 0.02
    squeeze_force: float = 20.0  # QP force scale: ~20 N total (see squeeze.py on kp = 5 and the 1 mm gap)
    label_force: float = 0.1  # [N] a contact carries load above this normal force at the squeezed state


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

    def __len__(self) -> int:
        return len(self.type_ids)


@dataclass
class _Candidate:
    type_id: int
    attempt: int
    variant: str
    groups: tuple
    grasp: np.ndarray
    squeeze: np.ndarray | None = None
    pregrasp: np.ndarray | None = None
    satisfies: tuple[int, ...] = ()


def _rng(seed: int, scene_id: str, type_id: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(scene_id.encode()), int(type_id)])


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
    sid = asset.scene_id
    sdf = ObjectSDF.from_asset(asset)
    syn = SynthesisScene(asset, sdf, cfg.refine)
    test = GraspScene.build(asset, protocol)
    lo, hi = joint_limits()
    rejections: list[tuple] = []
    passed: dict[int, dict[str, int]] = {}
    attempts: dict[int, int] = {}
    seconds = dict.fromkeys(STAGES, 0.0)
    survivors: list[_Candidate] = []

    def reject(tid, k, stage, reason):
        rejections.append((sid, tid, k, stage, reason))

    for tid in types:
        variants = templates_for(tid)
        attempts[tid] = n_inits
        counts = passed[tid] = dict.fromkeys(STAGES, 0)
        rng = _rng(seed, sid, tid)
        t0 = time.perf_counter()
        pts, nrm = sample_surface(asset, sdf, cfg.fit.n_points, rng)
        fit = fit_type(sdf, variants, pts, nrm, rng, cfg.fit, want=cfg.fps_pool * n_inits)
        ok = np.flatnonzero(fit.passed(cfg.fit))[: cfg.fps_pool * n_inits]
        pick = ok[farthest_point_selection(fit.contacts[ok].reshape(len(ok), -1), n_inits)] if len(ok) else ok
        seconds["fit"] += time.perf_counter() - t0
        counts["fit"] = len(pick)
        reason = _fit_reason(fit, cfg.fit)
        for k in range(len(pick), n_inits):
            reject(tid, k, "fit", reason)
        for k, i in enumerate(pick):
            tmpl = variants[int(fit.variant[i])]
            t0 = time.perf_counter()
            out = refine(syn, tmpl, fit.rot[i], fit.pos[i])
            grasp = out.pose.copy()
            j = grasp[7:]
            if np.any(j < lo - cfg.joint_tol) or np.any(j > hi + cfg.joint_tol):
                seconds["refine"] += time.perf_counter() - t0
                reject(tid, k, "refine", "joint limits exceeded")
                continue
            # MuJoCo's soft limits let the springs push a joint up to ~0.01 rad past its range: the
            # stored grasp is clipped onto the range so exported data re-imports (and re-validates)
            # as exactly what the evaluator saw.
            grasp[7:] = np.clip(j, lo, hi)
            cq = query_contacts(test, grasp, cfg.touch)
            seconds["refine"] += time.perf_counter() - t0
            if cq.min_hand_object < -cfg.max_penetration:
                reject(tid, k, "refine", f"hand-object penetration {-cq.min_hand_object * 1000:.1f} mm")
                continue
            if cq.min_hand_hand < -cfg.max_penetration:
                reject(tid, k, "refine", f"hand-hand penetration {-cq.min_hand_hand * 1000:.1f} mm")
                continue
            counts["refine"] += 1
            touching = [c for c in cq.hand_object if c.dist < cfg.touch]
            miss = missing_groups(tmpl.required_groups, {c.body for c in touching})
            if miss:
                reject(tid, k, "contact_groups", "no contact on " + ", ".join("|".join(g) for g in miss))
                continue
            counts["contact_groups"] += 1
            t0 = time.perf_counter()
            centre = test.data.xipos[test.object_body].copy()
            qp = solve_contact_qp([c.pos for c in touching], [c.normal for c in touching], centre,
                                  cfg.qp_mu, cfg.qp_mu_t)  # fmt: skip
            if qp.error > cfg.qp_tol:
                seconds["qp"] += time.perf_counter() - t0
                reject(tid, k, "qp", f"force-closure QP error {qp.error:.2g} > {cfg.qp_tol:g}")
                continue
            counts["qp"] += 1
            squeeze = squeeze_pose(test, grasp, [c.body for c in touching], [c.pos for c in touching],
                                   qp.forces, qp.torques, cfg.squeeze_force,
                                   normals=[c.normal for c in touching], gaps=[c.dist for c in touching])  # fmt: skip
            seconds["qp"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            pre = inflate_pregrasp(syn, grasp, cfg.pregrasp)
            reason = pre.reason
            if not reason:
                pq = query_contacts(test, pre.pose, 0.0)
                if pq.min_hand_hand < -cfg.max_penetration:
                    reason = f"hand-hand penetration {-pq.min_hand_hand * 1000:.1f} mm"
            seconds["pregrasp"] += time.perf_counter() - t0
            if reason:
                reject(tid, k, "pregrasp", reason)
                continue
            counts["pregrasp"] += 1
            t0 = time.perf_counter()
            zones = squeezed_zones(test, pre.pose, grasp, squeeze, cfg.label_force)
            why = rule_for(tid).violations(zones)
            seconds["label"] += time.perf_counter() - t0
            if why:
                reject(tid, k, "label", "squeezed contacts: " + "; ".join(why))
                continue
            counts["label"] += 1
            survivors.append(_Candidate(tid, k, tmpl.key, tmpl.required_groups, grasp, squeeze, pre.pose,
                                        satisfied_types(zones)))  # fmt: skip

    t0 = time.perf_counter()
    keep: list[int] = []
    metrics = None
    if survivors:
        cand = GraspSet(
            [asset.object_id] * len(survivors), [asset.scale] * len(survivors),
            np.array([c.pregrasp for c in survivors]), np.array([c.grasp for c in survivors]),
            np.array([c.squeeze for c in survivors]),
            [f"{sid}/t{c.type_id:02d}_{c.attempt:03d}_s{seed}" for c in survivors],
        )  # fmt: skip
        table = evaluate_grasp_set(cand, lookup_from([asset]), protocol, workers=1)
        success = table.column("success").to_pylist()
        for i, (c, s) in enumerate(zip(survivors, success)):
            if s:
                keep.append(i)
                passed[c.type_id]["evaluator"] += 1
            else:
                row = table.slice(i, 1).to_pylist()[0]
                reject(c.type_id, c.attempt, "evaluator",
                       f"{row['fail_stage']} (dpos {row['delta_pos'] * 100:.1f} cm, dang {row['delta_angle']:.0f} deg)")  # fmt: skip
        idx = np.array(keep, dtype=int)
        grasps = cand.subset(idx)
        metrics = table.take(pa.array(idx, pa.int64()))
        type_ids = np.array([survivors[i].type_id for i in keep], dtype=np.int64)
        metrics = metrics.append_column("type_id", pa.array(type_ids, pa.int64()))
        variants = np.array([survivors[i].variant for i in keep], dtype=str)
    else:
        grasps = GraspSet(np.zeros(0, str), np.zeros(0), np.zeros((0, 29)), np.zeros((0, 29)), np.zeros((0, 29)))
        type_ids = np.zeros(0, dtype=np.int64)
        variants = np.zeros(0, dtype=str)
    seconds["evaluator"] += time.perf_counter() - t0
    evaluated = evaluated_types = evaluated_metrics = None
    if survivors:
        evaluated, evaluated_metrics = cand, table
        evaluated_types = np.array([c.type_id for c in survivors], dtype=np.int64)
    if metrics is None:
        metrics = pa.table({"record_id": pa.array([], pa.string()), "success": pa.array([], pa.bool_()),
                            "type_id": pa.array([], pa.int64())})  # fmt: skip
    rej = pa.table({name: pa.array([r[i] for r in rejections],
                                   pa.int64() if name in ("type_id", "attempt") else pa.string())
                    for i, name in enumerate(REJECTION_COLUMNS)})  # fmt: skip
    return SynthesisResult(sid, grasps, type_ids, variants, metrics, rej, attempts, passed, seconds,
                           evaluated, evaluated_types, evaluated_metrics, [survivors[i].satisfies for i in keep])


def _fit_reason(fit, cfg: FitConfig) -> str:
    """Why inits failed the fit filters: the most common first failing filter."""
    if len(fit.loss) == 0:
        return "no init survived the fit"
    why = Counter()
    d_bad = fit.max_d2 >= cfg.max_d2
    n_bad = ~d_bad & ~fit.loss_ok(cfg)
    checked = ~d_bad & ~n_bad & np.isfinite(fit.penetration)
    why["contact distance > 3.2 cm"] = int(d_bad.sum())
    why["normal error > 32 deg mean / 60 deg max"] = int(n_bad.sum())
    why["hand skeleton penetrates the object"] = int((checked & (fit.penetration > cfg.skeleton_tol)).sum())
    why[f"init QP error > {cfg.qp_tol:g}"] = int((checked & (fit.penetration <= cfg.skeleton_tol) & ~(fit.qp_error < cfg.qp_tol)).sum())
    reason, n = why.most_common(1)[0]
    return f"too few inits passed the fit filters; most failed: {reason}" if n else "too few inits passed the fit filters"


def type_name(type_id: int) -> str:
    return TYPE_NAMES[int(type_id)]
