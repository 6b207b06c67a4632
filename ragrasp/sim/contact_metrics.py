"""Contact metrics at the grasp pose (DexGraspBench `base.py`): PD, SPD, CN, CD, CDC.

The object's geoms get margin = gap = `contact_margin` for the query only, so contacts within
1 cm are *listed* without becoming active constraints; hand-hand pairs keep margin 0 and so only
penetrating pairs appear.

Deviation from DexGraspBench (documented, not a bug): CN and CD follow DGB's rules (distinct
`valid_body_name` bodies within 2 mm; per-finger minimum distance, clipped at 0) but are computed
on the gymnasium-robotics collision geometry, not DGB's Menagerie meshes. That geometry has no
knuckle or thumb-base colliders (`thbase` / `thhub` are 1 mm boxes we disable) and thicker thumb
capsules, so the same grasps give fewer contacts here (3.4 vs DGB's 5.9 on the same BODex grasps,
as reported in issue #10), and the per-finger distances behind CD / CDC are measured to different
surfaces. Compare CN / CD / CDC between ragrasp runs, never with numbers DGB reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ragrasp.sim.scene import FINGERS, VALID_BODY_SET, GraspScene


@dataclass(frozen=True)
class ContactMetrics:
    pd: float  # hand-object penetration depth [m]
    spd: float  # hand-hand (self) penetration depth [m]
    contact_num: int  # distinct valid bodies touching (|dist| < 2 mm)
    contact_dist: float  # mean over fingers of max(d_f, 0) [m]
    cdc: float  # contact-distance consistency max_f d_f - min_f d_f [m]


def contact_metrics(scene: GraspScene, grasp_pose: np.ndarray) -> ContactMetrics:
    m, d, p = scene.model, scene.data, scene.protocol
    saved_margin = m.geom_margin[scene.object_geoms].copy()
    saved_gap = m.geom_gap[scene.object_geoms].copy()
    m.geom_margin[scene.object_geoms] = p.contact_margin
    m.geom_gap[scene.object_geoms] = p.contact_margin
    try:
        scene.set_pose(grasp_pose)
        ho, hh = _split_contacts(scene)
    finally:
        m.geom_margin[scene.object_geoms] = saved_margin
        m.geom_gap[scene.object_geoms] = saved_gap
    ho_in = [(b, dist) for b, dist in ho if dist < p.contact_margin]
    pd = max(0.0, -min((dist for _, dist in ho_in), default=0.0))
    spd = max(0.0, -min(hh, default=0.0))
    touching = {b for b, dist in ho_in if abs(dist) < p.contact_touch_dist and b in VALID_BODY_SET}
    per_finger = np.full(len(FINGERS), p.contact_margin)
    for b, dist in ho_in:
        for k, f in enumerate(FINGERS):
            if b.startswith(f):
                per_finger[k] = min(per_finger[k], dist)
    return ContactMetrics(
        pd=float(pd),
        spd=float(spd),
        contact_num=len(touching),
        contact_dist=float(np.mean(np.maximum(per_finger, 0.0))),
        cdc=float(per_finger.max() - per_finger.min()),
    )


def _split_contacts(scene: GraspScene) -> tuple[list[tuple[str, float]], list[float]]:
    """Hand-object contacts as (hand body, dist) and hand-hand contact distances."""
    d = scene.data
    obj = set(scene.object_geoms.tolist())
    ho: list[tuple[str, float]] = []
    hh: list[float] = []
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom1), int(c.geom2)
        b1, b2 = scene.hand_geom_body.get(g1), scene.hand_geom_body.get(g2)
        if g1 in obj and b2 is not None:
            ho.append((b2, float(c.dist)))
        elif g2 in obj and b1 is not None:
            ho.append((b1, float(c.dist)))
        elif b1 is not None and b2 is not None:
            hh.append(float(c.dist))
    return ho, hh


def min_penetration(scene: GraspScene) -> tuple[float, float]:
    """(min hand-object dist, min hand-hand dist) of the contacts of the last mj_forward, 0 if none."""
    ho, hh = _split_contacts(scene)
    return min((x for _, x in ho), default=0.0), min(hh, default=0.0)
