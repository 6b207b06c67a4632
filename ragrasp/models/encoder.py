"""Old import path of `ragrasp.models.nets.encoder` (and of the contrastive trainer, now
`ragrasp.models.contrastive`), kept so existing imports keep working."""

from ragrasp.models.contrastive import ContrastiveConfig, train_contrastive  # noqa: F401
from ragrasp.models.nets.encoder import *  # noqa: F401,F403
from ragrasp.models.nets.encoder import __all__ as _all

__all__ = [*_all, "ContrastiveConfig", "train_contrastive"]
