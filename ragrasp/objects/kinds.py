"""The procedural object kinds and their check, apart from the shape samplers.

Why its own module: a profile's ``objects.kinds`` is validated by `ragrasp.objects.config`, which
every command that reads a profile imports; the samplers (`procedural`) need trimesh, scipy and
networkx, which reading a profile must not (`ragrasp --help`, `ragrasp grasp` start-up).
`procedural` asserts that it has a sampler for exactly these kinds.
"""

from __future__ import annotations

from ragrasp.errors import ConfigError

__all__ = ["ALL_KINDS", "COMPOUND_SHAPES", "DEFAULT_KINDS", "MESH_SHAPES", "PRIMITIVE_SHAPES", "SINGLE_SHAPE_KINDS",
           "check_kinds", "kind_slots"]  # fmt: skip

PRIMITIVE_SHAPES = ("box", "cylinder", "sphere", "capsule", "ellipsoid")
MESH_SHAPES = ("rounded_box", "superquadric", "convex_hull")
COMPOUND_SHAPES = ("mallet",)
ALL_KINDS: tuple[str, ...] = PRIMITIVE_SHAPES + MESH_SHAPES + COMPOUND_SHAPES
DEFAULT_KINDS: tuple[str, ...] = ALL_KINDS
#: Kinds with no shape parameter left once normalisation removes the size: a sphere's one parameter is
#: its radius, so every normalised sphere of every seed is one shape (vertex for vertex). A source
#: yields such a kind once (its first slot); the others would be twins of it, within a run (a held-out
#: sphere that is a training sphere) and across sets (a test sphere that is one).
SINGLE_SHAPE_KINDS: tuple[str, ...] = ("sphere",)


def kind_slots(n: int, kinds: tuple[str, ...] | list[str]) -> list[tuple[int, str]]:
    """(index, kind) of the objects a procedural source of ``n`` slots yields: kinds cycle through
    ``kinds`` by index, and a `SINGLE_SHAPE_KINDS` kind keeps only its first slot. The one rule the
    samplers (`procedural`) and the ids (`ids`) share, so both agree without loading a mesh."""
    out, seen = [], set()
    for i in range(n):
        kind = kinds[i % len(kinds)]
        if kind in SINGLE_SHAPE_KINDS:
            if kind in seen:
                continue
            seen.add(kind)
        out.append((i, kind))
    return out


def check_kinds(kinds: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """Validated kinds tuple; ConfigError names the unknown kind and the valid ones."""
    kinds = tuple(kinds)
    if not kinds:
        raise ConfigError("kinds must not be empty")
    unknown = [k for k in kinds if k not in ALL_KINDS]
    if unknown:
        raise ConfigError(f"unknown kind(s) {unknown}; valid kinds (procedural): {list(ALL_KINDS)}")
    return kinds
