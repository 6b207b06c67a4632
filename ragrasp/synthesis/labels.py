"""Which hand bodies actually touch the object, and whether a type's contact groups are met.

The check runs on the evaluator's own scene (`GraspScene`, the test physics) at the grasp pose:
the object geoms get margin = gap = `touch` for the query only, so every hand-object geom pair
within `touch` is listed (DexGraspBench's CN rule uses |dist| < 2 mm). A type label is kept
only if every required group has at least one touching body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ragrasp.sim.scene import GraspScene

TOUCH_DIST = 0.002  # [m]


@dataclass(frozen=True)
class GraspContact:
    body: str  # hand body (short name)
    pos: np.ndarray  # (3,) world
    normal: np.ndarray  # (3,) unit, pointing from the hand into the object
    dist: float  # signed distance [m]


@dataclass(frozen=True)
class ContactQuery:
    hand_object: list[GraspContact]  # within the query margin
    min_hand_object: float  # min signed distance over all listed hand-object pairs (0 if none)
    min_hand_hand: float  # min signed distance of the hand-hand pairs (0 if none)

    def touching(self, touch: float = TOUCH_DIST) -> set[str]:
        return {c.body for c in self.hand_object if c.dist < touch}


def query_contacts(scene: GraspScene, pose: np.ndarray, margin: float = TOUCH_DIST) -> ContactQuery:
    """Hand-object contacts within `margin` and the hand-hand penetration at `pose`."""
    m, d = scene.model, scene.data
    saved_margin = m.geom_margin[scene.object_geoms].copy()
    saved_gap = m.geom_gap[scene.object_geoms].copy()
    m.geom_margin[scene.object_geoms] = margin
    m.geom_gap[scene.object_geoms] = margin
    try:
        scene.set_pose(np.asarray(pose, dtype=float))
        obj = set(scene.object_geoms.tolist())
        ho: list[GraspContact] = []
        hh: list[float] = []
        for c in d.contact[: d.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            b1, b2 = scene.hand_geom_body.get(g1), scene.hand_geom_body.get(g2)
            normal = np.array(c.frame[:3])  # from geom1 to geom2
            if g1 in obj and b2 is not None:
                ho.append(GraspContact(b2, np.array(c.pos), -normal, float(c.dist)))
            elif g2 in obj and b1 is not None:
                ho.append(GraspContact(b1, np.array(c.pos), normal, float(c.dist)))
            elif b1 is not None and b2 is not None:
                hh.append(float(c.dist))
    finally:
        m.geom_margin[scene.object_geoms] = saved_margin
        m.geom_gap[scene.object_geoms] = saved_gap
    return ContactQuery(ho, min((c.dist for c in ho), default=0.0), min(hh, default=0.0))


def missing_groups(groups: tuple[tuple[str, ...], ...], touching: set[str]) -> list[tuple[str, ...]]:
    """The required groups with no touching body (empty list: the label holds)."""
    return [g for g in groups if not any(b in touching for b in g)]


def satisfies_groups(scene: GraspScene, pose: np.ndarray, groups, touch: float = TOUCH_DIST) -> tuple[bool, list]:
    """(label holds, missing groups) from the actual MuJoCo contacts at `pose`."""
    miss = missing_groups(groups, query_contacts(scene, pose, touch).touching(touch))
    return not miss, miss
