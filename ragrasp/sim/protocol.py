"""Every number of the grasp-evaluation protocol, in one place.

Defaults are DexGraspBench `main` (specs/eval_protocol.md §1): dt 4 ms, implicitfast, elliptic cone,
impratio 10, noslip 2, friction [0.6, 0.02], condim 4, pregrasp->grasp and grasp->squeeze as two
linear segments of 10 waypoints x 10 steps, then a constant 10 m/s^2 x mass world-frame force
along each of -x, +x, -y, +y, -z, +z for 2 s checked every 0.2 s; success iff every check has
displacement < 5 cm and rotation < 15 deg; > 1 cm penetration at the pre-grasp pose fails.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from ragrasp.hand.params import HandParams
from ragrasp.validation import Versioned

DGB_DIRECTIONS: tuple[tuple[float, float, float], ...] = (
    (-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0), (0.0, 0.0, 1.0),
)  # fmt: skip


class EvalProtocol(Versioned, BaseModel):
    """The evaluator's configuration; `version_hash()` keys caches on it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    timestep: float = 0.004
    integrator: str = "implicitfast"
    cone: str = "elliptic"
    impratio: float = 10.0
    noslip_iterations: int = 2
    object_friction: tuple[float, float, float] = (0.6, 0.02, 1e-4)
    object_condim: int = 4
    hand: HandParams = Field(default_factory=HandParams)

    approach_waypoints: int = 10  # per segment
    approach_substeps: int = 10  # mj_step per waypoint
    force_accel: float = 10.0  # force = force_accel * object mass [m/s^2]
    directions: tuple[tuple[float, float, float], ...] = DGB_DIRECTIONS
    hold_checks: int = 10
    steps_per_check: int = 50
    max_displacement: float = 0.05  # [m]
    max_rotation_deg: float = 15.0
    max_penetration: float = 0.01  # [m] at the pre-grasp pose (hand-object and hand-hand)
    penetration_fail_value: float = 100.0  # delta_pos/delta_angle recorded for a penetration failure

    contact_margin: float = 0.01  # metric query margin at the grasp pose [m]
    contact_touch_dist: float = 0.002  # |dist| below which a body counts for CN [m]

    @property
    def approach_steps(self) -> int:
        return 2 * self.approach_waypoints * self.approach_substeps

    @property
    def hold_steps(self) -> int:
        return self.hold_checks * self.steps_per_check
