"""The grasp scene: floating hand + one free object, compiled with the protocol's options.

`GraspScene` resolves every id once (object body, free-joint address, hand joints, geom groups)
so the evaluator's hot loop indexes arrays only.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ragrasp.hand.builder import HAND_BASE, add_floating_hand
from ragrasp.hand.constants import FINGER_PREFIXES, HAND_BODIES, JOINT_NAMES, PREFIX, VALID_CONTACT_BODIES
from ragrasp.objects.asset import ObjectAsset
from ragrasp.sim.object_spec import OBJECT_BODY, add_object_body
from ragrasp.sim.protocol import EvalProtocol

_INTEGRATORS = {"implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST, "euler": mujoco.mjtIntegrator.mjINT_EULER,
                "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT, "rk4": mujoco.mjtIntegrator.mjINT_RK4}  # fmt: skip
_CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}


def build_scene_spec(asset: ObjectAsset, protocol: EvalProtocol, massless_view: bool = False) -> mujoco.MjSpec:
    """MjSpec of hand + object with the protocol's physics options (gravity off); ``massless_view`` for a
    scene only posed and rendered, never stepped (`add_object_body`)."""
    w = mujoco.MjSpec()
    w.option.timestep = protocol.timestep
    w.option.integrator = _INTEGRATORS[protocol.integrator]
    w.option.cone = _CONES[protocol.cone]
    w.option.impratio = protocol.impratio
    w.option.noslip_iterations = protocol.noslip_iterations
    w.option.gravity = [0.0, 0.0, 0.0]
    w.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_GRAVITY
    add_floating_hand(w, protocol.hand)
    body = add_object_body(w, asset, massless_view=massless_view)
    for geom in body.geoms:
        geom.friction = list(protocol.object_friction)
        geom.condim = protocol.object_condim
        geom.margin = 0.0
        geom.gap = 0.0
    return w


@dataclass
class GraspScene:
    """A compiled scene plus the ids the evaluator and metrics need."""

    asset: ObjectAsset
    protocol: EvalProtocol
    model: mujoco.MjModel
    data: mujoco.MjData
    mocap_id: int
    object_body: int
    object_qadr: int
    joint_qadr: np.ndarray  # (22,) qpos addresses of the hand joints, pose order
    object_geoms: np.ndarray  # geom ids of the object
    hand_geom_body: dict[int, str]  # hand collision geom id -> hand body short name
    object_mass: float

    @classmethod
    def build(cls, asset: ObjectAsset, protocol: EvalProtocol | None = None) -> "GraspScene":
        protocol = protocol or EvalProtocol()
        return cls.from_spec(asset, protocol, build_scene_spec(asset, protocol))

    @classmethod
    def from_spec(cls, asset: ObjectAsset, protocol: EvalProtocol, spec: mujoco.MjSpec) -> "GraspScene":
        """The scene of a `build_scene_spec` spec that a caller changed before compiling (pictures
        drop unused textures: `ragrasp.sim.render.grasp_renderer`)."""
        model = spec.compile()
        data = mujoco.MjData(model)
        obj = model.body(OBJECT_BODY).id
        hand_bodies = {model.body(PREFIX + b).id: b for b in HAND_BODIES}
        hand_geoms = {g: hand_bodies[int(model.geom_bodyid[g])] for g in range(model.ngeom)
                      if int(model.geom_bodyid[g]) in hand_bodies and model.geom(g).name.startswith(PREFIX + "C_")}  # fmt: skip
        return cls(
            asset=asset,
            protocol=protocol,
            model=model,
            data=data,
            mocap_id=int(model.body(HAND_BASE).mocapid[0]),
            object_body=obj,
            object_qadr=int(model.jnt_qposadr[model.body_jntadr[obj]]),
            joint_qadr=np.array([model.jnt_qposadr[model.joint(PREFIX + n).id] for n in JOINT_NAMES]),
            object_geoms=np.flatnonzero(model.geom_bodyid == obj),
            hand_geom_body=hand_geoms,
            object_mass=asset.mass,
        )

    def set_pose(self, pose: np.ndarray) -> None:
        """Reset the data to `pose` (hand at rest, object at the identity), ctrl at the pose."""
        from ragrasp.hand.pose import joints_to_ctrl

        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.mocap_pos[self.mocap_id] = pose[:3]
        d.mocap_quat[self.mocap_id] = pose[3:7]
        d.qpos[self.joint_qadr] = pose[7:]
        d.qpos[self.object_qadr : self.object_qadr + 7] = (0, 0, 0, 1, 0, 0, 0)
        d.ctrl[:] = joints_to_ctrl(pose[7:])
        mujoco.mj_forward(m, d)

    def object_pose(self) -> tuple[np.ndarray, np.ndarray]:
        q = self.data.qpos[self.object_qadr : self.object_qadr + 7]
        return q[:3].copy(), q[3:7].copy()


VALID_BODY_SET = frozenset(VALID_CONTACT_BODIES)
FINGERS = FINGER_PREFIXES
