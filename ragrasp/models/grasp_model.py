"""Old import path of the generator interface and the nflow model (now `ragrasp.models.generators`).

`GraspModelBase` is `GraspGenerator`; `GraspModelConfig(**settings)` builds the config of
``settings["kind"]`` (`model_config`; also ``GraspModelConfig.model_validate(dict)``).
"""

from ragrasp.models.generators import (  # noqa: F401
    GraspBatch,
    GraspFlowModel,
    GraspSamples,
    Generators,
    build_model,
)
from ragrasp.models.generators import GraspGenerator as GraspModelBase  # noqa: F401
from ragrasp.models.generators.config import model_config as _model_config


def GraspModelConfig(**settings):  # noqa: N802 -- keeps the old class-like spelling working
    """The config of ``settings["kind"]`` (default nflow); see `ragrasp.models.generators.config`."""
    return _model_config(settings)


GraspModelConfig.model_validate = _model_config  # type: ignore[attr-defined]

__all__ = ["GraspBatch", "GraspFlowModel", "GraspModelBase", "GraspModelConfig", "GraspSamples", "build_model"]
