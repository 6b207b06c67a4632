"""What a grasp-type label means: required *and* forbidden contact zones, checked under load.

Why: the template's required body groups alone nest (a grasp that satisfies Tripod also satisfies
Tip Pinch, and a palm-free fingertip claw satisfied Power Sphere), so a label did not say which
type a grasp is. Each type therefore gets a `TypeRule` over *contact zones* of the load-carrying
contacts at the squeezed state (after the evaluator's own approach, pre-grasp -> grasp -> squeeze,
the state its six force trials start from), not over bodies within 2 mm of the unsqueezed pose.

Zones of one hand-object contact (finger f in ff, mf, rf, lf, th):
- ``f``: any phalanx of finger f; ``f.inner``: its proximal or middle phalanx;
- ``f.distal``: its distal phalanx, which is also either ``f.tip`` (the end cap, within 70 deg of
  the phalanx axis) or ``f.pad`` (the palmar side). A finger's distal zone is the one that carries
  more normal force, so a finger is never both tip and pad;
- ``palm``: the palm or the little-finger metacarpal.

Rules (Feix taxonomy, restricted to what our contact zones can tell apart):
- power wraps (1, 2, 3, 26) need the palm, the thumb (not 2) and >= 3 of the four fingers; Power
  Sphere (11) needs the thumb, >= 3 fingers and proximal/middle phalanges of >= 2 fingers under
  load (a palm-free fingertip claw is not a power grasp);
- precision types forbid the palm and the fingers they do not use, and need the distal phalanx of
  every finger they use and of the thumb (so 4-, 3- and 2-finger types no longer nest): Prismatic
  4/3/2 finger (6, 7, 8) and Palmar Pinch (9) need at least half of those fingers on their *pads*,
  Precision Sphere / Quadpod / Tripod / Tip Pinch (13, 27, 14, 24) on their *tips*;
- Lateral (16) needs the index's proximal/middle phalanx and the thumb's distal, palm forbidden.
Types whose difference is object size or finger spread (1 / 3 / 26) stay indistinguishable here;
the yield report's overlap table shows which rules a type's validated grasps also satisfy.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ragrasp.hand.constants import PREFIX
from ragrasp.sim.rollout import approach
from ragrasp.sim.scene import GraspScene

FINGERS = ("ff", "mf", "rf", "lf", "th")
TIP_COS = 0.34  # cos(70 deg): a distal contact this close to the phalanx axis is on the tip cap
LOAD_FORCE = 0.1  # [N] normal force above which a contact carries load (the hold force is ~1 N)


@dataclass(frozen=True)
class TypeRule:
    """required: every group needs >= 1 zone under load; at_least: (zones, k) needs >= k of the
    zones under load; forbidden: none of these zones may carry load."""

    required: tuple[tuple[str, ...], ...]
    forbidden: tuple[str, ...] = ()
    at_least: tuple[tuple[tuple[str, ...], int], ...] = ()

    def violations(self, zones: set[str] | frozenset[str]) -> list[str]:
        """Human-readable reasons the rule fails on `zones` (empty: the label holds)."""
        out = ["missing " + "|".join(g) for g in self.required if not any(z in zones for z in g)]
        for group, k in self.at_least:
            n = sum(z in zones for z in group)
            if n < k:
                out.append(f"{n} of {k}+ needed {'|'.join(group)}")
        hit = [z for z in self.forbidden if z in zones]
        if hit:
            out.append("forbidden " + ",".join(hit))
        return out

    def holds(self, zones: set[str] | frozenset[str]) -> bool:
        return not self.violations(zones)


def _req(*tokens: str) -> tuple[tuple[str, ...], ...]:
    return tuple((t,) for t in tokens)


_F4 = FINGERS[:4]
_WRAP_FINGERS = ((_F4, 3),)  # a wrap with one finger off the object is still that wrap


def _precision(fingers: tuple[str, ...], where: str) -> TypeRule:
    """Distal phalanx of every used finger and of the thumb, palm and unused fingers forbidden,
    and at least half of the used fingers on their `where` zone (tip or pad)."""
    unused = tuple(f for f in _F4 if f not in fingers)
    need = ((tuple(f"{f}.{where}" for f in fingers), (len(fingers) + 1) // 2),)
    return TypeRule(_req(*(f"{f}.distal" for f in fingers), "th.distal"), ("palm", *unused), need)


TYPE_RULES: dict[int, TypeRule] = {
    1: TypeRule(_req("th", "palm"), (), _WRAP_FINGERS),
    2: TypeRule(_req("palm"), (), _WRAP_FINGERS),
    3: TypeRule(_req("th", "palm"), (), _WRAP_FINGERS),
    26: TypeRule(_req("th", "palm"), (), _WRAP_FINGERS),
    11: TypeRule(_req("th"), (), _WRAP_FINGERS + ((tuple(f"{f}.inner" for f in _F4), 2),)),
    6: _precision(("ff", "mf", "rf", "lf"), "pad"),
    7: _precision(("ff", "mf", "rf"), "pad"),
    8: _precision(("ff", "mf"), "pad"),
    9: _precision(("ff",), "pad"),
    13: _precision(("ff", "mf", "rf", "lf"), "tip"),
    27: _precision(("ff", "mf", "rf"), "tip"),
    14: _precision(("ff", "mf"), "tip"),
    24: _precision(("ff",), "tip"),
    16: TypeRule(_req("ff.inner", "th.distal"), ("palm",)),
}


def rule_for(type_id: int) -> TypeRule:
    """The label rule of one type; KeyError names the types that have one."""
    try:
        return TYPE_RULES[int(type_id)]
    except KeyError:
        raise KeyError(f"no label rule for grasp type {type_id}; rules exist for {sorted(TYPE_RULES)}") from None


def satisfied_types(zones: set[str] | frozenset[str]) -> tuple[int, ...]:
    """Every type whose rule the zones satisfy (the overlap of labels for one grasp)."""
    return tuple(t for t, r in TYPE_RULES.items() if r.holds(zones))


@dataclass(frozen=True)
class LoadedContact:
    body: str  # hand body short name
    force: float  # normal force [N]
    tip: bool  # on the distal end cap (meaningful for distal bodies only)


def _distal_cap(scene: GraspScene) -> dict[str, tuple[int, float]]:
    """Distal body -> (body id, local z of its capsule's end-cap centre)."""
    m = scene.model
    out = {}
    for f in FINGERS:
        body = f"{f}distal"
        g = m.geom(f"{PREFIX}C_{body}").id
        out[body] = (int(m.geom_bodyid[g]), float(m.geom_pos[g][2] + m.geom_size[g][1]))
    return out


def loaded_contacts(scene: GraspScene, min_force: float = LOAD_FORCE) -> list[LoadedContact]:
    """Hand-object contacts of the scene's current state whose normal force exceeds `min_force`."""
    m, d = scene.model, scene.data
    obj = set(scene.object_geoms.tolist())
    caps = _distal_cap(scene)
    wrench = np.zeros(6)
    out: list[LoadedContact] = []
    for i in range(d.ncon):
        c = d.contact[i]
        g1, g2 = int(c.geom1), int(c.geom2)
        hand = g2 if g1 in obj else g1 if g2 in obj else None
        body = scene.hand_geom_body.get(hand) if hand is not None else None
        if body is None:
            continue
        mujoco.mj_contactForce(m, d, i, wrench)
        if wrench[0] < min_force:
            continue
        tip = False
        if body in caps:
            bid, cap_z = caps[body]
            local = d.xmat[bid].reshape(3, 3).T @ (np.asarray(c.pos) - d.xpos[bid])
            v = local - np.array([0.0, 0.0, cap_z])
            tip = bool(v[2] > TIP_COS * np.linalg.norm(v))
        out.append(LoadedContact(body, float(wrench[0]), tip))
    return out


def contact_zones(contacts: list[LoadedContact]) -> frozenset[str]:
    """Zones (module docstring) touched by load-carrying contacts."""
    zones: set[str] = set()
    distal_force: dict[str, list[float]] = {}
    for c in contacts:
        if c.body in ("palm", "lfmetacarpal"):
            zones.add("palm")
            continue
        f = c.body[:2]
        zones.add(f)
        if c.body.endswith("distal"):
            zones.add(f"{f}.distal")
            acc = distal_force.setdefault(f, [0.0, 0.0])
            acc[0 if c.tip else 1] += c.force
        else:
            zones.add(f"{f}.inner")
    for f, (tip, pad) in distal_force.items():
        zones.add(f"{f}.tip" if tip > pad else f"{f}.pad")
    return frozenset(zones)


def squeezed_zones(scene: GraspScene, pre: np.ndarray, grasp: np.ndarray, squeeze: np.ndarray,
                   min_force: float = LOAD_FORCE) -> frozenset[str]:
    """Run the protocol's approach and return the zones that carry load at the squeezed state."""
    approach(scene, pre, grasp, squeeze)
    return contact_zones(loaded_contacts(scene, min_force))
