"""The canonical 29-number hand pose: validation, ctrl mapping, frame conversions.

Layout: [wrist xyz (3), wrist quaternion w-x-y-z (4), 22 joints in `JOINT_NAMES` order].
"""

from __future__ import annotations

import numpy as np

from ragrasp.errors import InvalidPoseError
from ragrasp.hand.constants import ACTUATOR_TARGETS, DGB_JOINT_SIGNS, JOINT_NAMES, N_JOINTS, PALM_OFFSET, POSE_DIM

_JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}


def validate_poses(poses: np.ndarray, what: str = "pose", record_ids: list | None = None) -> np.ndarray:
    """Return `poses` as an (N, 29) float64 array with unit quaternions, or raise InvalidPoseError.

    Accepts a single (29,) vector too. The error names the record (index or id from `record_ids`)
    and the field (wrist position / quaternion / joint name) that is wrong.
    """
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != POSE_DIM:
        raise InvalidPoseError(f"{what}: expected shape (N, {POSE_DIM}) or ({POSE_DIM},), got {np.shape(poses)}")
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = map(int, np.argwhere(bad)[0])
        raise InvalidPoseError(f"{what}: record {_rid(row, record_ids)} has a non-finite value in {_field(col)}")
    norms = np.linalg.norm(arr[:, 3:7], axis=1)
    if (norms < 1e-9).any():
        row = int(np.argmax(norms < 1e-9))
        raise InvalidPoseError(f"{what}: record {_rid(row, record_ids)} has a zero wrist quaternion (w-x-y-z)")
    out = arr.copy()
    out[:, 3:7] /= norms[:, None]
    return out


def _rid(row: int, record_ids: list | None) -> str:
    return f"{row} ({record_ids[row]!r})" if record_ids is not None else str(row)


def _field(col: int) -> str:
    if col < 3:
        return f"wrist position [{col}]"
    if col < 7:
        return f"wrist quaternion [{col - 3}]"
    return f"joint {JOINT_NAMES[col - 7]}"


def ctrl_matrix() -> np.ndarray:
    """(18, 22) map from joint angles to actuator targets: joints 1:1, tendons J1 + J0."""
    mat = np.zeros((len(ACTUATOR_TARGETS), N_JOINTS))
    for a, target in enumerate(ACTUATOR_TARGETS):
        if target.endswith("+J0"):
            finger = target[:2]
            mat[a, _JOINT_INDEX[f"{finger}J1"]] = 1.0
            mat[a, _JOINT_INDEX[f"{finger}J0"]] = 1.0
        else:
            mat[a, _JOINT_INDEX[target]] = 1.0
    return mat


CTRL_MATRIX = ctrl_matrix()


def joints_to_ctrl(joints: np.ndarray) -> np.ndarray:
    """Actuator targets for joint angles (..., 22) -> (..., 18)."""
    return np.asarray(joints) @ CTRL_MATRIX.T


def from_dgb_pose(poses: np.ndarray) -> np.ndarray:
    """DexGraspBench/Dexonomy 29-vectors (..., 29) -> ragrasp's.

    The root moves up to the palm (t + R [0, 0, 0.034]) and the joints whose axes are flipped
    between the Menagerie and gymnasium-robotics models change sign (`DGB_JOINT_SIGNS`).
    """
    out = _shift_root(poses, +PALM_OFFSET)
    out[..., 7:] *= _SIGNS
    return out


def to_dgb_pose(poses: np.ndarray) -> np.ndarray:
    """Inverse of `from_dgb_pose`: ragrasp 29-vectors -> DexGraspBench layout and frame."""
    out = _shift_root(poses, -PALM_OFFSET)
    out[..., 7:] *= _SIGNS
    return out


_SIGNS = np.asarray(DGB_JOINT_SIGNS, dtype=np.float64)


def _shift_root(poses: np.ndarray, dz: float) -> np.ndarray:
    """Move each root by ``dz`` along its own z axis: the third column of the rotation of the (normalised)
    wxyz quaternion. Written out rather than through `scipy.spatial.transform.Rotation`, whose package
    import (kd-trees, sparse matrices: 0.6 s) would be paid by every `ragrasp grasp` for one column."""
    arr = np.array(poses, dtype=np.float64, copy=True)
    flat = arr.reshape(-1, POSE_DIM)
    q = flat[:, 3:7] / np.linalg.norm(flat[:, 3:7], axis=1, keepdims=True)
    w, x, y, z = q.T
    z_axis = np.stack([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)], axis=1)
    flat[:, :3] += dz * z_axis
    return arr


def rotation_facing(approach: np.ndarray, roll: float) -> np.ndarray:
    """Wrist rotation (3x3) whose palm normal (-y) points along `approach`, rolled by `roll` about it.

    The palm faces -y and the fingers point +z in the hand frame; this is the natural way to aim
    the hand at a surface point for grasp initialisation.
    """
    a = np.asarray(approach, dtype=float)
    a = a / np.linalg.norm(a)
    helper = np.array([0.0, 0.0, 1.0]) if abs(a[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    z0 = np.cross(a, helper)
    z0 /= np.linalg.norm(z0)
    z = np.cos(roll) * z0 + np.sin(roll) * np.cross(a, z0)
    y = -a
    return np.stack([np.cross(y, z), y, z], axis=1)


def make_pose(position, quat_wxyz, joints) -> np.ndarray:
    """Assemble one 29-vector from its parts (convenience for tests and templates)."""
    return np.concatenate([np.asarray(position, float), np.asarray(quat_wxyz, float), np.asarray(joints, float)])
