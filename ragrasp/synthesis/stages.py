"""Stage 0's stages, each `(candidate, context) -> candidate | Rejection` (see `synthesizer.py`).

Why a list: the synthesizer used to run six stages inline in one loop, each with its own reject
call and timing line. Here each stage is a small pure-ish function of the candidate and the
scene context; `CANDIDATE_STAGES` is the ordered list the runner walks, and the runner alone talks
to the `Ledger`. Two stages are not per-candidate by nature and say so in their signature:

- `fit_candidates` turns one grasp type into up to `n_inits` candidates (FPS over fitted inits)
  plus the reason the missing ones failed;
- `evaluate_candidates` judges every survivor of a scene in one evaluator call (the expensive,
  batched stage), returning the evaluator table and one verdict per candidate.

Stages may mutate only the context's MuJoCo test scene (its pose), never the candidate passed in:
each returns a new candidate (`dataclasses.replace`). Everything a later stage needs from the
scene state (the object centre, the touching contacts) is carried on the candidate, so no stage
depends on where an earlier one left the simulator.
"""

from __future__ import annotations

import zlib
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
import pyarrow as pa

from ragrasp.hand.limits import joint_limits
from ragrasp.objects.asset import ObjectAsset
from ragrasp.sim.evaluator import evaluate_grasp_set, lookup_from
from ragrasp.sim.grasp_set import GraspSet
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.sim.scene import GraspScene
from ragrasp.synthesis.config import FitConfig, SynthesisConfig
from ragrasp.synthesis.fit import farthest_point_selection, fit_type
from ragrasp.synthesis.labels import missing_groups, query_contacts
from ragrasp.synthesis.ledger import Rejection
from ragrasp.synthesis.pregrasp import inflate_pregrasp
from ragrasp.synthesis.qp import solve_contact_qp
from ragrasp.synthesis.refine import SynthesisScene, refine, settle
from ragrasp.synthesis.sdf import ObjectSDF, sample_surface
from ragrasp.synthesis.squeeze import palm_press, squeeze_pose
from ragrasp.synthesis.templates import BODY_GROUPS, templates_for
from ragrasp.synthesis.type_rules import rule_for, satisfied_types, squeezed_zones

__all__ = ["CANDIDATE_STAGES", "Candidate", "SynthesisContext", "evaluate_candidates", "evaluator_reason",
           "fit_candidates", "judge"]  # fmt: skip


@dataclass(frozen=True)
class SynthesisContext:
    """What every stage of one scene reads: the asset, its SDF and the two MuJoCo scenes."""

    asset: ObjectAsset
    sdf: ObjectSDF
    syn: SynthesisScene  # pinned-object refine scene
    test: GraspScene  # the evaluator's scene, used for contact / penetration / label queries
    cfg: SynthesisConfig
    protocol: EvalProtocol
    seed: int
    lo: np.ndarray  # joint limits
    hi: np.ndarray

    @classmethod
    def build(cls, asset: ObjectAsset, cfg: SynthesisConfig, protocol: EvalProtocol, seed: int) -> SynthesisContext:
        sdf = ObjectSDF.from_asset(asset)
        syn = SynthesisScene(asset, sdf, cfg.refine)
        test = GraspScene.build(asset, protocol)
        lo, hi = joint_limits()
        return cls(asset, sdf, syn, test, cfg, protocol, int(seed), lo, hi)

    def record_id(self, c: Candidate) -> str:
        return f"{self.asset.scene_id}/t{c.type_id:02d}_{c.attempt:03d}_s{self.seed}"


@dataclass(frozen=True)
class Candidate:
    """One attempt of one grasp type, filled in stage by stage."""

    type_id: int
    attempt: int
    template: object  # the fitted `templates.Template`
    rot: np.ndarray  # fitted wrist rotation / position (refine's input)
    pos: np.ndarray
    grasp: np.ndarray | None = None
    touching: tuple = ()  # hand-object contacts within `touch` at the grasp pose
    centre: np.ndarray | None = None  # object body centre in the test scene at the grasp pose
    squeeze: np.ndarray | None = None
    pressed: np.ndarray | None = None  # the squeeze with the wrist pressing the palm in (power types)
    pregrasp: np.ndarray | None = None
    satisfies: tuple[int, ...] = ()

    @property
    def variant(self) -> str:
        return self.template.key


def _rng(seed: int, scene_id: str, type_id: int) -> np.random.Generator:
    return np.random.default_rng([int(seed), zlib.crc32(scene_id.encode()), int(type_id)])


def fit_candidates(type_id: int, n_inits: int, ctx: SynthesisContext) -> tuple[list[Candidate], str]:
    """Fit: up to `n_inits` FPS-thinned inits of `type_id`, and why the missing ones failed."""
    cfg, variants = ctx.cfg, templates_for(type_id)
    rng = _rng(ctx.seed, ctx.asset.scene_id, type_id)
    pts, nrm = sample_surface(ctx.asset, ctx.sdf, cfg.fit.n_points, rng)
    fit = fit_type(ctx.sdf, variants, pts, nrm, rng, cfg.fit, want=cfg.fps_pool * n_inits)
    ok = np.flatnonzero(fit.passed(cfg.fit))[: cfg.fps_pool * n_inits]
    pick = ok[farthest_point_selection(fit.contacts[ok].reshape(len(ok), -1), n_inits)] if len(ok) else ok
    cands = [Candidate(type_id, k, variants[int(fit.variant[i])], fit.rot[i], fit.pos[i]) for k, i in enumerate(pick)]
    return cands, _fit_reason(fit, cfg.fit)


def refine_stage(c: Candidate, ctx: SynthesisContext) -> Candidate | Rejection:
    """Refine: contact springs, joint-limit check (re-settle with hard limits within `joint_tol`), penetration."""
    cfg = ctx.cfg
    out = refine(ctx.syn, c.template, c.rot, c.pos)
    grasp = out.pose.copy()
    j = grasp[7:]
    if np.any(j < ctx.lo - cfg.joint_tol) or np.any(j > ctx.hi + cfg.joint_tol):
        return Rejection("joint limits exceeded")
    if np.any(j < ctx.lo) or np.any(j > ctx.hi):
        # MuJoCo's soft limits let the springs park a joint up to joint_tol past its range: settle
        # the clipped pose with hard limits, so every stored grasp is inside the limits (exports
        # re-import exactly) and its contacts were settled there.
        grasp = settle(ctx.syn, c.template, grasp).pose.copy()
    grasp[7:] = np.clip(grasp[7:], ctx.lo, ctx.hi)
    cq = query_contacts(ctx.test, grasp, cfg.touch)
    if cq.min_hand_object < -cfg.max_penetration:
        return Rejection(f"hand-object penetration {-cq.min_hand_object * 1000:.1f} mm")
    if cq.min_hand_hand < -cfg.max_penetration:
        return Rejection(f"hand-hand penetration {-cq.min_hand_hand * 1000:.1f} mm")
    touching = tuple(x for x in cq.hand_object if x.dist < cfg.touch)
    centre = ctx.test.data.xipos[ctx.test.object_body].copy()
    return replace(c, grasp=grasp, touching=touching, centre=centre)


def contact_groups_stage(c: Candidate, ctx: SynthesisContext) -> Candidate | Rejection:
    """Contact groups: the touching contacts cover every required group of the type."""
    miss = missing_groups(c.template.required_groups, {x.body for x in c.touching})
    if miss:
        return Rejection("no contact on " + ", ".join("|".join(g) for g in miss))
    return c


def qp_stage(c: Candidate, ctx: SynthesisContext) -> Candidate | Rejection:
    """Squeeze QP: force closure on the touching contacts, then the squeeze pose from its forces."""
    cfg, t = ctx.cfg, c.touching
    qp = solve_contact_qp([x.pos for x in t], [x.normal for x in t], c.centre, cfg.qp_mu, cfg.qp_mu_t)
    if qp.error > cfg.qp_tol:
        return Rejection(f"force-closure QP error {qp.error:.2g} > {cfg.qp_tol:g}")
    squeeze = squeeze_pose(ctx.test, c.grasp, [x.body for x in t], [x.pos for x in t], qp.forces, qp.torques,
                           cfg.squeeze_force, normals=[x.normal for x in t], gaps=[x.dist for x in t])  # fmt: skip
    pressed = None
    palm = [x for x in t if x.body in BODY_GROUPS["palm"]]
    if cfg.palm_push is not None and palm and set(c.template.contact_bodies) & set(BODY_GROUPS["palm"]):
        pressed = squeeze.copy()
        pressed[:3] += palm_press([x.normal for x in palm], [x.dist for x in palm], cfg.palm_push)
    return replace(c, squeeze=squeeze, pressed=pressed)


def pregrasp_stage(c: Candidate, ctx: SynthesisContext) -> Candidate | Rejection:
    """Pre-grasp: inflated-margin pre-grasp with clearance, free of hand-hand penetration."""
    pre = inflate_pregrasp(ctx.syn, c.grasp, ctx.cfg.pregrasp)
    if pre.reason:
        return Rejection(pre.reason)
    pq = query_contacts(ctx.test, pre.pose, 0.0)
    if pq.min_hand_hand < -ctx.cfg.max_penetration:
        return Rejection(f"hand-hand penetration {-pq.min_hand_hand * 1000:.1f} mm")
    return replace(c, pregrasp=pre.pose)


def label_stage(c: Candidate, ctx: SynthesisContext) -> Candidate | Rejection:
    """Label: the loaded contacts at the squeezed state satisfy the type's rule (never relabelled).

    A power grasp whose palm carries no load at the squeeze gets one more try with its `pressed`
    squeeze (the wrist moved toward the object, `SynthesisConfig.palm_push`); the squeeze that passes
    the rule is the one stored and evaluated. Only a failure is retried: pressing a grasp that
    already holds can unload its fingers (measured on a 25 mm cylinder)."""
    rule = rule_for(c.type_id)
    zones = squeezed_zones(ctx.test, c.pregrasp, c.grasp, c.squeeze, ctx.cfg.label_force)
    why = rule.violations(zones)
    if why and c.pressed is not None:
        pressed_zones = squeezed_zones(ctx.test, c.pregrasp, c.grasp, c.pressed, ctx.cfg.label_force)
        if not rule.violations(pressed_zones):
            return replace(c, squeeze=c.pressed, satisfies=satisfied_types(pressed_zones))
    if why:
        return Rejection("squeezed contacts: " + "; ".join(why))
    return replace(c, satisfies=satisfied_types(zones))


Stage = Callable[[Candidate, SynthesisContext], "Candidate | Rejection"]
#: The per-candidate stages in order, as (ledger stage name, function).
CANDIDATE_STAGES: tuple[tuple[str, Stage], ...] = (
    ("refine", refine_stage),
    ("contact_groups", contact_groups_stage),
    ("qp", qp_stage),
    ("pregrasp", pregrasp_stage),
    ("label", label_stage),
)


def evaluator_reason(row: dict) -> str:
    """One evaluator failure as a rejection reason: failing stage and the object's displacement."""
    return f"{row['fail_stage']} (dpos {row['delta_pos'] * 100:.1f} cm, dang {row['delta_angle']:.0f} deg)"


def evaluate_candidates(cands: Sequence[Candidate], ctx: SynthesisContext,
                        workers: int = 1) -> tuple[GraspSet, pa.Table, list[Candidate | Rejection]]:  # fmt: skip
    """Evaluator: judge every candidate in one `evaluate_grasp_set` call; one verdict per candidate."""
    a, n = ctx.asset, len(cands)
    grasps = GraspSet([a.object_id] * n, [a.scale] * n, np.array([c.pregrasp for c in cands]),
                      np.array([c.grasp for c in cands]), np.array([c.squeeze for c in cands]),
                      [ctx.record_id(c) for c in cands])  # fmt: skip
    table, success = judge(grasps, a, ctx.protocol, workers)
    verdicts: list[Candidate | Rejection] = []
    for i, (c, ok) in enumerate(zip(cands, success)):
        verdicts.append(c if ok else Rejection(evaluator_reason(table.slice(i, 1).to_pylist()[0])))
    return grasps, table, verdicts


def judge(grasps: GraspSet, asset: ObjectAsset, protocol: EvalProtocol | None,
          workers: int = 1) -> tuple[pa.Table, np.ndarray]:  # fmt: skip
    """The evaluator stage's core, shared with Stage I (`ragrasp.gai.collect`): every grasp of one
    scene in one `evaluate_grasp_set` call; (the evaluator table, its success column as bools)."""
    table = evaluate_grasp_set(grasps, lookup_from([asset]), protocol, workers=workers)
    return table, table.column("success").to_numpy(zero_copy_only=False).astype(bool)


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
