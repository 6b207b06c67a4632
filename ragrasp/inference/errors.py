"""The one error type of `ragrasp grasp` inputs (its own module so every inference module can raise it)."""

from __future__ import annotations

from ragrasp.errors import RagraspError

__all__ = ["InputError"]


class InputError(RagraspError, ValueError):
    """A user's argument, object file, output path or run is unusable; the message is one line that names
    the flag / file and what was expected. `ragrasp grasp` exits 2 with it, having written nothing."""
