"""Old import path of `ragrasp.models.nets.flow` (kept so existing imports keep working)."""

from ragrasp.models.nets.flow import *  # noqa: F401,F403
from ragrasp.models.nets.flow import __all__  # noqa: F401
