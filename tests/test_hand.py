import mujoco
import numpy as np
import pytest

from ragrasp.errors import InvalidPoseError
from ragrasp.hand import DGB_JOINT_NAMES, JOINT_NAMES, forward_kinematics, hand_only_spec, joint_limits, validate_poses
from ragrasp.hand.constants import BODEX_URDF_ORDER, DGB_JOINT_SIGNS, MENAGERIE_RANGES, OURS_TO_DGB, PALM_OFFSET
from ragrasp.hand.kinematics import within_limits
from ragrasp.hand.pose import CTRL_MATRIX, from_dgb_pose, joints_to_ctrl, to_dgb_pose


def identity_pose(joints=None):
    pose = np.zeros(29)
    pose[3] = 1.0
    if joints is not None:
        pose[7:] = joints
    return pose


def test_model_structure():
    m = hand_only_spec().compile()
    assert (m.nq, m.nv, m.nu, m.nmocap) == (22, 22, 18, 1)
    assert [m.joint(i).name.removeprefix("robot0:") for i in range(m.njnt)] == list(JOINT_NAMES)
    # stray 1 mm boxes must not collide; hand geoms never collide with each other via bitmasks
    for name in ("robot0:V_thbase", "robot0:V_thhub"):
        assert m.geom(name).contype == 0 and m.geom(name).conaffinity == 0
    assert np.allclose(m.actuator_gainprm[:, 0], 5.0) and np.allclose(m.actuator_forcerange, [-3, 3])


def test_name_table_is_a_bijection_in_tree_order():
    assert len(set(DGB_JOINT_NAMES)) == 22 and OURS_TO_DGB["FFJ0"] == "FFJ1" and OURS_TO_DGB["THJ4"] == "THJ5"
    assert BODEX_URDF_ORDER[:5] == ("THJ5", "THJ4", "THJ3", "THJ2", "THJ1")


def test_ctrl_mapping_couples_distal_pairs():
    q = np.arange(22, dtype=float)
    ctrl = joints_to_ctrl(q)
    assert ctrl.shape == (18,)
    assert ctrl[7] == q[JOINT_NAMES.index("FFJ1")] + q[JOINT_NAMES.index("FFJ0")]
    assert ctrl[0] == q[JOINT_NAMES.index("THJ4")]
    assert CTRL_MATRIX.sum() == 22  # every joint feeds exactly one actuator


def test_forward_kinematics_matches_model_and_moves_with_wrist():
    base = forward_kinematics(identity_pose())
    assert base.fingertip_pos.shape == (1, 5, 3) and base.body_pos.shape[0] == 1
    assert np.allclose(base.fingertip_pos[0, 0], [0.033, 0.0, 0.191], atol=1e-9)  # ff tip, straight finger
    moved = identity_pose()
    moved[:3] = [0.1, -0.2, 0.3]
    shifted = forward_kinematics(np.stack([identity_pose(), moved]))
    assert np.allclose(shifted.fingertip_pos[1] - shifted.fingertip_pos[0], [0.1, -0.2, 0.3])
    curled = identity_pose()
    curled[7 + JOINT_NAMES.index("FFJ2")] = 1.5
    tip = forward_kinematics(curled).fingertip_pos[0, 0]
    assert tip[1] < -0.05  # fingers curl toward -y (palm side)


def test_joint_limits_shape_and_order():
    lo, hi = joint_limits()
    assert lo.shape == hi.shape == (22,) and np.all(lo < hi)
    assert hi[JOINT_NAMES.index("LFJ4")] == pytest.approx(0.785, abs=1e-3)


def test_joint_limits_are_menagerie_ranges_in_our_axes():
    """The compiled model carries the Menagerie / real Shadow Hand ranges, flipped where our axis is."""
    lo, hi = joint_limits()
    for name in ("FFJ2", "MFJ2", "RFJ2", "LFJ2"):  # DGB J3 (proximal flexion): -0.262, not gymnasium's 0
        assert lo[JOINT_NAMES.index(name)] == pytest.approx(-0.261799)
    # our THJ0 is Menagerie THJ1 about the opposite axis: [-0.262, 1.571] -> [-1.571, 0.262]
    assert (lo[JOINT_NAMES.index("THJ0")], hi[JOINT_NAMES.index("THJ0")]) == pytest.approx((-1.5708, 0.261799))
    assert (lo[JOINT_NAMES.index("THJ1")], hi[JOINT_NAMES.index("THJ1")]) == pytest.approx((-0.698132, 0.698132))
    signs = np.asarray(DGB_JOINT_SIGNS)
    ranges = np.array(MENAGERIE_RANGES)
    dgb_lo = np.where(signs > 0, lo, -hi)
    dgb_hi = np.where(signs > 0, hi, -lo)
    assert np.allclose(dgb_lo, ranges[:, 0]) and np.allclose(dgb_hi, ranges[:, 1])


def test_bodex_like_pose_with_negative_j3_and_thj1_is_inside_limits():
    """Peer grasps with DGB J3 / THJ1 slightly below 0 (the gymnasium lower limit) are legal poses."""
    dgb = np.zeros(29)
    dgb[3] = 1.0
    dgb[7:] = [(a + b) / 2 for a, b in MENAGERIE_RANGES]
    dgb[7 + DGB_JOINT_NAMES.index("FFJ3")] = -0.083
    dgb[7 + DGB_JOINT_NAMES.index("THJ1")] = -0.082
    assert within_limits(from_dgb_pose(dgb)).all()
    dgb[7 + DGB_JOINT_NAMES.index("THJ1")] = -0.30  # past Menagerie's -0.262 as well
    assert not within_limits(from_dgb_pose(dgb)).any()


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda p: p.__setitem__(0, np.nan), "wrist position"),
        (lambda p: p.__setitem__(slice(3, 7), 0.0), "zero wrist quaternion"),
        (lambda p: p.__setitem__(7 + 5, np.inf), "joint MFJ2"),
    ],
)
def test_validate_rejects_bad_poses_with_clear_errors(mutate, message):
    pose = identity_pose()
    mutate(pose)
    with pytest.raises(InvalidPoseError, match=message):
        validate_poses(np.stack([identity_pose(), pose]), record_ids=["ok", "bad"])
    with pytest.raises(InvalidPoseError, match="shape"):
        validate_poses(np.zeros((2, 28)))


def test_validate_normalises_quaternion():
    pose = identity_pose()
    pose[3:7] = [2.0, 0.0, 0.0, 0.0]
    assert np.allclose(validate_poses(pose)[0, 3:7], [1, 0, 0, 0])


def test_dgb_root_offset_round_trip():
    rng = np.random.default_rng(0)
    poses = np.tile(identity_pose(), (5, 1))
    q = rng.normal(size=(5, 4))
    poses[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    ours = from_dgb_pose(poses)
    assert np.allclose(np.linalg.norm(ours[:, :3] - poses[:, :3], axis=1), PALM_OFFSET)
    assert np.allclose(to_dgb_pose(ours), poses)
    # flipped-axis joints change sign, the others are copied
    joints = from_dgb_pose(np.concatenate([identity_pose()[:7], np.arange(1, 23)]))[7:]
    assert joints[JOINT_NAMES.index("THJ0")] == -22 and joints[JOINT_NAMES.index("FFJ3")] == -1
    assert joints[JOINT_NAMES.index("FFJ2")] == 2 and joints[JOINT_NAMES.index("RFJ3")] == 9
    # identity rotation: the palm is 0.034 m above the DGB root along z
    assert np.allclose(from_dgb_pose(identity_pose())[:3], [0, 0, PALM_OFFSET])


def test_dgb_root_offset_is_along_the_wrists_own_z_axis_for_any_quaternion_scale():
    """The shift is written out in numpy (no scipy import in `ragrasp grasp`): it must equal scipy's
    rotation of +z by the normalised quaternion, unnormalised quaternions included."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(1)
    poses = np.tile(identity_pose(), (200, 1))
    poses[:, :3] = rng.normal(size=(200, 3))
    poses[:, 3:7] = rng.normal(size=(200, 4)) * rng.uniform(0.2, 3.0, size=(200, 1))
    want = poses[:, :3] + Rotation.from_quat(poses[:, 3:7], scalar_first=True).apply([0.0, 0.0, PALM_OFFSET])
    np.testing.assert_allclose(from_dgb_pose(poses)[:, :3], want, rtol=0, atol=1e-15)


def test_model_compiles_to_xml_and_back():
    spec = hand_only_spec()
    spec.compile()
    m2 = mujoco.MjModel.from_xml_string(spec.to_xml())
    assert m2.nu == 18 and m2.nq == 22


def test_joint_limits_are_exactly_the_compiled_models_ranges():
    """`ragrasp.hand.limits` reads the builder's range table instead of compiling the hand (no MuJoCo in
    `ragrasp grasp`'s main process): the compiled model must carry exactly those ranges, in pose order."""
    from ragrasp.hand.constants import PREFIX
    from ragrasp.hand.kinematics import _hand_model

    m = _hand_model()
    compiled = np.array([m.joint(PREFIX + n).range for n in JOINT_NAMES])
    lo, hi = joint_limits()
    assert np.array_equal(compiled[:, 0], lo) and np.array_equal(compiled[:, 1], hi)
    assert lo.dtype == hi.dtype == np.float64
