"""Building the floating Shadow Hand with `mujoco.MjSpec` from the gymnasium-robotics assets.

Why this shape:
- The palm hangs under a *mocap* body: the 6-DoF wrist pose is written per test through
  `data.mocap_pos/mocap_quat`, with no recompiling and an infinitely stiff base (platform notes
  measured it as the fastest stable option). Forearm, wrist joints and their tendons/actuators go.
- 22 hinge joints; 18 position actuators in DexGraspBench's layout: each of FF/MF/RF/LF drives
  J1 + J0 through one fixed tendon (coef 1, 1) instead of gymnasium's passive J0 coupling, so
  every pose stores all 22 values and the J1/J0 split comes from contact dynamics as in DGB.
- Joint ranges are the Menagerie / real Shadow Hand ones (`constants.JOINT_RANGES`), not the
  gymnasium asset's: peer data (BODex, Dexonomy, DexGraspBench) is made with those, e.g. proximal
  joints and the thumb tip flex to -0.262 rad where the gymnasium asset stops at 0.
- Contact and joint numbers come from `HandParams` (the protocol's, by default).
- The hand never self-collides through bitmasks (contype 1 / conaffinity 0); the 19 anatomical
  `<pair>`s of the asset carry hand-hand contacts (used for the self-penetration metric).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import mujoco

from ragrasp.hand.assets import gymnasium_robotics_assets
from ragrasp.hand.constants import ACTUATOR_TARGETS, COUPLED_FINGERS, JOINT_NAMES, JOINT_RANGES, PREFIX
from ragrasp.hand.params import HandParams

HAND_BASE = "hand_base"
_WRAPPER = """<mujoco><compiler angle="radian" meshdir="{stls}"/>
<include file="{hand}/shared.xml"/><asset><include file="{hand}/shared_asset.xml"/></asset>
<worldbody><include file="{hand}/robot.xml"/></worldbody></mujoco>"""

_HARMLESS = ("Attaching a spec with an empty prefix", "Attach conflict")


def _install_warning_filter() -> None:
    """Drop MuJoCo's harmless attach warnings (they would land in ./MUJOCO_LOG.TXT every compile)."""

    def _filter(msg: str) -> None:
        if not any(h in msg for h in _HARMLESS):
            warnings.warn(f"MuJoCo: {msg}", RuntimeWarning, stacklevel=2)

    mujoco.set_mju_user_warning(_filter)
    warnings.filterwarnings("ignore", message=".*empty prefix.*")
    warnings.filterwarnings("ignore", message=".*Attach conflict.*")


def _load_raw_hand(assets: Path) -> mujoco.MjSpec:
    xml = _WRAPPER.format(stls=assets / "stls" / "hand", hand=assets / "hand")
    return mujoco.MjSpec.from_string(xml)


def _strip_arm(hs: mujoco.MjSpec) -> None:
    """Remove sensors, wrist joints/tendons/actuators, forearm meshes and the stray 1 mm boxes."""
    for sensor in list(hs.sensors):
        hs.delete(sensor)
    for act in list(hs.actuators):
        hs.delete(act)
    for tendon in list(hs.tendons):
        hs.delete(tendon)
    for jname in ("WRJ1", "WRJ0"):
        hs.delete(hs.joint(PREFIX + jname))
    for gname in ("V_thbase", "V_thhub"):
        g = hs.geom(PREFIX + gname)
        g.contype = 0
        g.conaffinity = 0


def add_floating_hand(w: mujoco.MjSpec, params: HandParams | None = None) -> mujoco.MjsBody:
    """Attach the floating Shadow Hand (mocap base + palm subtree) to spec `w`; return the base."""
    params = params or HandParams()
    _install_warning_filter()
    assets = gymnasium_robotics_assets()
    hs = _load_raw_hand(assets)
    _strip_arm(hs)
    w.meshdir = str(assets / "stls" / "hand")
    base = w.worldbody.add_body(name=HAND_BASE, mocap=True)
    palm = base.add_frame().attach_body(hs.body(PREFIX + "palm"), "", "")
    palm.pos = [0.0, 0.0, 0.0]
    palm.quat = [1.0, 0.0, 0.0, 0.0]
    _configure_joints(w, params)
    _configure_geoms(w, params)
    _add_actuators(w, params)
    return base


def _configure_joints(w: mujoco.MjSpec, p: HandParams) -> None:
    for name, (lo, hi) in zip(JOINT_NAMES, JOINT_RANGES):
        j = w.joint(PREFIX + name)
        j.range = [lo, hi]
        j.damping = [p.damping, 0.0, 0.0]  # mujoco 4: polynomial damping coefficients
        j.armature = p.armature
        j.frictionloss = p.frictionloss
        j.margin = p.joint_margin


def _configure_geoms(w: mujoco.MjSpec, p: HandParams) -> None:
    friction = list(p.friction)
    for g in w.geoms:
        if not g.name.startswith(PREFIX + "C_"):
            continue
        g.solref = list(p.solref)
        g.solimp = list(p.solimp)
        g.friction = friction
        g.condim = p.condim
        g.margin = p.geom_margin
        g.gap = 0.0
    for pair in w.pairs:
        pair.condim = p.condim
        pair.friction = [friction[0], friction[0], friction[1], friction[2], friction[2]]
        pair.solref = list(p.solref)
        pair.solimp = list(p.solimp)
        pair.margin = 0.0


def _add_actuators(w: mujoco.MjSpec, p: HandParams) -> None:
    """18 position actuators (kp, force limit, unlimited ctrl) in DexGraspBench order."""
    for finger in COUPLED_FINGERS:
        t = w.add_tendon(name=f"{PREFIX}T_{finger}J1J0")
        t.wrap_joint(PREFIX + f"{finger}J1", 1.0)
        t.wrap_joint(PREFIX + f"{finger}J0", 1.0)
    for target in ACTUATOR_TARGETS:
        if target.endswith("+J0"):
            finger = target[:2]
            act = w.add_actuator(name=f"{PREFIX}A_{finger}J1J0", target=f"{PREFIX}T_{finger}J1J0")
            act.trntype = mujoco.mjtTrn.mjTRN_TENDON
        else:
            act = w.add_actuator(name=f"{PREFIX}A_{target}", target=PREFIX + target)
            act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_position(kp=p.kp)
        act.ctrllimited = 0
        act.forcelimited = 1
        act.forcerange = [-p.force_limit, p.force_limit]


def hand_only_spec(params: HandParams | None = None) -> mujoco.MjSpec:
    """A spec with just the floating hand (no object), gravity off: for kinematics and rendering."""
    w = mujoco.MjSpec()
    w.option.gravity = [0.0, 0.0, 0.0]
    add_floating_hand(w, params)
    return w
