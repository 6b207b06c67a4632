"""Old import path of `ragrasp.models.nets.flow.conditional_flow` (kept so existing imports keep working)."""

from ragrasp.models.nets.flow.conditional_flow import *  # noqa: F401,F403
