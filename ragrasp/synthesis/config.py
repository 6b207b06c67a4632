"""Stage 0's synthesizer settings (`SynthesisConfig`): the fit, refine and pre-grasp sub-configs
and the acceptance thresholds of the later stages.

Why its own module: the stages (`stages.py`), the runner (`synthesizer.py`) and the profile
(`ragrasp.config.SynthesisStageConfig.synthesizer`) all need it, and none of them may import the
others for it. Frozen dataclasses so a config is hashable; a profile validates them from YAML through
pydantic (unknown keys fail: `__pydantic_config__`). Imports only the sub-config modules.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydantic import ConfigDict

from ragrasp.synthesis.fit import FitConfig
from ragrasp.synthesis.pregrasp import PregraspConfig
from ragrasp.synthesis.refine import RefineConfig

__all__ = ["SynthesisConfig"]


@dataclass(frozen=True)
class SynthesisConfig:
    """Stage-0 synthesizer settings; a profile reaches them as `synthesis.synthesizer`."""

    __pydantic_config__ = ConfigDict(extra="forbid")  # profile YAML: unknown keys fail
    fit: FitConfig = field(default_factory=FitConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    pregrasp: PregraspConfig = field(default_factory=PregraspConfig)
    fps_pool: int = 4  # FPS picks n_inits out of the best fps_pool * n_inits fitted inits
    max_penetration: float = 0.001  # [m] hand-object / hand-hand at the grasp pose
    joint_tol: float = 0.02  # [rad]
    touch: float = 0.002  # [m] contact-group and QP contacts
    qp_mu: float = 0.6
    qp_mu_t: float = 0.02
    qp_tol: float = 0.02
    squeeze_force: float = 20.0  # QP force scale: ~20 N total (see squeeze.py on kp = 5 and the 1 mm gap)
    label_force: float = 0.1  # [N] a contact carries load above this normal force at the squeezed state
    # BLAS threads while one scene is synthesized; None leaves the process default (the path before
    # issue #23). Why 1: the fit's (N x 4) @ (4 x ~500) plane products are small, so OpenBLAS's
    # default of one thread per core only adds synchronisation, and under a 2-process pool on 2
    # cores it oversubscribes them (measured Dec 21 on the shared 2-core box, in one process, default
    # and one thread alternating 3x, the fit of types 1/6/8/26 on the two rounded-box scenes: 179 s
    # wall / 38 CPU s with OpenBLAS's 2 threads, 84 s / 15 CPU s with 1). The results are
    # bit-identical either way (BLAS splits these products over rows and columns, never over the
    # sum; tests/test_synthesis_engine.py).
    blas_threads: int | None = 1
