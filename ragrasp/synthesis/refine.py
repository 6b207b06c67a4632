"""MuJoCo contact-spring refinement (Dexonomy `gen_grasp.py` / `MuJoCo_OptEnv`), object pinned.

The synthesis scene is not the test scene:
- the object has no free joint (pinned), and its geoms get a 1 mm margin so fingers stop 1 mm
  short of the surface (the grasp is saved at a 1 mm gap);
- every contact is frictionless (condim 1, pyramidal cone) and stiff (solimp [0.9, 0.99, 0.001],
  solref [0.005, 1]); timestep 2 ms, gravity off, implicitfast;
- the hand base has a free joint held by a very soft weld to a mocap target
  (solimp [0.01, 0.095, 1, 0.5, 2], torquescale 10), so the whole hand drifts under the springs;
- the hand is compliant: every substep sets ctrl = the current joint angles and the finger
  velocities to 0. The wrist keeps its velocity under a strong damping instead (an admittance,
  ~5 cm/s at 5 N): with qvel = 0 every step a 0.7 kg hand would creep < 1 cm in 200 steps and
  palm contacts of power grasps would never close.

Loop: `outer` x `inner` steps; at each template contact a spring pulls the hand pad point toward
its closest object surface point (recomputed every outer step), 500 N/m along the surface
normal and 100 N/m tangentially (x `palm_gain` for palm contacts, which move the whole wrist);
stop early once the contact residual (mean + max) stops improving and nothing penetrates.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from ragrasp.hand.builder import HAND_BASE, add_floating_hand
from ragrasp.hand.constants import JOINT_NAMES, PREFIX
from ragrasp.hand.params import HandParams
from ragrasp.hand.pose import CTRL_MATRIX
from ragrasp.objects.asset import ObjectAsset
from ragrasp.sim.object_spec import add_object_body
from ragrasp.synthesis.config import RefineConfig
from ragrasp.synthesis.sdf import ObjectSDF
from ragrasp.synthesis.templates import GraspTemplate
from ragrasp.synthesis.vec import cross3

SYN_TARGET = "syn_target"
SYN_ROOT = "syn_root"
STIFF_SOLIMP = (0.9, 0.99, 0.001, 0.5, 2.0)
STIFF_SOLREF = (0.005, 1.0)
SOFT_WELD_SOLIMP = (0.01, 0.095, 1.0, 0.5, 2.0)


class SynthesisScene:
    """The compiled synthesis model of one object (see module docstring) plus its ids."""

    def __init__(self, asset: ObjectAsset, sdf: ObjectSDF | None = None, cfg: RefineConfig | None = None) -> None:
        self.asset = asset
        self.sdf = sdf or ObjectSDF.from_asset(asset)
        self.cfg = cfg or RefineConfig()
        self.model = _build_model(asset, self.cfg)
        m = self.model
        self.data = mujoco.MjData(m)
        self.base = m.body(HAND_BASE).id
        root = m.joint(SYN_ROOT).id
        self.root_qadr = int(m.jnt_qposadr[root])
        self.root_dadr = int(m.jnt_dofadr[root])
        self.target = int(m.body(SYN_TARGET).mocapid[0])
        self.joint_qadr = np.array([m.jnt_qposadr[m.joint(PREFIX + n).id] for n in JOINT_NAMES])
        self.joint_dadr = np.array([m.jnt_dofadr[m.joint(PREFIX + n).id] for n in JOINT_NAMES])
        ids = [m.joint(PREFIX + n).id for n in JOINT_NAMES]
        self.joint_lo, self.joint_hi = m.jnt_range[ids, 0].copy(), m.jnt_range[ids, 1].copy()
        self.hard_limits = False  # hold the joints inside their ranges after every step (see `settle`)
        obj = m.body("object").id
        self.object_geoms = np.flatnonzero(m.geom_bodyid == obj)
        self.body_id = {m.body(i).name.removeprefix(PREFIX): i for i in range(m.nbody)}
        lin, ang = self.cfg.wrist_damping
        m.dof_damping[self.root_dadr : self.root_dadr + 6] = [lin, lin, lin, ang, ang, ang]

    # -- state helpers ---------------------------------------------------------------------
    def set_state(self, pose: np.ndarray) -> None:
        """Hand at the 29-vector `pose` (weld target there too), at rest."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.root_qadr : self.root_qadr + 3] = pose[:3]
        d.qpos[self.root_qadr + 3 : self.root_qadr + 7] = pose[3:7]
        d.qpos[self.joint_qadr] = pose[7:]
        d.mocap_pos[self.target] = pose[:3]
        d.mocap_quat[self.target] = pose[3:7]
        d.ctrl[:] = CTRL_MATRIX @ pose[7:]
        self.set_margin(self.cfg.margin)
        mujoco.mj_forward(m, d)

    def pose(self) -> np.ndarray:
        d = self.data
        q = d.qpos[self.root_qadr : self.root_qadr + 7].copy()
        q[3:7] /= np.linalg.norm(q[3:7])
        return np.concatenate([q, d.qpos[self.joint_qadr]])

    def set_margin(self, margin: float) -> None:
        self.model.geom_margin[self.object_geoms] = margin

    def compliant_step(self, nstep: int = 1) -> None:
        """ctrl = current joints, finger qvel = 0, then step (the Dexonomy 'stable' hand)."""
        m, d = self.model, self.data
        qpos, qvel, ctrl, qadr, dadr = d.qpos, d.qvel, d.ctrl, self.joint_qadr, self.joint_dadr
        for _ in range(nstep):
            ctrl[:] = CTRL_MATRIX @ qpos[qadr]
            qvel[dadr] = 0.0
            mujoco.mj_step(m, d)
            if self.hard_limits:
                qpos[qadr] = np.clip(qpos[qadr], self.joint_lo, self.joint_hi)

    def contact_points(self, tmpl: GraspTemplate) -> np.ndarray:
        """World positions (C, 3) of the template's pad points at the current state."""
        d = self.data
        out = np.empty((len(tmpl.contacts), 3))
        for k, c in enumerate(tmpl.contacts):
            b = self.body_id[c.body]
            out[k] = d.xpos[b] + d.xmat[b].reshape(3, 3) @ np.asarray(c.point)
        return out

    def hand_object_distances(self, query_margin: float) -> np.ndarray:
        """Signed distances of the hand-object geom pairs closer than `query_margin` (after forward)."""
        m, d = self.model, self.data
        saved = m.geom_margin[self.object_geoms].copy()
        m.geom_margin[self.object_geoms] = query_margin
        mujoco.mj_forward(m, d)
        m.geom_margin[self.object_geoms] = saved
        obj = set(self.object_geoms.tolist())
        out = [c.dist for c in d.contact[: d.ncon] if (c.geom1 in obj) != (c.geom2 in obj)]
        return np.array(out)


def _build_model(asset: ObjectAsset, cfg: RefineConfig) -> mujoco.MjModel:
    w = mujoco.MjSpec()
    w.option.timestep = cfg.timestep
    w.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    w.option.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    w.option.gravity = [0.0, 0.0, 0.0]
    w.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_GRAVITY
    params = HandParams(condim=1, solimp=STIFF_SOLIMP, solref=STIFF_SOLREF, frictionloss=0.0, joint_margin=0.0)
    base = add_floating_hand(w, params)
    base.mocap = False
    base.add_freejoint(name=SYN_ROOT)
    w.worldbody.add_body(name=SYN_TARGET, mocap=True)
    eq = w.add_equality(name="syn_weld")
    eq.type = mujoco.mjtEq.mjEQ_WELD
    eq.objtype = mujoco.mjtObj.mjOBJ_BODY
    eq.name1, eq.name2 = SYN_TARGET, HAND_BASE
    eq.solimp = list(SOFT_WELD_SOLIMP)
    data = np.zeros(11)
    data[10] = cfg.weld_torquescale
    eq.data = list(data) + [0.0] * (len(eq.data) - 11)
    body = add_object_body(w, asset, free=False)
    for g in body.geoms:
        g.condim = 1
        g.solimp = list(STIFF_SOLIMP)
        g.solref = list(STIFF_SOLREF)
        g.margin = cfg.margin
        g.gap = 0.0
    return w.compile()


@dataclass(frozen=True)
class RefineOutcome:
    pose: np.ndarray  # (29,) refined grasp (wrist = palm frame, object frame = world)
    residual: float  # mean |pad distance to the surface| at the end [m]
    max_residual: float
    outer_steps: int


def wrist_pose(rot: np.ndarray, pos: np.ndarray, joints: np.ndarray) -> np.ndarray:
    quat = Rotation.from_matrix(rot).as_quat(scalar_first=True)
    return np.concatenate([pos, quat, joints])


def refine(scene: SynthesisScene, tmpl: GraspTemplate, rot: np.ndarray, pos: np.ndarray) -> RefineOutcome:
    """Spring-refine one fitted init (wrist rotation/position in the object frame)."""
    return _spring_loop(scene, tmpl, wrist_pose(rot, pos, tmpl.joints), scene.cfg.outer, scene.cfg.min_outer)


def settle(scene: SynthesisScene, tmpl: GraspTemplate, pose: np.ndarray, outer: int = 6) -> RefineOutcome:
    """Continue the springs from `pose` with the joints held inside their ranges (hard limits).

    MuJoCo's limits are soft, so `refine` can leave a joint up to ~0.02 rad past its range.
    Clipping such a pose and stopping there can make fingers collide (measured: Power Sphere on
    a 7 cm cube, the little finger's LFJ3 / LFJ4 clipped by 0.013-0.018 rad then met the middle
    finger, 1.5 mm). Settling the clipped pose lets the other joints and the wrist adapt."""
    clipped = pose.copy()
    clipped[7:] = np.clip(pose[7:], scene.joint_lo, scene.joint_hi)
    scene.hard_limits = True
    try:
        return _spring_loop(scene, tmpl, clipped, outer, min(outer, 2))
    finally:
        scene.hard_limits = False


def _spring_loop(scene: SynthesisScene, tmpl: GraspTemplate, start: np.ndarray, outer: int,
                 min_outer: int) -> RefineOutcome:  # fmt: skip
    cfg = scene.cfg
    m, d = scene.model, scene.data
    scene.set_state(start)
    bodies = np.array([scene.body_id[c.body] for c in tmpl.contacts])
    local = np.array([c.point for c in tmpl.contacts], dtype=float)[:, :, None]  # (C, 3, 1)
    gain = np.array([cfg.palm_gain if c.body in ("palm", "lfmetacarpal") else 1.0 for c in tmpl.contacts])[:, None]
    prev = np.inf
    res = np.zeros(len(bodies))
    k = 0
    # every spring at once: a force f at pad point x on body b is the force f plus the torque
    # (x - com_b) x f at b's centre of mass, i.e. rows of `xfrc_applied` (the inner loop runs ~10^5
    # times per scene; one Python-level mj_applyFT per spring was most of the refine's own time)
    xpos, xmat, xipos, xfrc = d.xpos, d.xmat, d.xipos, d.xfrc_applied
    for k in range(1, outer + 1):
        x = scene.contact_points(tmpl)
        q = scene.sdf.query(x)
        target, n = q.closest, q.normal
        res = np.abs(q.dist)
        score = float(res.mean() + res.max())
        if prev - score < cfg.early_tol and k > min_outer and not _penetrating(scene):
            break
        prev = score
        for _ in range(cfg.inner):
            xw = xpos[bodies] + np.matmul(xmat[bodies].reshape(-1, 3, 3), local)[:, :, 0]
            delta = target - xw
            dn = np.sum(delta * n, axis=1, keepdims=True)
            f = gain * (cfg.k_normal * dn * n + cfg.k_tangent * (delta - dn * n))
            xfrc[:] = 0.0
            np.add.at(xfrc, bodies, np.concatenate([f, cross3(xw - xipos[bodies], f)], axis=1))
            scene.compliant_step()
    xfrc[:] = 0.0
    mujoco.mj_forward(m, d)
    x = scene.contact_points(tmpl)
    res = np.abs(scene.sdf.query(x).dist)
    return RefineOutcome(scene.pose(), float(res.mean()), float(res.max()), k)


def _penetrating(scene: SynthesisScene) -> bool:
    d = scene.data
    return any(c.dist < 0 for c in d.contact[: d.ncon])
