"""Old import path of `ragrasp.models.nets.flow.transforms` (kept so existing imports keep working)."""

from ragrasp.models.nets.flow.transforms import *  # noqa: F401,F403
