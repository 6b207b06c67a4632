"""The procedural object kinds and their check, apart from the shape samplers.

Why its own module: a profile's ``objects.kinds`` is validated by `ragrasp.objects.config`, which
every command that reads a profile imports; the samplers (`procedural`) need trimesh, scipy and
networkx, which reading a profile must not (`ragrasp --help`, `ragrasp grasp` start-up).
`procedural` asserts that it has a sampler for exactly these kinds.
"""

from __future__ import annotations

from ragrasp.errors import ConfigError

__all__ = ["ALL_KINDS", "COMPOUND_SHAPES", "DEFAULT_KINDS", "MESH_SHAPES", "PRIMITIVE_SHAPES", "check_kinds"]

PRIMITIVE_SHAPES = ("box", "cylinder", "sphere", "capsule", "ellipsoid")
MESH_SHAPES = ("rounded_box", "superquadric", "convex_hull")
COMPOUND_SHAPES = ("mallet",)
ALL_KINDS: tuple[str, ...] = PRIMITIVE_SHAPES + MESH_SHAPES + COMPOUND_SHAPES
DEFAULT_KINDS: tuple[str, ...] = ALL_KINDS


def check_kinds(kinds: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """Validated kinds tuple; ConfigError names the unknown kind and the valid ones."""
    kinds = tuple(kinds)
    if not kinds:
        raise ConfigError("kinds must not be empty")
    unknown = [k for k in kinds if k not in ALL_KINDS]
    if unknown:
        raise ConfigError(f"unknown kind(s) {unknown}; valid kinds (procedural): {list(ALL_KINDS)}")
    return kinds
