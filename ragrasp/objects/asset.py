"""The object record every other module consumes.

An `ObjectAsset` is an already-normalised rigid object: centred on its AABB, scaled so the AABB
half-diagonal equals `scale` (metres), split into convex collision parts. Parts optionally carry an
exact analytic `Primitive` (box, sphere, cylinder, capsule, ellipsoid): the simulator then uses the
MuJoCo primitive (exact and fast) instead of the part's convex hull mesh, while point-cloud and
rendering code can always use the triangle mesh.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # imported by the `mesh` properties: the arrays alone (`ragrasp grasp`) need no trimesh
    import trimesh

PRIMITIVE_KINDS = ("box", "sphere", "cylinder", "capsule", "ellipsoid")


@dataclass(frozen=True)
class Primitive:
    """An analytic shape in the part frame, in MuJoCo's size convention.

    kind: one of PRIMITIVE_KINDS.
    size: MuJoCo geom size [m]: box half-extents (3), sphere radius (1), cylinder/capsule
        (radius, half-length along z) (2), ellipsoid radii (3).
    pos, quat: pose of the primitive in the object frame (quat w-x-y-z).
    """

    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.kind not in PRIMITIVE_KINDS:
            raise ValueError(f"Primitive.kind {self.kind!r} is not one of {PRIMITIVE_KINDS}")


@dataclass(frozen=True, eq=False)
class ConvexPart:
    """One convex collision piece, vertices in the object frame [m]."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    primitive: Primitive | None = None

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @property
    def volume(self) -> float:
        return float(abs(self.mesh.volume))


@dataclass(frozen=True, eq=False)
class ObjectAsset:
    """A normalised object at one scale.

    object_id: stable name, unique within an object set (e.g. "box_003"); scenes are keyed by
        (object_id, scale).
    source: where it came from: "procedural", "mesh_folder", "pybullet_random_urdfs",
        "pybullet_data_meshes", "libero", "metaworld".
    scale: AABB half-diagonal after normalisation [m].
    parts: convex collision pieces in the object frame (origin = AABB centre).
    mass: total mass [kg]; density is derived so that the parts sum to it.
    """

    object_id: str
    source: str
    scale: float
    parts: tuple[ConvexPart, ...]
    mass: float = 0.1
    meta: dict = field(default_factory=dict)

    @property
    def scene_id(self) -> str:
        """The scene key used by OSR and the stores: '<object_id>/scale<SSS>' (scale in mm)."""
        return scene_id(self.object_id, self.scale)

    @cached_property
    def surface_mesh(self) -> trimesh.Trimesh:
        """All parts concatenated (not a boolean union): fine for ray casting and rendering."""
        import trimesh

        return trimesh.util.concatenate([p.mesh for p in self.parts])

    @property
    def volume(self) -> float:
        return float(sum(p.volume for p in self.parts))

    @property
    def density(self) -> float:
        """Density that makes the summed part volumes weigh `mass` [kg/m^3]."""
        return self.mass / self.volume

    @property
    def extents(self) -> np.ndarray:
        return np.asarray(self.surface_mesh.extents, dtype=float)


def scene_id(object_id: str, scale: float) -> str:
    """'<object_id>/scale<SSS>' with the scale in millimetres (0.06 -> 'scale060')."""
    return f"{object_id}/scale{int(round(scale * 1000)):03d}"
