"""Close-until-contact power grasps: the built-in grasp set.

Why: the foundation pipeline needs grasps to evaluate before the real synthesizer exists. This is
the cheapest physically grounded recipe: put the palm against the object from a seeded approach
direction, close all fingers in MuJoCo with the object pinned until they stop on its surface,
squeeze a fixed amount past contact, and start from an open, slightly retracted hand. It yields
power grasps on compact objects and many honest failures elsewhere — the evaluator decides.
"""

from __future__ import annotations

from functools import lru_cache

import mujoco
import numpy as np

from ragrasp.hand.builder import HAND_BASE, add_floating_hand
from ragrasp.hand.constants import JOINT_NAMES, PREFIX
from ragrasp.hand.limits import joint_limits
from ragrasp.hand.pose import joints_to_ctrl, rotation_facing
from ragrasp.objects.asset import ObjectAsset
from ragrasp.sim.grasp_set import GraspSet
from ragrasp.sim.object_spec import add_object_body

_J = {n: i for i, n in enumerate(JOINT_NAMES)}
PALM_HALF_THICKNESS = 0.0111  # C_palm0 box half-size along y [m]


def _joints(**values: float) -> np.ndarray:
    q = np.zeros(len(JOINT_NAMES))
    for k, v in values.items():
        q[_J[k]] = v
    return q


#: Open pre-shape (thumb rotated to oppose) and the fully closed targets the fingers close toward.
OPEN_JOINTS = _joints(THJ4=1.0, THJ3=0.3)
CLOSED_JOINTS = _joints(
    FFJ2=1.4, FFJ1=1.4, FFJ0=1.2, MFJ2=1.4, MFJ1=1.4, MFJ0=1.2, RFJ2=1.4, RFJ1=1.4, RFJ0=1.2,
    LFJ2=1.4, LFJ1=1.4, LFJ0=1.2, THJ4=1.0, THJ3=1.2, THJ0=-0.5,
)  # fmt: skip
SQUEEZE_JOINTS = ("FFJ2", "FFJ1", "MFJ2", "MFJ1", "RFJ2", "RFJ1", "LFJ2", "LFJ1", "THJ3")


@lru_cache(maxsize=8)
def _pinned_model(asset: ObjectAsset) -> mujoco.MjModel:
    w = mujoco.MjSpec()
    w.option.timestep = 0.004
    w.option.gravity = [0.0, 0.0, 0.0]
    w.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    add_floating_hand(w)
    add_object_body(w, asset, free=False)
    return w.compile()


def _pinned_data(asset: ObjectAsset, wrist: np.ndarray, joints: np.ndarray):
    """Fresh data of the pinned-object model with the hand at (wrist, joints); also the joint qpos addresses."""
    m = _pinned_model(asset)
    d = mujoco.MjData(m)
    mocap = m.body(HAND_BASE).mocapid[0]
    d.mocap_pos[mocap], d.mocap_quat[mocap] = wrist[:3], wrist[3:7]
    qadr = np.array([m.jnt_qposadr[m.joint(PREFIX + n).id] for n in JOINT_NAMES])
    d.qpos[qadr] = joints
    return m, d, qadr


def close_fingers(asset: ObjectAsset, wrist: np.ndarray, steps: int = 300) -> np.ndarray:
    """Joint angles after closing from OPEN_JOINTS toward CLOSED_JOINTS around the pinned object."""
    m, d, qadr = _pinned_data(asset, wrist, OPEN_JOINTS)
    ramp = steps // 2
    for k in range(steps):
        t = min(1.0, (k + 1) / ramp)
        d.ctrl[:] = joints_to_ctrl(OPEN_JOINTS + t * (CLOSED_JOINTS - OPEN_JOINTS))
        mujoco.mj_step(m, d)
    return d.qpos[qadr].copy()


def _min_distance(asset: ObjectAsset, wrist: np.ndarray, joints: np.ndarray, margin: float) -> float:
    """Smallest hand-object signed distance (within `margin`) at a pose, +margin if none."""
    m, d, _ = _pinned_data(asset, wrist, joints)
    obj_geoms = np.flatnonzero(m.geom_bodyid == m.body("object").id)
    saved = m.geom_margin[obj_geoms].copy()
    m.geom_margin[obj_geoms] = margin
    mujoco.mj_forward(m, d)
    m.geom_margin[obj_geoms] = saved
    dists = [c.dist for c in d.contact[: d.ncon] if c.geom1 in obj_geoms or c.geom2 in obj_geoms]
    return float(min(dists, default=margin))


def clear_pregrasp(asset: ObjectAsset, wrist: np.ndarray, approach: np.ndarray, retreat: float,
                   clearance: float = 0.005, max_retreat: float = 0.05) -> np.ndarray:
    """Open-hand wrist pose retracted along -approach until the open hand clears the object."""
    back = retreat
    while True:
        cand = wrist.copy()
        cand[:3] -= back * approach
        if back >= max_retreat or _min_distance(asset, cand, OPEN_JOINTS, 2 * clearance) >= clearance:
            return cand
        back += 0.005


def power_grasps(
    asset: ObjectAsset, n: int, seed: int, squeeze_delta: float = 0.3, retreat: float = 0.01,
    jitter: float = 0.15,
) -> GraspSet:
    """`n` seeded power-grasp candidates for one object (see module docstring)."""
    rng = np.random.default_rng(seed)
    verts = np.concatenate([p.vertices for p in asset.parts])
    pre, grasp, squeeze = [], [], []
    for _ in range(n):
        # Objects are AABB-normalised, so their faces mostly align with the axes: approach along a
        # random signed axis, roll in quarter turns, then jitter both a little.
        approach = np.zeros(3)
        approach[rng.integers(3)] = rng.choice([-1.0, 1.0])
        approach += rng.normal(scale=jitter, size=3)
        approach /= np.linalg.norm(approach)
        rot = rotation_facing(approach, rng.integers(4) * np.pi / 2 + rng.normal(scale=jitter))
        reach = float(np.max(verts @ -approach))  # centre-to-surface distance toward the palm
        centre_in_palm = np.array([0.01, -(PALM_HALF_THICKNESS + reach + 0.002), 0.07])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        wrist = np.concatenate([-rot @ centre_in_palm, quat])
        lo, hi = joint_limits()  # the closed state can sit past soft limits (up to 0.5 rad): keep poses legal
        q_grasp = np.clip(close_fingers(asset, wrist), lo, hi)
        q_squeeze = q_grasp.copy()
        q_squeeze[[_J[j] for j in SQUEEZE_JOINTS]] += squeeze_delta
        q_squeeze = np.clip(q_squeeze, lo, hi)
        wrist_pre = clear_pregrasp(asset, wrist, approach, retreat)
        pre.append(np.concatenate([wrist_pre, OPEN_JOINTS]))
        grasp.append(np.concatenate([wrist, q_grasp]))
        squeeze.append(np.concatenate([wrist, q_squeeze]))
    ids = [f"{asset.scene_id}/heuristic{seed}_{i:03d}" for i in range(n)]
    return GraspSet([asset.object_id] * n, [asset.scale] * n, np.array(pre), np.array(grasp), np.array(squeeze), ids)
