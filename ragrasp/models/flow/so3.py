"""Old import path of `ragrasp.models.nets.flow.so3` (kept so existing imports keep working)."""

from ragrasp.models.nets.flow.so3 import *  # noqa: F401,F403
