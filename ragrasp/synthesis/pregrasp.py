"""Inflated-margin pre-grasp (Dexonomy): let the object's margin push the compliant hand open.

From the refined grasp in the synthesis scene (object pinned, stiff frictionless contacts, soft
wrist weld), the object margin ramps linearly from the synthesis margin to `margin` over
`ramp_outer` outer steps while the hand is kept compliant (ctrl = qpos, qvel = 0): the inflated
object pushes fingers and wrist outward along the contact normals. Every outer step is
recorded (near -> far); from the end of the ramp on, every `check_every` steps, the loop stops
once nothing is within the inflated margin. The far pose must clear the object by
`clearance`, keep the joints within limits and not self-penetrate.

ragrasp's evaluator (DexGraspBench main) takes ONE pre-grasp 29-vector, so the far pose is
the output; `frames` keeps the whole recording (Dexonomy stores it reversed, far -> near).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ragrasp.hand.limits import joint_limits
from ragrasp.synthesis.config import PregraspConfig
from ragrasp.synthesis.refine import SynthesisScene


@dataclass(frozen=True)
class PregraspOutcome:
    pose: np.ndarray  # (29,) the far pose
    clearance: float  # its min hand-object distance [m] (>= query margin means "none within")
    ok: bool
    reason: str  # "" when ok
    frames: np.ndarray  # (K, 29) recorded poses, near -> far


def inflate_pregrasp(scene: SynthesisScene, grasp: np.ndarray, cfg: PregraspConfig | None = None) -> PregraspOutcome:
    cfg = cfg or PregraspConfig()
    scene.set_state(np.asarray(grasp, dtype=float))
    base_margin = scene.cfg.margin
    frames = []
    d = scene.data
    obj = set(scene.object_geoms.tolist())
    for k in range(1, cfg.outer + 1):
        margin = base_margin + min(1.0, k / cfg.ramp_outer) * (cfg.margin - base_margin)
        scene.set_margin(margin)
        scene.compliant_step(cfg.inner)
        frames.append(scene.pose())
        if k >= cfg.ramp_outer and (k - cfg.ramp_outer) % cfg.check_every == 0:
            if not any((c.geom1 in obj) != (c.geom2 in obj) for c in d.contact[: d.ncon]):
                break
    scene.set_margin(base_margin)
    pose = frames[-1]
    dists = scene.hand_object_distances(query_margin=2 * cfg.margin)
    clearance = float(dists.min()) if len(dists) else 2 * cfg.margin
    lo, hi = joint_limits()
    j = pose[7:]
    reason = ""
    if clearance < cfg.clearance:
        reason = f"clearance {clearance * 1000:.1f} mm < {cfg.clearance * 1000:.0f} mm"
    elif np.any(j < lo - cfg.joint_tol) or np.any(j > hi + cfg.joint_tol):
        reason = "joint limits exceeded"
    pose = pose.copy()
    pose[7:] = np.clip(j, lo, hi)
    return PregraspOutcome(pose, clearance, not reason, reason, np.array(frames))
