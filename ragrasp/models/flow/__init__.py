"""Conditional Moebius normalizing flow on SO(3) x R^3 with an exact inverse.

Densities are w.r.t. Haar measure on SO(3) normalised to mass 1 times Lebesgue measure on R^3.
"""

from ragrasp.models.flow.conditional_flow import ConditionalSO3R3Flow, FlowLatent, GraspTypeEmbedding
from ragrasp.models.flow.so3 import (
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
from ragrasp.models.flow.transforms import (
    ActNorm,
    ConditionalLULinear,
    ConditionerMLP,
    MobiusCoupling,
    QuaternionAffine,
    Transform,
    TranslationCoupling,
)

__all__ = [
    "LOG_SO3_VOLUME",
    "ActNorm",
    "ConditionalLULinear",
    "ConditionalSO3R3Flow",
    "ConditionerMLP",
    "FlowLatent",
    "GraspTypeEmbedding",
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
    "uniform_log_prob",
]
