"""A seeded procedural object set: primitives, rounded boxes, superquadrics, random hulls.

Why procedural objects: they need no download, are exactly reproducible from (seed, index), and
the primitive kinds let MuJoCo collide with the exact analytic shape. Object i gets kind
`kinds[i % len(kinds)]` and the name '<kind>_<iii>' ("box_000", "cylinder_001", ...); its shape
is drawn from an RNG seeded by (seed, i, kind), so object i does not change when n grows.

Shapes are in arbitrary units (largest half-size about 1) and axis-aligned; normalisation scales
them. Aspect ratios are bounded (thinnest side >= about 0.3 x the longest) so that, at the
protocol scales 0.06-0.12 m half-diagonal, every object is thick enough to grasp with a
Shadow Hand and small enough to fit in it.

Tessellations of curved primitives are inscribed polytopes whose vertices include the extreme
points on every axis, so the mesh AABB equals the primitive AABB exactly (normalisation uses the
mesh and stays exact for the primitive). They are fine enough that the mesh volume is within
about 0.5 % of the analytic one, which keeps MuJoCo's mass (from the primitive) near 0.1 kg.
"""

from __future__ import annotations

import zlib

import numpy as np
import trimesh

from ragrasp.errors import ConfigError
from ragrasp.objects.asset import Primitive
from ragrasp.objects.kinds import ALL_KINDS, DEFAULT_KINDS, check_kinds, kind_slots
from ragrasp.objects.normalize import RawObject, RawPart

SOURCE = "procedural"

N_LON = 64  # multiple of 4: ring vertices on the +-x and +-y axes
N_LAT = 32  # even: a ring on the equator


# ---------------------------------------------------------------------------------------------
# tessellation helpers (outward-wound, watertight)


def _revolve(r: np.ndarray, z: np.ndarray, n_lon: int = N_LON) -> tuple[np.ndarray, np.ndarray]:
    """Surface of revolution about z of the profile (r, z); r[0] = r[-1] = 0 are the poles."""
    rings_r, rings_z = r[1:-1], z[1:-1]
    phi = 2 * np.pi * np.arange(n_lon) / n_lon
    c, s = np.cos(phi), np.sin(phi)
    # exact axis points so the AABB is exact (cos(pi/2) is 6e-17, not 0)
    c[np.isclose(c, 0, atol=1e-12)] = 0.0
    s[np.isclose(s, 0, atol=1e-12)] = 0.0
    ring_v = np.stack(
        [np.outer(rings_r, c), np.outer(rings_r, s), np.repeat(rings_z[:, None], n_lon, axis=1)], axis=-1
    ).reshape(-1, 3)
    verts = np.concatenate([[[0.0, 0.0, z[0]]], ring_v, [[0.0, 0.0, z[-1]]]])
    n_rings = len(rings_r)
    top = len(verts) - 1
    j = np.arange(n_lon)
    jn = (j + 1) % n_lon
    faces = [np.stack([np.zeros(n_lon, int), 1 + jn, 1 + j], axis=1)]  # bottom fan, normal -z
    for i in range(n_rings - 1):
        a, b = 1 + i * n_lon + j, 1 + i * n_lon + jn
        cc, d = 1 + (i + 1) * n_lon + jn, 1 + (i + 1) * n_lon + j
        faces += [np.stack([a, b, cc], axis=1), np.stack([a, cc, d], axis=1)]
    last = 1 + (n_rings - 1) * n_lon
    faces.append(np.stack([np.full(n_lon, top), last + j, last + jn], axis=1))  # top fan, +z
    return verts, np.concatenate(faces).astype(np.int64)


def sphere_mesh(radius: float) -> tuple[np.ndarray, np.ndarray]:
    theta = np.linspace(-np.pi / 2, np.pi / 2, N_LAT + 1)
    r, z = radius * np.cos(theta), radius * np.sin(theta)
    r[0] = r[-1] = 0.0
    z[N_LAT // 2] = 0.0
    z[0], z[-1] = -radius, radius
    return _revolve(r, z)


def cylinder_mesh(radius: float, half_length: float) -> tuple[np.ndarray, np.ndarray]:
    r = np.array([0.0, radius, radius, 0.0])
    z = np.array([-half_length, -half_length, half_length, half_length])
    return _revolve(r, z)


def capsule_mesh(radius: float, half_length: float) -> tuple[np.ndarray, np.ndarray]:
    theta = np.linspace(-np.pi / 2, 0.0, N_LAT // 2 + 1)
    rb, zb = radius * np.cos(theta), radius * np.sin(theta) - half_length
    rb[0], zb[0], zb[-1] = 0.0, -half_length - radius, -half_length
    r = np.concatenate([rb, rb[::-1]])
    z = np.concatenate([zb, -zb[::-1]])
    return _revolve(r, z)


def box_mesh(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.box(extents=2 * np.asarray(half, dtype=float))
    return np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64)


def hull_mesh(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.convex.convex_hull(np.asarray(points, dtype=float))
    return np.asarray(m.vertices, dtype=float), np.asarray(m.faces, dtype=np.int64)


# ---------------------------------------------------------------------------------------------
# shape samplers: each returns a tuple of RawParts


def _aspect(rng: np.random.Generator, lo: float = 0.35) -> np.ndarray:
    """Three half-sizes, largest 1, others in [lo, 1], in random axis order."""
    return rng.permutation(np.array([1.0, rng.uniform(lo, 1.0), rng.uniform(lo, 1.0)]))


def _box(rng: np.random.Generator) -> tuple[RawPart, ...]:
    half = _aspect(rng)
    v, f = box_mesh(half)
    return (RawPart(v, f, Primitive("box", tuple(float(h) for h in half))),)


def _sphere(rng: np.random.Generator) -> tuple[RawPart, ...]:
    radius = float(rng.uniform(0.5, 1.0))
    v, f = sphere_mesh(radius)
    return (RawPart(v, f, Primitive("sphere", (radius,))),)


def _cylinder(rng: np.random.Generator) -> tuple[RawPart, ...]:
    radius = float(rng.uniform(0.3, 1.0))
    half_length = float(radius * rng.uniform(0.4, 2.5))
    v, f = cylinder_mesh(radius, half_length)
    return (RawPart(v, f, Primitive("cylinder", (radius, half_length))),)


def _capsule(rng: np.random.Generator) -> tuple[RawPart, ...]:
    radius = float(rng.uniform(0.3, 1.0))
    half_length = float(radius * rng.uniform(0.3, 2.0))
    v, f = capsule_mesh(radius, half_length)
    return (RawPart(v, f, Primitive("capsule", (radius, half_length))),)


def _ellipsoid(rng: np.random.Generator) -> tuple[RawPart, ...]:
    radii = _aspect(rng, lo=0.4)
    v, f = sphere_mesh(1.0)
    return (RawPart(v * radii, f, Primitive("ellipsoid", tuple(float(r) for r in radii))),)


def _rounded_box(rng: np.random.Generator) -> tuple[RawPart, ...]:
    half = _aspect(rng)
    rad = float(rng.uniform(0.1, 0.45) * half.min())
    sv, _ = sphere_mesh(rad)
    sv = sv[np.abs(sv).max(axis=1) > 0]  # all sphere points (none at the centre)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * (half - rad)
    pts = (corners[:, None, :] + sv[None, :, :]).reshape(-1, 3)
    return (RawPart(*hull_mesh(pts)),)


def _superquadric(rng: np.random.Generator) -> tuple[RawPart, ...]:
    radii = _aspect(rng, lo=0.4)
    e1, e2 = rng.uniform(0.25, 0.9, size=2)  # < 1: boxy but convex (convex for e <= 2)
    eta = np.linspace(-np.pi / 2, np.pi / 2, 25)
    om = np.linspace(-np.pi, np.pi, 48, endpoint=False)
    eta, om = np.meshgrid(eta, om, indexing="ij")

    def spow(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    trig = (np.cos(eta), np.sin(eta), np.cos(om), np.sin(om))
    ce, se, co, so = (np.where(np.abs(t) < 1e-12, 0.0, t) for t in trig)  # exact 0 at the poles
    pts = np.stack(
        [radii[0] * spow(ce, e1) * spow(co, e2), radii[1] * spow(ce, e1) * spow(so, e2), radii[2] * spow(se, e1)],
        axis=-1,
    ).reshape(-1, 3)
    return (RawPart(*hull_mesh(np.unique(pts, axis=0))),)


def _convex_hull(rng: np.random.Generator) -> tuple[RawPart, ...]:
    n = int(rng.integers(12, 41))
    axes = _aspect(rng, lo=0.45)
    pts = rng.normal(size=(n, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)  # on a sphere: every point a hull vertex
    pts *= rng.uniform(0.7, 1.0, size=(n, 1))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    pts = (pts * axes) @ q.T
    return (RawPart(*hull_mesh(pts)),)


def _mallet(rng: np.random.Generator) -> tuple[RawPart, ...]:
    """A handle (cylinder) under a head (box): two primitive parts with offset positions."""
    r = float(rng.uniform(0.12, 0.2))
    half_len = float(rng.uniform(0.6, 1.0))
    head = np.array([rng.uniform(0.5, 0.9), rng.uniform(0.2, 0.35), rng.uniform(0.2, 0.35)])
    head[1] = max(head[1], r * 1.05)
    cv, cf = cylinder_mesh(r, half_len)
    handle = RawPart(cv, cf, Primitive("cylinder", (r, half_len)))
    bv, bf = box_mesh(head)
    z_head = half_len + head[2]
    head_prim = Primitive("box", tuple(float(h) for h in head), pos=(0.0, 0.0, z_head))
    head_part = RawPart(bv + [0.0, 0.0, z_head], bf, head_prim)
    return (handle, head_part)


_SAMPLERS = {
    "box": _box,
    "cylinder": _cylinder,
    "sphere": _sphere,
    "capsule": _capsule,
    "ellipsoid": _ellipsoid,
    "rounded_box": _rounded_box,
    "superquadric": _superquadric,
    "convex_hull": _convex_hull,
    "mallet": _mallet,
}
assert set(_SAMPLERS) == set(ALL_KINDS)


def procedural_object(index: int, seed: int, kind: str) -> RawObject:
    """Object `index` of kind `kind`; depends only on (seed, index, kind)."""
    check_kinds((kind,))
    rng = np.random.default_rng([int(seed), int(index), zlib.crc32(kind.encode())])
    parts = _SAMPLERS[kind](rng)
    return RawObject(
        object_id=f"{kind}_{index:03d}", source=SOURCE, parts=parts, kind=kind, seed=int(seed), meta={"index": index}
    )


def procedural_objects(n: int, seed: int = 0, kinds: tuple[str, ...] | list[str] = DEFAULT_KINDS) -> list[RawObject]:
    """The raw procedural objects of `n` slots, kinds cycling through `kinds` (deterministic per seed);
    a kind without a shape parameter after normalisation (sphere) once only (`kinds.kind_slots`)."""
    kinds = check_kinds(kinds)
    if n < 0:
        raise ConfigError(f"n_objects must be >= 0, got {n}")
    if seed < 0:
        raise ConfigError(f"seed must be >= 0, got {seed}")
    return [procedural_object(i, seed, kind) for i, kind in kind_slots(n, kinds)]
