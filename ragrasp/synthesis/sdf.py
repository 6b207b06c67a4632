"""Analytic signed distances of ragrasp objects: distance, closest surface point, outward normal.

Why analytic: the template fit queries tens of thousands of points per iteration; exact formulas
for the primitives (and plane sets for convex meshes) keep it vectorized numpy with no mesh
acceleration structure. Every query takes (N, 3) points in the object frame and returns a
`SDFQuery` with `dist` (N,) (negative inside), `closest` (N, 3) on the surface and `normal`
(N, 3), the unit outward normal at the closest point.

Shapes: box, sphere, cylinder, capsule (exact), ellipsoid (exact closest point by a monotone
root search), convex mesh (max over face planes of n.x - d: exact inside and above faces; with
`exact=True` the outside distance near edges/vertices is computed from the triangles), and the
compound object = min over parts (exact outside the union).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ragrasp.objects.asset import ObjectAsset, Primitive
from ragrasp.synthesis.vec import cross3, norm

_EPS = 1e-12


@dataclass(frozen=True)
class SDFQuery:
    dist: np.ndarray  # (N,) signed distance [m], < 0 inside
    closest: np.ndarray  # (N, 3) closest surface point
    normal: np.ndarray  # (N, 3) unit outward normal at the closest point


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = norm(v, axis=-1, keepdims=True)
    return np.where(n > 1e-12, v / np.maximum(n, 1e-300), fallback)


# ---------------------------------------------------------------------------------------------
# primitives in their own frame


def sdf_sphere(x: np.ndarray, radius: float) -> SDFQuery:
    r = norm(x, axis=1)
    n = _unit(x, np.array([0.0, 0.0, 1.0]))
    return SDFQuery(r - radius, radius * n, n)


def sdf_box(x: np.ndarray, half) -> SDFQuery:
    h = np.asarray(half, dtype=float)
    q = np.abs(x) - h
    outside = norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    dist = outside + inside
    sign = np.where(x >= 0, 1.0, -1.0)
    # inside (or on the surface): nearest face along the axis of largest q
    k = np.argmax(q, axis=1)
    rows = np.arange(len(x))
    face_n = np.zeros_like(x)
    face_n[rows, k] = sign[rows, k]
    cp_in = x.copy()
    cp_in[rows, k] = sign[rows, k] * h[k]
    cp_out = np.clip(x, -h, h)
    is_out = outside > 1e-12
    closest = np.where(is_out[:, None], cp_out, cp_in)
    normal = np.where(is_out[:, None], _unit(x - cp_out, face_n), face_n)
    return SDFQuery(dist, closest, normal)


def sdf_cylinder(x: np.ndarray, radius: float, half_length: float) -> SDFQuery:
    rho = norm(x[:, :2], axis=1)
    radial = np.zeros_like(x)
    radial[:, :2] = _unit(x[:, :2], np.array([1.0, 0.0]))
    dr = rho - radius
    dz = np.abs(x[:, 2]) - half_length
    sz = np.where(x[:, 2] >= 0, 1.0, -1.0)
    q = np.stack([dr, dz], axis=1)
    outside = norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    dist = outside + inside
    # outside: clamp radius and height
    cp_out = x.copy()
    scale = np.where(rho > radius, radius / np.maximum(rho, _EPS), 1.0)
    cp_out[:, :2] *= scale[:, None]
    cp_out[:, 2] = np.clip(x[:, 2], -half_length, half_length)
    # inside: nearest of the side wall and the cap
    side = dr >= dz
    cp_side = x.copy()
    cp_side[:, :2] = radial[:, :2] * radius
    cp_cap = x.copy()
    cp_cap[:, 2] = sz * half_length
    cap_n = np.zeros_like(x)
    cap_n[:, 2] = sz
    cp_in = np.where(side[:, None], cp_side, cp_cap)
    n_in = np.where(side[:, None], radial, cap_n)
    is_out = outside > 1e-12
    closest = np.where(is_out[:, None], cp_out, cp_in)
    normal = np.where(is_out[:, None], _unit(x - cp_out, n_in), n_in)
    return SDFQuery(dist, closest, normal)


def sdf_capsule(x: np.ndarray, radius: float, half_length: float) -> SDFQuery:
    seg = np.zeros_like(x)
    seg[:, 2] = np.clip(x[:, 2], -half_length, half_length)
    v = x - seg
    r = norm(v, axis=1)
    n = _unit(v, np.array([1.0, 0.0, 0.0]))
    return SDFQuery(r - radius, seg + radius * n, n)


def sdf_ellipsoid(x: np.ndarray, radii, bisections: int = 14, newton: int = 8) -> SDFQuery:
    """Exact closest point: p_i = a_i^2 x_i / (a_i^2 + t), with the unique root t > -min a^2 of
    g(t) = sum (a_i x_i / (a_i^2 + t))^2 - 1 (decreasing there); bracketed bisection, then
    Newton steps kept inside the bracket."""
    a = np.asarray(radii, dtype=float)
    a2 = a * a
    # nudge points off the principal planes (the root search needs x_i != 0 on the smallest axis)
    y = np.where(np.abs(x) < 1e-9, 1e-9, x)
    ay2 = (a * y) ** 2
    lo = np.full(len(x), -a2.min() + 1e-15)
    hi = np.maximum(norm(y, axis=1) * a.max(), a2.max())

    def g(t):
        return np.sum(ay2 / (a2 + t[:, None]) ** 2, axis=1) - 1.0

    for _ in range(bisections):
        mid = 0.5 * (lo + hi)
        pos = g(mid) > 0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
    t = 0.5 * (lo + hi)
    for _ in range(newton):
        den = a2 + t[:, None]
        gv = np.sum(ay2 / den**2, axis=1) - 1.0
        dg = -2.0 * np.sum(ay2 / den**3, axis=1)
        tn = t - gv / np.where(dg < 0, dg, -1e-300)
        t = np.where((tn > lo) & (tn < hi), tn, 0.5 * (lo + hi))
        pos = g(t) > 0
        lo = np.where(pos, t, lo)
        hi = np.where(pos, hi, t)
    p = a2 * y / (a2 + t[:, None])
    inside = np.sum((x / a) ** 2, axis=1) < 1.0
    d = norm(x - p, axis=1)
    grad = p / a2
    n = _unit(grad, np.array([0.0, 0.0, 1.0]))
    return SDFQuery(np.where(inside, -d, d), p, n)


def fibonacci_sphere(n: int) -> np.ndarray:
    """n roughly uniform unit directions (n, 3)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5**0.5) * i
    return np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=1)


class ConvexMeshSDF:
    """A convex polytope from its triangles: planes (n, d) with n.x <= d inside.

    Finely tessellated hulls (thousands of faces) would make every query O(faces); coplanar
    triangles are merged and, beyond `max_planes`, faces are binned by normal direction on a
    Fibonacci sphere keeping one supporting plane per bin (the one nearest the bin direction).
    The kept planes bound a slightly larger polytope: for a smooth surface of curvature radius
    r the error is about r (1 - cos a), a ~ 0.6 * the bin spacing (< 0.5 mm at r = 5 cm with 512
    bins). `exact=True` queries always use every triangle.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, max_planes: int = 512) -> None:
        v = np.asarray(vertices, dtype=float)
        f = np.asarray(faces, dtype=np.int64)
        tri = v[f]
        n = cross3(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        area2 = norm(n, axis=1)
        keep = area2 > 1e-14
        tri, n = tri[keep], n[keep] / area2[keep, None]
        centre = v.mean(axis=0)
        d = np.einsum("ij,ij->i", n, tri[:, 0])
        flip = d - n @ centre < 0  # orient every plane outward (robust to the winding)
        n[flip] *= -1.0
        d[flip] *= -1.0
        self.tri = tri
        key = np.round(np.concatenate([n, d[:, None] * 1e3], axis=1), 6)
        _, uniq = np.unique(key, axis=0, return_index=True)
        uniq = np.sort(uniq)
        n, d = n[uniq], d[uniq]
        if len(n) > max_planes:
            dirs = fibonacci_sphere(max_planes)
            cos = n @ dirs.T
            bin_of = np.argmax(cos, axis=1)
            c = cos[np.arange(len(n)), bin_of]
            order = np.lexsort((c, bin_of))  # by bin, then by closeness to the bin direction
            last = np.flatnonzero(np.diff(np.append(bin_of[order], -1)) != 0)
            keep = np.sort(order[last])  # per bin, the face nearest its direction
            n, d = n[keep], d[keep]
        self.normals = n
        self.offsets = d
        self._planes32 = np.concatenate([n, -d[:, None]], axis=1).T.astype(np.float32)  # (4, F)

    def _argmax_plane(self, x: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """Index of the plane of largest n.x - d per point (float32, chunked for the cache)."""
        k = np.empty(len(x), dtype=np.int64)
        xh = np.empty((min(chunk, len(x)), 4), dtype=np.float32)
        for s in range(0, len(x), chunk):
            part = x[s : s + chunk]
            h = xh[: len(part)]
            h[:, :3] = part
            h[:, 3] = 1.0
            k[s : s + chunk] = np.argmax(h @ self._planes32, axis=1)
        return k

    def query(self, x: np.ndarray, exact: bool = False) -> SDFQuery:
        k = self._argmax_plane(x)
        normal = self.normals[k]
        dist = np.einsum("ij,ij->i", x, normal) - self.offsets[k]
        closest = x - dist[:, None] * normal
        if exact:
            out = np.flatnonzero(dist > 0)
            if len(out):
                cp = closest_on_triangles(x[out], self.tri)
                v = x[out] - cp
                dd = norm(v, axis=1)
                closest[out] = cp
                dist[out] = dd
                normal[out] = _unit(v, normal[out])
        return SDFQuery(dist, closest, normal)


def closest_on_triangles(p: np.ndarray, tri: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Closest point to each p over all triangles (brute force, chunked); (N, 3)."""
    out = np.empty_like(p)
    for s in range(0, len(p), chunk):
        q = p[s : s + chunk]
        cp = _point_triangle(q[:, None, :], tri[None, :, 0], tri[None, :, 1], tri[None, :, 2])  # (n, F, 3)
        d2 = np.sum((cp - q[:, None, :]) ** 2, axis=2)
        k = np.argmin(d2, axis=1)
        out[s : s + chunk] = cp[np.arange(len(q)), k]
    return out


def _point_triangle(p, a, b, c):
    """Closest point on triangle abc to p (Ericson's region tests), broadcasting."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.sum(ab * ap, -1)
    d2 = np.sum(ac * ap, -1)
    bp = p - b
    d3 = np.sum(ab * bp, -1)
    d4 = np.sum(ac * bp, -1)
    cp_ = p - c
    d5 = np.sum(ab * cp_, -1)
    d6 = np.sum(ac * cp_, -1)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    denom = np.where(np.abs(denom) < 1e-300, 1e-300, denom)
    v = vb / denom
    w = vc / denom
    res = a + v[..., None] * ab + w[..., None] * ac  # face region
    # edge bc
    e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    t = (d4 - d3) / np.where((d4 - d3) + (d5 - d6) == 0, 1e-300, (d4 - d3) + (d5 - d6))
    res = np.where(e_bc[..., None], b + t[..., None] * (c - b), res)
    # edge ac
    e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    t = d2 / np.where(d2 - d6 == 0, 1e-300, d2 - d6)
    res = np.where(e_ac[..., None], a + t[..., None] * ac, res)
    # edge ab
    e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    t = d1 / np.where(d1 - d3 == 0, 1e-300, d1 - d3)
    res = np.where(e_ab[..., None], a + t[..., None] * ab, res)
    # vertices
    res = np.where(((d6 >= 0) & (d5 <= d6))[..., None], c, res)
    res = np.where(((d3 >= 0) & (d4 <= d3))[..., None], b, res)
    res = np.where(((d1 <= 0) & (d2 <= 0))[..., None], a, res)
    return res


# ---------------------------------------------------------------------------------------------
# parts and objects


class PrimitiveSDF:
    """An analytic primitive posed in the object frame (MuJoCo size convention)."""

    def __init__(self, prim: Primitive) -> None:
        self.kind = prim.kind
        self.size = tuple(float(s) for s in prim.size)
        self.pos = np.asarray(prim.pos, dtype=float)
        self.rot = Rotation.from_quat(np.asarray(prim.quat, dtype=float), scalar_first=True).as_matrix()
        self.identity = np.allclose(self.rot, np.eye(3)) and not self.pos.any()

    def query(self, x: np.ndarray, exact: bool = False) -> SDFQuery:
        local = x if self.identity else (x - self.pos) @ self.rot
        k, s = self.kind, self.size
        if k == "box":
            q = sdf_box(local, s)
        elif k == "sphere":
            q = sdf_sphere(local, s[0])
        elif k == "cylinder":
            q = sdf_cylinder(local, s[0], s[1])
        elif k == "capsule":
            q = sdf_capsule(local, s[0], s[1])
        elif k == "ellipsoid":
            q = sdf_ellipsoid(local, s)
        else:  # pragma: no cover - Primitive validates kinds
            raise ValueError(f"unknown primitive kind {k!r}")
        if self.identity:
            return q
        return SDFQuery(q.dist, q.closest @ self.rot.T + self.pos, q.normal @ self.rot.T)


class ObjectSDF:
    """Signed distance of a whole object: min over its parts (analytic where a part has one)."""

    def __init__(self, parts: list) -> None:
        if not parts:
            raise ValueError("ObjectSDF needs at least one part")
        self.parts = parts

    @classmethod
    def from_asset(cls, asset: ObjectAsset) -> "ObjectSDF":
        parts = [PrimitiveSDF(p.primitive) if p.primitive is not None else ConvexMeshSDF(p.vertices, p.faces)
                 for p in asset.parts]  # fmt: skip
        return cls(parts)

    def query(self, points: np.ndarray, exact: bool = False) -> SDFQuery:
        x = np.asarray(points, dtype=float).reshape(-1, 3)
        qs = [p.query(x, exact=exact) for p in self.parts]
        if len(qs) == 1:
            return qs[0]
        dists = np.stack([q.dist for q in qs])
        k = np.argmin(dists, axis=0)
        rows = np.arange(len(x))
        closest = np.stack([q.closest for q in qs])[k, rows]
        normal = np.stack([q.normal for q in qs])[k, rows]
        return SDFQuery(dists[k, rows], closest, normal)

    def distance(self, points: np.ndarray) -> np.ndarray:
        return self.query(points).dist


def sample_surface(asset: ObjectAsset, sdf: ObjectSDF, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """About `n` surface points of the object (union surface) with outward normals.

    Points are drawn area-weighted on the part meshes, projected onto the analytic surface, and
    those buried inside another part are dropped.
    """
    mesh = asset.surface_mesh
    areas = mesh.area_faces
    face = rng.choice(len(areas), size=2 * n, p=areas / areas.sum())
    tri = mesh.triangles[face]
    u = rng.random((2 * n, 2))
    flip = u.sum(axis=1) > 1
    u[flip] = 1 - u[flip]
    pts = tri[:, 0] + u[:, :1] * (tri[:, 1] - tri[:, 0]) + u[:, 1:] * (tri[:, 2] - tri[:, 0])
    q = sdf.query(pts)
    pts, nrm = q.closest, q.normal
    on = np.abs(sdf.query(pts).dist) < 1e-4
    pts, nrm = pts[on], nrm[on]
    if len(pts) > n:
        keep = rng.choice(len(pts), size=n, replace=False)
        pts, nrm = pts[keep], nrm[keep]
    return pts, nrm
