"""Forward kinematics and joint limits of the floating hand, for batches of 29-vectors."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import mujoco
import numpy as np

from ragrasp.hand.builder import HAND_BASE, hand_only_spec
from ragrasp.hand.constants import FINGERTIP_SITES, HAND_BODIES, JOINT_NAMES, PREFIX
from ragrasp.hand.limits import joint_limits
from ragrasp.hand.pose import validate_poses


@dataclass(frozen=True)
class HandKinematics:
    """World positions for a batch: bodies (N, len(HAND_BODIES), 3), fingertips (N, 5, 3)."""

    body_names: tuple[str, ...]
    body_pos: np.ndarray
    fingertip_pos: np.ndarray


@lru_cache(maxsize=1)
def _hand_model() -> mujoco.MjModel:
    return hand_only_spec().compile()


def forward_kinematics(poses: np.ndarray) -> HandKinematics:
    """Body origins and fingertip-site positions in the world frame for (N, 29) poses."""
    poses = validate_poses(poses)
    m = _hand_model()
    d = mujoco.MjData(m)
    mocap = m.body(HAND_BASE).mocapid[0]
    qadr = np.array([m.jnt_qposadr[m.joint(PREFIX + n).id] for n in JOINT_NAMES])
    bids = np.array([m.body(PREFIX + b).id for b in HAND_BODIES])
    sids = np.array([m.site(PREFIX + s).id for s in FINGERTIP_SITES])
    bodies = np.empty((len(poses), len(bids), 3))
    tips = np.empty((len(poses), len(sids), 3))
    for i, pose in enumerate(poses):
        d.mocap_pos[mocap] = pose[:3]
        d.mocap_quat[mocap] = pose[3:7]
        d.qpos[qadr] = pose[7:]
        mujoco.mj_kinematics(m, d)
        bodies[i] = d.xpos[bids]
        tips[i] = d.site_xpos[sids]
    return HandKinematics(HAND_BODIES, bodies, tips)


def within_limits(poses: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """Boolean (N,) mask of poses whose joints lie inside the model's limits (± tol)."""
    poses = validate_poses(poses)
    lo, hi = joint_limits()
    j = poses[:, 7:]
    return np.all((j >= lo - tol) & (j <= hi + tol), axis=1)
