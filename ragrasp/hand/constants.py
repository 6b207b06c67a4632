"""Names, orders and conventions of ragrasp's floating Shadow Hand (the 29-number pose).

Pose vector (DexGraspBench layout): [wrist xyz (3), wrist quaternion w-x-y-z (4), 22 joints].
The wrist frame is the gymnasium-robotics `robot0:palm` body frame: fingers point +z, the palm
faces -y, origin at the palm base. (DexGraspBench/BODex roots sit 0.034 m below the palm along
its z axis: t_ours = t_dgb + R @ [0, 0, PALM_OFFSET]; see `ragrasp.hand.pose.from_dgb_pose`, which
also flips the joints listed in `DGB_JOINT_SIGNS`.)

The 22 joints are in MuJoCo tree order, which is the DexGraspBench order; our names come from the
gymnasium-robotics model, which numbers joints from 0 at the fingertip (FFJ0 = distal) whereas
DexGraspBench/Menagerie number from 1 (FFJ1 = distal).
"""

from __future__ import annotations

PREFIX = "robot0:"

#: Our 22 joint names (gymnasium-robotics), in pose-vector order.
JOINT_NAMES: tuple[str, ...] = (
    "FFJ3", "FFJ2", "FFJ1", "FFJ0",
    "MFJ3", "MFJ2", "MFJ1", "MFJ0",
    "RFJ3", "RFJ2", "RFJ1", "RFJ0",
    "LFJ4", "LFJ3", "LFJ2", "LFJ1", "LFJ0",
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
)  # fmt: skip

#: DexGraspBench / Menagerie names of the same joints, same order (rh_ prefix in their MJCF).
DGB_JOINT_NAMES: tuple[str, ...] = (
    "FFJ4", "FFJ3", "FFJ2", "FFJ1",
    "MFJ4", "MFJ3", "MFJ2", "MFJ1",
    "RFJ4", "RFJ3", "RFJ2", "RFJ1",
    "LFJ5", "LFJ4", "LFJ3", "LFJ2", "LFJ1",
    "THJ5", "THJ4", "THJ3", "THJ2", "THJ1",
)  # fmt: skip

#: Sign of each joint's axis relative to its DexGraspBench/Menagerie twin (q_dgb = sign * q_ours).
#: Checked against Menagerie `shadow_hand/right_hand.xml`: its FF/MF knuckles (J4) and the thumb
#: middle/distal joints (THJ2, THJ1) turn about the opposite axis of gymnasium-robotics' FFJ3/MFJ3,
#: THJ1, THJ0 (e.g. Menagerie THJ1 in [-0.26, 1.57] vs our THJ0 in [-1.57, 0]); all others agree.
DGB_JOINT_SIGNS: tuple[float, ...] = (
    -1, 1, 1, 1,
    -1, 1, 1, 1,
    1, 1, 1, 1,
    1, 1, 1, 1, 1,
    1, 1, 1, -1, -1,
)  # fmt: skip

#: Joint ranges [rad] of the Menagerie `shadow_hand/right_hand.xml` (= the real Shadow Hand E3M5
#: spec and the model BODex, Dexonomy and DexGraspBench simulate), in *their* names and axis
#: directions, pose order. The gymnasium-robotics asset differs in three places (proximal J3 and
#: thumb distal THJ1 start at 0 there instead of -0.262; thumb middle THJ2 is +-0.524 there instead
#: of +-0.698); peer datasets use the Menagerie ranges, so ragrasp's hand does too.
MENAGERIE_RANGES: tuple[tuple[float, float], ...] = (
    (-0.349066, 0.349066), (-0.261799, 1.5708), (0.0, 1.5708), (0.0, 1.5708),  # FFJ4..FFJ1
    (-0.349066, 0.349066), (-0.261799, 1.5708), (0.0, 1.5708), (0.0, 1.5708),  # MFJ4..MFJ1
    (-0.349066, 0.349066), (-0.261799, 1.5708), (0.0, 1.5708), (0.0, 1.5708),  # RFJ4..RFJ1
    (0.0, 0.785398),  # LFJ5 (metacarpal)
    (-0.349066, 0.349066), (-0.261799, 1.5708), (0.0, 1.5708), (0.0, 1.5708),  # LFJ4..LFJ1
    (-1.0472, 1.0472), (0.0, 1.22173), (-0.20944, 0.20944), (-0.698132, 0.698132), (-0.261799, 1.5708),  # THJ5..1
)  # fmt: skip


def _in_our_axes(ranges: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
    """A joint whose axis is flipped (sign -1) has range [-hi, -lo] in our model."""
    return tuple((lo, hi) if s > 0 else (-hi, -lo) for (lo, hi), s in zip(ranges, DGB_JOINT_SIGNS))


#: The ranges ragrasp's simulated hand uses, in our names and axes (`JOINT_NAMES` order): the
#: Menagerie ranges above after the axis flips, e.g. our THJ0 (= Menagerie THJ1 flipped) is
#: [-1.5708, 0.262] where the gymnasium asset has [-1.571, 0]. Set on the model by the builder.
JOINT_RANGES: tuple[tuple[float, float], ...] = _in_our_axes(MENAGERIE_RANGES)

OURS_TO_DGB: dict[str, str] = dict(zip(JOINT_NAMES, DGB_JOINT_NAMES))
DGB_TO_OURS: dict[str, str] = dict(zip(DGB_JOINT_NAMES, JOINT_NAMES))

#: BODex raw output (URDF) puts the 5 thumb joints first; index map URDF -> ours.
BODEX_URDF_ORDER: tuple[str, ...] = DGB_JOINT_NAMES[17:] + DGB_JOINT_NAMES[:17]

N_JOINTS = 22
POSE_DIM = 29
PALM_OFFSET = 0.034  # [m] DexGraspBench root -> palm, along the palm z axis

#: Distal couplings (gymnasium tendon T_xxJ1c): J0 is passive in the original model. ragrasp
#: follows DexGraspBench instead: one position actuator per finger drives the sum J1 + J0
#: through a fixed tendon (coefficients 1, 1) and the split comes from the dynamics.
COUPLED_FINGERS = ("FF", "MF", "RF", "LF")

#: Actuator order (DexGraspBench): thumb first, then FF, MF, RF, LF; 'xxJ1+J0' are tendon actuators.
ACTUATOR_TARGETS: tuple[str, ...] = (
    "THJ4", "THJ3", "THJ2", "THJ1", "THJ0",
    "FFJ3", "FFJ2", "FFJ1+J0",
    "MFJ3", "MFJ2", "MFJ1+J0",
    "RFJ3", "RFJ2", "RFJ1+J0",
    "LFJ4", "LFJ3", "LFJ2", "LFJ1+J0",
)  # fmt: skip

FINGERTIP_SITES = ("S_fftip", "S_mftip", "S_rftip", "S_lftip", "S_thtip")

#: Bodies that count for the contact number CN (DexGraspBench `valid_body_name`).
VALID_CONTACT_BODIES: tuple[str, ...] = (
    "palm",
    "ffproximal", "ffmiddle", "ffdistal",
    "mfproximal", "mfmiddle", "mfdistal",
    "rfproximal", "rfmiddle", "rfdistal",
    "lfmetacarpal", "lfproximal", "lfmiddle", "lfdistal",
    "thproximal", "thmiddle", "thdistal",
)  # fmt: skip

#: Finger prefixes for the per-finger contact distance (CD, CDC).
FINGER_PREFIXES = ("ff", "mf", "rf", "lf", "th")

#: Bodies of the hand in our model (without the robot0: prefix), for filtering contacts.
HAND_BODIES: tuple[str, ...] = (
    "palm",
    "ffknuckle", "ffproximal", "ffmiddle", "ffdistal",
    "mfknuckle", "mfproximal", "mfmiddle", "mfdistal",
    "rfknuckle", "rfproximal", "rfmiddle", "rfdistal",
    "lfmetacarpal", "lfknuckle", "lfproximal", "lfmiddle", "lfdistal",
    "thbase", "thproximal", "thhub", "thmiddle", "thdistal",
)  # fmt: skip
