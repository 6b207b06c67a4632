"""Conditional Moebius normalizing flow on SO(3) x R^3 with an exact inverse.

Owns the SO(3) helpers (`so3`), the bijections (`transforms`; every Moebius inverse solved to a
checked tolerance) and the conditional flow with the grasp-type embedding (`conditional_flow`).
Densities are w.r.t. Haar measure on SO(3) normalised to mass 1 times Lebesgue measure on R^3.
Plain torch: must not import anything of ragrasp outside this package.
"""

from ragrasp.models.nets.flow.conditional_flow import ConditionalSO3R3Flow, FlowLatent, GraspTypeEmbedding
from ragrasp.models.nets.flow.so3 import (
    LOG_SO3_VOLUME,
    exp_map,
    geodesic_angle,
    log_map,
    matrix_to_quat,
    quat_to_matrix,
    random_quaternion,
    random_rotation,
    uniform_log_prob,
)
from ragrasp.models.nets.flow.transforms import (
    ActNorm,
    ConditionalLULinear,
    ConditionerMLP,
    InverseNotConverged,
    MobiusCoupling,
    QuaternionAffine,
    Transform,
    TranslationCoupling,
    default_inverse_tol,
)

__all__ = [
    "LOG_SO3_VOLUME",
    "ActNorm",
    "ConditionalLULinear",
    "ConditionalSO3R3Flow",
    "ConditionerMLP",
    "FlowLatent",
    "GraspTypeEmbedding",
    "InverseNotConverged",
    "MobiusCoupling",
    "QuaternionAffine",
    "Transform",
    "TranslationCoupling",
    "exp_map",
    "geodesic_angle",
    "log_map",
    "matrix_to_quat",
    "quat_to_matrix",
    "random_quaternion",
    "random_rotation",
    "default_inverse_tol",
    "uniform_log_prob",
]
