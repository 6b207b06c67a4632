"""The hand's joint limits as arrays, read from the table the hand model is built from.

Why not from the compiled model: compiling the hand needs MuJoCo (its import and the compile are
0.27 s CPU of every `ragrasp grasp`, whose main process otherwise simulates and renders nothing),
and the compiled ranges are exactly `constants.JOINT_RANGES`, which `builder` sets on every joint
(`tests/test_hand.py` compares the two, so a builder change that moved a range would be caught).
"""

from __future__ import annotations

import numpy as np

from ragrasp.hand.constants import JOINT_RANGES

__all__ = ["joint_limits"]


def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) joint limits [rad] of the 22 joints, pose order (fresh arrays each call)."""
    ranges = np.array(JOINT_RANGES, dtype=np.float64)
    return ranges[:, 0].copy(), ranges[:, 1].copy()
