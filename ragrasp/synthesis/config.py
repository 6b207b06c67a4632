"""Stage 0's synthesizer settings (`SynthesisConfig`): the fit, refine and pre-grasp sub-configs
and the acceptance thresholds of the later stages.

Why its own module: the stages (`stages.py`), the runner (`synthesizer.py`) and the profile
(`ragrasp.config.SynthesisStageConfig.synthesizer`) all need it, and none of them may import the
others for it. Frozen dataclasses so a config is hashable; a profile validates them from YAML through
pydantic (unknown keys fail: `__pydantic_config__`). The sub-configs of fit, refine and pre-grasp live
here too, not beside their (numpy / scipy / MuJoCo) implementations, so that reading a profile imports
no solver: `ragrasp grasp` and `--help` pay for pydantic only.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pydantic import ConfigDict

__all__ = ["TEMPLATED_TYPES", "FitConfig", "PregraspConfig", "RefineConfig", "SynthesisConfig"]

#: The type ids Stage 0 has grasp templates for, in `templates`' authoring order. Kept here so a
#: profile's ``synthesis.types`` is checked without importing the templates (MuJoCo); `templates`
#: refuses to import when its table and this tuple differ.
TEMPLATED_TYPES: tuple[int, ...] = (1, 2, 3, 11, 26, 6, 7, 8, 13, 14, 27, 24, 9, 16)

MAX_D2 = 1e-3  # [m^2] (3.2 cm)
MAX_DN2 = 0.3  # ||n_obj + R m||^2 (32 deg)


@dataclass(frozen=True)
class FitConfig:
    __pydantic_config__ = ConfigDict(extra="forbid")  # profile YAML: unknown keys fail
    n_points: int = 64  # surface points per type
    n_rolls: int = 8
    iterations: int = 25
    prune_after: int = 6  # keep the best `prune_keep` fraction after this many iterations
    prune_keep: float = 0.3
    max_step_t: float = 0.01  # [m] per GN step
    max_step_r: float = 0.25  # [rad] per GN step
    damping: float = 1e-6
    max_d2: float = MAX_D2  # every contact within 3.2 cm of the surface
    # Dexonomy's filters are soft (they pad with failures); here the 32 deg bound applies to the
    # mean normal error and the worst contact may be off by 60 deg, since a fixed template
    # wrapping a box edge has normals turning through 90 deg that the springs then adapt
    mean_dn2: float = MAX_DN2
    max_dn2: float = 1.0
    skeleton_tol: float = 0.01  # [m] skeleton points may sink this far beyond their radius (Dexonomy
    # tests the bare skeleton segments, i.e. allows up to a full link radius; contacts resolve it)
    qp_mu: float = 0.2  # Dexonomy's init QP filter: error < qp_tol at mu = [0.2, 0.001]
    qp_mu_t: float = 0.001
    qp_tol: float = 0.05
    check_batch: int = 64


@dataclass(frozen=True)
class PregraspConfig:
    __pydantic_config__ = ConfigDict(extra="forbid")  # profile YAML: unknown keys fail
    margin: float = 0.04  # inflated object margin [m]
    ramp_outer: int = 10
    outer: int = 20
    inner: int = 10
    check_every: int = 2
    clearance: float = 0.02  # required hand-object distance of the output pose [m]
    joint_tol: float = 0.1  # [rad] joints beyond the limits by less are clipped, more is rejected


@dataclass(frozen=True)
class RefineConfig:
    __pydantic_config__ = ConfigDict(extra="forbid")  # profile YAML: unknown keys fail
    outer: int = 20
    inner: int = 10
    k_normal: float = 500.0  # [N/m]
    k_tangent: float = 100.0  # [N/m]
    margin: float = 0.001  # object margin during synthesis [m]
    timestep: float = 0.002
    early_tol: float = 1e-4  # [m] residual improvement below which the loop stops
    min_outer: int = 8  # never stop before this many outer steps
    palm_gain: float = 4.0  # spring gain multiplier for palm / lfmetacarpal contacts
    weld_torquescale: float = 10.0
    wrist_damping: tuple[float, float] = (100.0, 0.6)  # [N s/m], [N m s/rad] on the wrist dofs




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
    # [m] a power grasp failing its label rule gets a second squeeze with the wrist moved this far (plus
    # the palm's gap) along the palm contacts' normal (`stages.label_stage`): no joint moves the palm, so
    # the joint squeeze alone left it unloaded ("missing palm": 967 of 24,192 attempts on Dec 23).
    # Chosen on procedural object seed 3 (16 scenes, types 1/26/3/2; no profile uses that seed):
    # validated with None 24, 2 mm 77, 3 mm 73, 4 mm 75. None: no second squeeze.
    palm_push: float | None = 0.002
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
