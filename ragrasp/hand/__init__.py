"""The floating Shadow Hand: model building, pose conventions, kinematics."""

from ragrasp.hand.builder import HAND_BASE, add_floating_hand, hand_only_spec
from ragrasp.hand.constants import DGB_JOINT_NAMES, JOINT_NAMES, POSE_DIM
from ragrasp.hand.kinematics import forward_kinematics, joint_limits, within_limits
from ragrasp.hand.params import HandParams
from ragrasp.hand.pose import joints_to_ctrl, validate_poses

__all__ = [
    "DGB_JOINT_NAMES", "HAND_BASE", "JOINT_NAMES", "POSE_DIM", "HandParams", "add_floating_hand",
    "forward_kinematics", "hand_only_spec", "joint_limits", "joints_to_ctrl", "validate_poses", "within_limits",
]  # fmt: skip
