"""Raw (unnormalised) object records, mesh validation and the protocol's normalisation.

Every source (procedural, mesh folder, pybullet random_urdfs, LIBERO, Meta-World) yields `RawObject`s in arbitrary
units; this module is the one place that turns them into `ObjectAsset`s, so every object in the
project obeys the same rule (eval_protocol §3 "Object scale"): centre on the AABB of the whole
object, scale uniformly so the AABB half-diagonal equals the object scale. Doing it in one place
keeps analytic primitives (size *and* pos) consistent with their meshes.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # imported by the `mesh` properties: the arrays alone (`ragrasp grasp`) need no trimesh
    import trimesh

from ragrasp.errors import ObjectError
from ragrasp.objects.asset import ConvexPart, ObjectAsset, Primitive

DEFAULT_SCALES: tuple[float, ...] = (0.06, 0.08, 0.10, 0.12)
DEFAULT_MASS = 0.1

# A part (or object) whose smallest AABB side is below this fraction of the largest is "flat":
# MuJoCo cannot compute its inertia and it has no volume to grasp.
_FLAT_RATIO = 1e-6


@dataclass(frozen=True, eq=False)
class RawPart:
    """One piece of a raw object, in source units: a triangle mesh and optionally its primitive."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    primitive: Primitive | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "vertices", np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3))
        object.__setattr__(self, "faces", np.asarray(self.faces, dtype=np.int64).reshape(-1, 3))

    @property
    def mesh(self) -> trimesh.Trimesh:
        import trimesh

        return trimesh.Trimesh(self.vertices, self.faces, process=False)


@dataclass(frozen=True, eq=False)
class RawObject:
    """An object as a source produced it, before collision processing and normalisation.

    status: "ok" until collision processing says otherwise ("ok_coacd", "ok_hull_approx").
    meta: free-form provenance (kind, file, raw scale factor) copied into each asset's meta.
    """

    object_id: str
    source: str
    parts: tuple[RawPart, ...]
    kind: str = "mesh"
    path: str = ""
    seed: int | None = None
    status: str = "ok"
    meta: dict = field(default_factory=dict)

    def with_parts(self, parts: tuple[RawPart, ...], status: str, reason: str = "") -> "RawObject":
        """A copy with collision parts and their status (meta copied, never shared)."""
        return replace(self, parts=tuple(parts), status=status, meta={**self.meta, "reason": reason})


@dataclass(frozen=True)
class BadObject:
    """A source entry that could not be used; recorded in the manifest, never raised."""

    object_id: str
    source: str
    reason: str
    kind: str = "mesh"
    path: str = ""
    seed: int | None = None


def check_mesh(vertices: np.ndarray, faces: np.ndarray, what: str = "mesh") -> None:
    """Raise ObjectError naming the problem if a mesh is empty, non-finite or flat.

    Checked on the *unprocessed* arrays: trimesh's processing silently drops NaN vertices and
    would turn a broken file into a quietly smaller mesh.
    """
    v = np.asarray(vertices)
    f = np.asarray(faces)
    if v.size == 0 or f.size == 0:
        raise ObjectError(f"{what}: empty mesh ({len(v)} vertices, {len(f)} faces)")
    if not np.all(np.isfinite(v)):
        n_bad = int(np.sum(~np.all(np.isfinite(v), axis=1)))
        raise ObjectError(f"{what}: {n_bad} of {len(v)} vertices are non-finite (NaN/inf)")
    if f.min() < 0 or f.max() >= len(v):
        raise ObjectError(f"{what}: face indices out of range [0, {len(v)})")
    used = v[np.unique(f)]
    ext = used.max(axis=0) - used.min(axis=0)
    if ext.max() <= 0.0 or ext.min() <= _FLAT_RATIO * ext.max():
        raise ObjectError(f"{what}: zero volume (flat or degenerate, AABB extents {ext.tolist()})")


def aabb(parts: tuple[RawPart, ...] | list[RawPart]) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) corners over all parts' vertices."""
    allv = np.concatenate([p.vertices for p in parts], axis=0)
    return allv.min(axis=0), allv.max(axis=0)


def _scale_primitive(prim: Primitive, centre: np.ndarray, factor: float) -> Primitive:
    size = tuple(float(s * factor) for s in prim.size)
    pos = tuple(float(x) for x in (np.asarray(prim.pos, dtype=float) - centre) * factor)
    return Primitive(kind=prim.kind, size=size, pos=pos, quat=tuple(float(q) for q in prim.quat))


def normalize_parts(parts: tuple[RawPart, ...] | list[RawPart], scale: float) -> tuple[ConvexPart, ...]:
    """Centre parts on their joint AABB and scale uniformly to AABB half-diagonal `scale` [m]."""
    if scale <= 0:
        raise ObjectError(f"object scale must be > 0, got {scale}")
    lo, hi = aabb(parts)
    centre = 0.5 * (lo + hi)
    half_diag = 0.5 * float(np.linalg.norm(hi - lo))
    if not np.isfinite(half_diag) or half_diag <= 0:
        raise ObjectError(f"cannot normalise: AABB half-diagonal is {half_diag}")
    factor = scale / half_diag
    out = []
    for p in parts:
        v = (p.vertices - centre) * factor
        prim = None if p.primitive is None else _scale_primitive(p.primitive, centre, factor)
        out.append(ConvexPart(vertices=v, faces=p.faces.copy(), primitive=prim))
    return tuple(out)


def normalize_object(raw: RawObject, scale: float, mass: float = DEFAULT_MASS) -> ObjectAsset:
    """One `ObjectAsset` at `scale`; mass fixed (density is derived from the part volumes)."""
    parts = normalize_parts(raw.parts, scale)
    lo, hi = aabb(raw.parts)
    meta = dict(raw.meta)
    meta.update(
        kind=raw.kind,
        path=raw.path,
        seed=raw.seed,
        status=raw.status,
        raw_aabb_centre=(0.5 * (lo + hi)).tolist(),
        raw_half_diagonal=0.5 * float(np.linalg.norm(hi - lo)),
    )
    asset = ObjectAsset(
        object_id=raw.object_id, source=raw.source, scale=float(scale), parts=parts, mass=float(mass), meta=meta
    )
    if not asset.volume > 0:
        raise ObjectError(f"{raw.object_id}: zero volume after normalisation")
    return asset
