"""The floating Shadow Hand: model building, pose conventions, kinematics."""

from ragrasp.lazy import lazy_exports

_WHERE = {
    "HAND_BASE": "builder", "add_floating_hand": "builder", "hand_only_spec": "builder",
    "DGB_JOINT_NAMES": "constants", "JOINT_NAMES": "constants", "POSE_DIM": "constants",
    "forward_kinematics": "kinematics", "joint_limits": "limits", "within_limits": "kinematics",
    "HandParams": "params", "joints_to_ctrl": "pose", "validate_poses": "pose",
}  # fmt: skip
__getattr__, __dir__, __all__ = lazy_exports(__name__, _WHERE)
