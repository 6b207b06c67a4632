"""One grasp's physics test: approach once, then branch the squeezed state into six force trials.

DexGraspBench re-runs the whole approach for each of the six directions; the approach is
deterministic, so simulating it once and restoring its final state (`mj_getState`) gives the
same verdicts with 3200 instead of 4200 steps per passing grasp. `branching=False` keeps the
naive re-run (the benchmark checks both agree).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ragrasp.hand.pose import joints_to_ctrl
from ragrasp.sim.contact_metrics import min_penetration
from ragrasp.sim.scene import GraspScene

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION


@dataclass(frozen=True)
class SimOutcome:
    success: bool
    fail_stage: str  # "" on success, "penetration", or "force:<axis>" of the first failing trial
    delta_pos: float  # [m] at the last check performed
    delta_angle: float  # [deg] at the last check performed
    max_delta_pos: float  # [m] over all checks performed
    steps: int  # mj_step calls spent on this grasp


def _segment(a: np.ndarray, b: np.ndarray, n: int) -> list[np.ndarray]:
    """n waypoints from a (excluded) to b (included): linear xyz + joints, SLERP rotation."""
    t = np.linspace(0.0, 1.0, n + 1)[1:]
    rots = Slerp([0.0, 1.0], Rotation.from_quat(np.stack([a[3:7], b[3:7]]), scalar_first=True))(t)
    quats = rots.as_quat(scalar_first=True)
    out = []
    for k, tk in enumerate(t):
        w = a + tk * (b - a)
        w[3:7] = quats[k]
        out.append(w)
    return out


def _approach(scene: GraspScene, pre: np.ndarray, grasp: np.ndarray, squeeze: np.ndarray) -> int:
    m, d, p = scene.model, scene.data, scene.protocol
    steps = 0
    for a, b in ((pre, grasp), (grasp, squeeze)):
        for wp in _segment(a, b, p.approach_waypoints):
            d.mocap_pos[scene.mocap_id] = wp[:3]
            d.mocap_quat[scene.mocap_id] = wp[3:7]
            d.ctrl[:] = joints_to_ctrl(wp[7:])
            mujoco.mj_step(m, d, nstep=p.approach_substeps)
            steps += p.approach_substeps
    return steps


def approach(scene: GraspScene, pre: np.ndarray, grasp: np.ndarray, squeeze: np.ndarray) -> int:
    """Reset to `pre` and run the protocol's approach (pre -> grasp -> squeeze); returns mj_steps.

    Leaves the scene in the squeezed state the force trials start from (Stage 0 reads the
    load-carrying contacts there to check type labels)."""
    scene.set_pose(pre)
    return _approach(scene, pre, grasp, squeeze)


def _displacement(scene: GraspScene, ref_pos: np.ndarray, ref_quat: np.ndarray) -> tuple[float, float]:
    pos, quat = scene.object_pose()
    dpos = float(np.linalg.norm(pos - ref_pos))
    rel = np.empty(4)
    conj = ref_quat * np.array([1.0, -1.0, -1.0, -1.0])
    mujoco.mju_mulQuat(rel, quat, conj)
    w = min(1.0, abs(float(rel[0])) / float(np.linalg.norm(rel)))
    return dpos, float(np.degrees(2.0 * np.arccos(w)))


def simulate_grasp(
    scene: GraspScene, pre: np.ndarray, grasp: np.ndarray, squeeze: np.ndarray, *, branching: bool = True
) -> SimOutcome:
    """Run the protocol for one (validated) grasp; see module docstring."""
    m, d, p = scene.model, scene.data, scene.protocol
    scene.set_pose(pre)
    ho, hh = min_penetration(scene)
    if ho < -p.max_penetration or hh < -p.max_penetration:
        v = p.penetration_fail_value
        return SimOutcome(False, "penetration", v, v, v, 0)
    ref_pos, ref_quat = scene.object_pose()
    steps = _approach(scene, pre, grasp, squeeze)
    squeezed = np.empty(mujoco.mj_stateSize(m, _STATE))
    mujoco.mj_getState(m, d, squeezed, _STATE)
    force = p.force_accel * scene.object_mass
    dpos = dang = max_dpos = 0.0
    for k, direction in enumerate(p.directions):
        if k > 0 and not branching:
            scene.set_pose(pre)
            steps += _approach(scene, pre, grasp, squeeze)
        else:
            mujoco.mj_setState(m, d, squeezed, _STATE)
        d.xfrc_applied[scene.object_body, :3] = force * np.asarray(direction)
        for _ in range(p.hold_checks):
            mujoco.mj_step(m, d, nstep=p.steps_per_check)
            steps += p.steps_per_check
            dpos, dang = _displacement(scene, ref_pos, ref_quat)
            max_dpos = max(max_dpos, dpos)
            if not (dpos < p.max_displacement and dang < p.max_rotation_deg):
                return SimOutcome(False, f"force:{_axis_name(direction)}", dpos, dang, max_dpos, steps)
    return SimOutcome(True, "", dpos, dang, max_dpos, steps)


def _axis_name(direction) -> str:
    i = int(np.argmax(np.abs(direction)))
    return ("-" if direction[i] < 0 else "+") + "xyz"[i]
