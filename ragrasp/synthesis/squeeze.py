"""QP-balanced squeeze (Dexonomy `get_squeeze_qpos`): an inverse P-control target.

With the QP contact forces f_c (force on the object at hand contact point p_c, total normal
force 1) scaled by `force_scale` (10 -> about 10 N), the joint torques that hold them are
tau = sum_c J_c^T f_c (+ J_r^T of the torsional moments), J_c the hand-point Jacobian of the
contact's body. A position servo of gain kp produces kp * (ctrl - q) on its actuator, and a
tendon actuator (J1 + J0) spreads one force over two joints, so

    dq_j = tau_j / (kp * sum of the moment row of joint j's actuator)   (1 or 2)

and squeeze = grasp + dq on the joints, wrist unchanged. The servos then press with a force
pattern in equilibrium on the object instead of a fixed joint delta.

ragrasp addition: grasps are saved at the synthesis gap (~1 mm), and for our kp = 5 servos a
1 mm gap at a 5 cm lever eats ~2 N of a contact's squeeze force, so a QP force spread over
many contacts would never press. `gap_closing_delta` adds the damped least-squares joint
motion that moves every contact point across its gap along its normal first, and
`palm_press` moves the wrist itself toward the object where the palm touches: no joint moves the
palm, so without it the palm of a power grasp only carries load if the fingers pull the object in.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ragrasp.hand.constants import JOINT_NAMES, PREFIX
from ragrasp.hand.pose import CTRL_MATRIX
from ragrasp.sim.scene import GraspScene

_ACT_OF_JOINT = np.argmax(CTRL_MATRIX, axis=0)  # (22,) actuator driving each joint
ROW_SUM = CTRL_MATRIX.sum(axis=1)[_ACT_OF_JOINT]  # (22,) 1 for joint actuators, 2 for tendons


def contact_joint_torques(scene: GraspScene, pose: np.ndarray, bodies, points, forces, torques=None) -> np.ndarray:
    """tau (22,) = sum_c J_c^T f_c (+ J_r^T t_c) at `pose` for forces applied *by* the hand."""
    m, d = scene.model, scene.data
    scene.set_pose(np.asarray(pose, dtype=float))
    dadr = np.array([m.jnt_dofadr[m.joint(PREFIX + n).id] for n in JOINT_NAMES])
    jacp = np.zeros((3, m.nv))
    jacr = np.zeros((3, m.nv))
    tau = np.zeros(len(JOINT_NAMES))
    for k, (body, p, f) in enumerate(zip(bodies, points, forces)):
        b = m.body(PREFIX + body).id
        mujoco.mj_jac(m, d, jacp, jacr, np.asarray(p, dtype=float), b)
        tau += jacp[:, dadr].T @ np.asarray(f, dtype=float)
        if torques is not None:
            tau += jacr[:, dadr].T @ np.asarray(torques[k], dtype=float)
    return tau


def _jacobians(scene: GraspScene, bodies, points) -> np.ndarray:
    """(C, 3, 22) hand-point Jacobians over the joints at the current state."""
    m, d = scene.model, scene.data
    dadr = np.array([m.jnt_dofadr[m.joint(PREFIX + n).id] for n in JOINT_NAMES])
    jacp = np.zeros((3, m.nv))
    out = np.zeros((len(bodies), 3, len(JOINT_NAMES)))
    for k, (body, p) in enumerate(zip(bodies, points)):
        mujoco.mj_jac(m, d, jacp, None, np.asarray(p, dtype=float), m.body(PREFIX + body).id)
        out[k] = jacp[:, dadr]
    return out


def gap_closing_delta(scene: GraspScene, pose: np.ndarray, bodies, points, normals, gaps,
                      damping: float = 1e-5) -> np.ndarray:
    """Joint offset (22,) moving each contact point by max(gap, 0) along its (into-object) normal."""
    if len(bodies) == 0:
        return np.zeros(len(JOINT_NAMES))
    scene.set_pose(np.asarray(pose, dtype=float))
    jac = _jacobians(scene, bodies, points).reshape(-1, len(JOINT_NAMES))
    target = (np.maximum(np.asarray(gaps, dtype=float), 0.0)[:, None] * np.asarray(normals, dtype=float)).ravel()
    lhs = jac.T @ jac + damping * np.eye(jac.shape[1])
    return np.linalg.solve(lhs, jac.T @ target)


def palm_press(normals, gaps, push: float) -> np.ndarray:
    """Wrist offset (3,) for the squeeze: the palm contacts' mean gap plus `push` along their mean
    (into-object) normal; zeros without palm contacts."""
    if len(normals) == 0:
        return np.zeros(3)
    n = np.mean(np.asarray(normals, dtype=float), axis=0)
    n /= np.linalg.norm(n)
    return (max(0.0, float(np.mean(gaps))) + push) * n


def squeeze_delta(tau: np.ndarray, kp: float) -> np.ndarray:
    """Joint targets offset dq (22,) that make the servos produce `tau` (see module docstring)."""
    return np.asarray(tau, dtype=float) / (kp * ROW_SUM)


def squeeze_pose(scene: GraspScene, grasp: np.ndarray, bodies, points, forces, torques=None,
                 force_scale: float = 10.0, normals=None, gaps=None) -> np.ndarray:
    """The squeeze 29-vector for a grasp and its QP forces (force on the object, total normal 1).

    With `normals` and `gaps` (per contact), the gap-closing offset is added (module docstring).
    """
    f = force_scale * np.asarray(forces, dtype=float)
    t = None if torques is None else force_scale * np.asarray(torques, dtype=float)
    tau = contact_joint_torques(scene, grasp, bodies, points, f, t)
    out = np.array(grasp, dtype=float, copy=True)
    out[7:] += squeeze_delta(tau, scene.protocol.hand.kp)
    if normals is not None and gaps is not None:
        out[7:] += gap_closing_delta(scene, grasp, bodies, points, normals, gaps)
    return out
