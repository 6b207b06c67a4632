"""Stable per-scene seeds: one run seed and a scene id (or any key) -> one 63-bit integer.

Why its own module: views, completion pairs, Stage I, GAI sampling and the grasp models all seed
their generators with it, and it needs nothing but hashlib. Kept out of
`ragrasp.perception.partial_cloud` (where it was born) so that importing it does not import the
renderers (MuJoCo, OpenGL: 0.1 s of every `ragrasp grasp`, whose main process renders nothing).
"""

from __future__ import annotations

import hashlib

__all__ = ["derive_seed"]


def derive_seed(base_seed: int, scene_id: str) -> int:
    """A stable per-scene seed (63-bit) from a run seed and a scene id, independent of PYTHONHASHSEED."""
    digest = hashlib.sha256(f"{int(base_seed)}:{scene_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1
