"""Physical parameters of the floating hand (DexGraspBench `main` values by default)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class HandParams(BaseModel):
    """Actuation and contact parameters; the evaluation protocol embeds one of these."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    kp: float = 5.0  # position-actuator gain [N m / rad]
    force_limit: float = 3.0  # |actuator force| limit [N m]
    damping: float = 0.05
    armature: float = 2e-4
    frictionloss: float = 0.01
    joint_margin: float = 0.0
    solref: tuple[float, float] = (0.005, 1.0)
    solimp: tuple[float, float, float, float, float] = (0.5, 0.99, 0.0001, 0.5, 2.0)
    friction: tuple[float, float, float] = (0.6, 0.02, 1e-4)
    condim: int = 4
    geom_margin: float = 0.0
