"""Old import path of `ragrasp.models.nets.encoder` (kept so existing imports keep working)."""

from ragrasp.models.nets.encoder import *  # noqa: F401,F403
from ragrasp.models.nets.encoder import __all__  # noqa: F401
