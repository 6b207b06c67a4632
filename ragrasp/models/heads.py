"""Old import path of `ragrasp.models.nets.heads` (kept so existing imports keep working)."""

from ragrasp.models.nets.heads import *  # noqa: F401,F403
from ragrasp.models.nets.heads import __all__  # noqa: F401
