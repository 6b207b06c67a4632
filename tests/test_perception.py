"""Partial point clouds: cameras, backends (egl / multiray / embree), store, resampling.

Objects are built here directly (no dependency on the procedural library): a box, a sphere and a
cylinder (analytic primitive + matching triangle mesh), a mesh-only convex hull of random points,
and a 2-part compound (box primitive + hull mesh).
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import trimesh
import zarr
from scipy.spatial import cKDTree
from zarr.storage import LocalStore

from ragrasp.errors import StoreError
from ragrasp.objects.asset import ConvexPart, ObjectAsset, Primitive
from ragrasp.perception import backends as be_mod
from ragrasp.perception import partial_cloud as pc_mod
from ragrasp.perception.backends import available_backends, make_backend
from ragrasp.perception.cameras import bounding_sphere, sample_cameras
from ragrasp.perception.partial_cloud import render_partial_views
from ragrasp.perception.resample import center_points, resample, sample_view
from ragrasp.perception.store import (
    ensure_views,
    is_complete,
    list_scenes,
    read_views,
    scene_dir,
    write_views,
)
from ragrasp.seeds import derive_seed

BACKENDS = available_backends()
SCALES = (0.06, 0.12)


# --------------------------------------------------------------------------------- test objects
def _normalised(object_id: str, scale: float, raw_parts) -> ObjectAsset:
    """raw_parts: [(trimesh, Primitive | None)] in arbitrary units -> AABB-centred asset whose AABB
    half-diagonal is `scale` (same normalisation as the object library)."""
    allv = np.concatenate([m.vertices for m, _ in raw_parts])
    lo, hi = allv.min(0), allv.max(0)
    c = 0.5 * (lo + hi)
    k = scale / (0.5 * np.linalg.norm(hi - lo))
    parts = []
    for mesh, prim in raw_parts:
        p = None
        if prim is not None:
            p = Primitive(
                prim.kind,
                tuple(float(s) * k for s in prim.size),
                tuple(float(x) for x in (np.asarray(prim.pos) - c) * k),
                prim.quat,
            )
        parts.append(ConvexPart(np.asarray((mesh.vertices - c) * k), np.asarray(mesh.faces), p))
    return ObjectAsset(object_id, "test", scale, tuple(parts))


def _hull(seed: int, n: int = 40, axes=(1.0, 0.7, 0.5), centre=(0.0, 0.0, 0.0)) -> trimesh.Trimesh:
    pts = np.random.default_rng(seed).normal(size=(n, 3)) * np.asarray(axes) + np.asarray(centre)
    return trimesh.convex.convex_hull(pts)


def make_object(kind: str, scale: float) -> ObjectAsset:
    if kind == "box":
        he = np.array([1.0, 0.7, 0.4])
        return _normalised("box_000", scale, [(trimesh.creation.box(extents=2 * he), Primitive("box", tuple(he)))])
    if kind == "sphere":
        return _normalised("sphere_000", scale, [(trimesh.creation.icosphere(4, radius=1.0), Primitive("sphere", (1.0,)))])
    if kind == "cylinder":
        mesh = trimesh.creation.cylinder(radius=0.6, height=2.0, sections=64)
        return _normalised("cylinder_000", scale, [(mesh, Primitive("cylinder", (0.6, 1.0)))])
    if kind == "hull":
        return _normalised("hull_000", scale, [(_hull(0), None)])
    if kind == "compound":
        he = np.array([1.0, 0.3, 0.3])
        box = trimesh.creation.box(extents=2 * he)
        box.apply_translation([0.0, -0.4, 0.0])
        return _normalised(
            "compound_000",
            scale,
            [(box, Primitive("box", tuple(he), (0.0, -0.4, 0.0))), (_hull(1, axes=(0.3, 0.6, 0.3), centre=(0.0, 0.5, 0.0)), None)],
        )
    raise ValueError(kind)


OBJECT_KINDS = ("box", "sphere", "cylinder", "hull", "compound")


# ------------------------------------------------------------------------ ground-truth surface
# Tie tolerance: a point within TIE of several surface patches (an edge or a silhouette rim) may
# legitimately belong to any of them; we keep the patch that faces the camera best.
TIE = 1e-4  # m
# Facing tolerance on cos(normal, point->camera):
# - flat parts (box, hull meshes): 2e-3, i.e. only float round-off at grazing silhouette pixels.
# - curved primitives (sphere, cylinder side): the ground truth is the analytic surface, but EGL
#   rasterises MuJoCo's tessellation (64 slices/stacks) and embree casts against the part mesh
#   (icosphere subdiv 4, 64-section cylinder). A grazing ray can hit a facet that is front-facing
#   while the analytic normal at the closest point is tilted by up to half a facet angle
#   (<= pi/64 ~ 0.049 rad), so cos may dip to ~ -0.05 exactly at the silhouette. We allow 0.06.
COS_TOL_FLAT = 2e-3
COS_TOL_CURVED = 0.06


def _mesh_part(mesh: trimesh.Trimesh, pts: np.ndarray, view: np.ndarray):
    tris = mesh.triangles
    normals = mesh.face_normals
    n, f = len(pts), len(tris)
    closest = trimesh.triangles.closest_point(np.repeat(tris[None], n, 0).reshape(-1, 3, 3), np.repeat(pts, f, 0))
    d = np.linalg.norm(closest - np.repeat(pts, f, 0), axis=1).reshape(n, f)
    cos = view @ normals.T  # (n, f)
    dmin = d.min(1)
    best = np.where(d <= dmin[:, None] + TIE, cos, -np.inf).max(1)
    return dmin, best


def _sphere_part(prim: Primitive, pts: np.ndarray, view: np.ndarray):
    rel = pts - np.asarray(prim.pos)
    r = np.linalg.norm(rel, axis=1)
    return np.abs(r - prim.size[0]), np.einsum("ij,ij->i", rel / r[:, None], view)


def _cylinder_part(prim: Primitive, pts: np.ndarray, view: np.ndarray):
    assert prim.quat == (1.0, 0.0, 0.0, 0.0)
    rad, h = prim.size
    rel = pts - np.asarray(prim.pos)
    x, y, z = rel.T
    rho = np.hypot(x, y)
    d_side = np.hypot(rho - rad, np.maximum(np.abs(z) - h, 0.0))
    n_side = np.stack([x / rho, y / rho, np.zeros_like(x)], 1)
    shrink = np.minimum(1.0, rad / np.maximum(rho, 1e-12))
    ds, cs = [d_side], [np.einsum("ij,ij->i", n_side, view)]
    for sign in (1.0, -1.0):
        q = np.stack([x * shrink, y * shrink, np.full_like(z, sign * h)], 1)
        ds.append(np.linalg.norm(rel - q, axis=1))
        cs.append(sign * view[:, 2])
    d, c = np.stack(ds, 1), np.stack(cs, 1)
    dmin = d.min(1)
    return dmin, np.where(d <= dmin[:, None] + TIE, c, -np.inf).max(1)


def surface_check(asset: ObjectAsset, pts: np.ndarray, cam_pos: np.ndarray):
    """(distance to the true surface, best facing cosine, per-point cosine tolerance)."""
    pts = np.asarray(pts, dtype=np.float64)
    view = cam_pos - pts
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    ds, cs, tols = [], [], []
    for part in asset.parts:
        prim = part.primitive
        if prim is not None and prim.kind == "sphere":
            d, c = _sphere_part(prim, pts, view)
            tol = COS_TOL_CURVED
        elif prim is not None and prim.kind == "cylinder":
            d, c = _cylinder_part(prim, pts, view)
            tol = COS_TOL_CURVED
        else:  # box primitives and hull parts: their triangle mesh is the exact surface
            d, c = _mesh_part(part.mesh, pts, view)
            tol = COS_TOL_FLAT
        ds.append(d)
        cs.append(c)
        tols.append(np.full(len(pts), tol))
    d, c, t = np.stack(ds, 1), np.stack(cs, 1), np.stack(tols, 1)
    dmin = d.min(1)
    near = d <= dmin[:, None] + TIE
    best = np.where(near, c, -np.inf)
    j = best.argmax(1)
    rows = np.arange(len(pts))
    return dmin, best[rows, j], t[rows, j]


def chamfer(a: np.ndarray, b: np.ndarray) -> float:
    """Symmetric mean nearest-neighbour distance [m]."""
    return float(cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean()) / 2


_CACHE: dict = {}


def views_for(kind: str, scale: float, backend: str, seed: int = 7):
    key = (kind, scale, backend, seed)
    if key not in _CACHE:
        asset = make_object(kind, scale)
        _CACHE[key] = (asset, render_partial_views(asset, n_views=4, n_points=4096, seed=seed, backend=backend))
    return _CACHE[key]


# ------------------------------------------------------------------------------------- cameras
def test_cameras_follow_floating_view_protocol():
    asset = make_object("compound", 0.12)
    cams = sample_cameras(asset, 64, seed=3)
    centre, radius = bounding_sphere(asset)
    verts = asset.surface_mesh.vertices
    for cam in cams:
        r = cam.rotation
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(r), 1.0)
        assert abs(np.linalg.norm(cam.position) - 1.0) <= np.sqrt(3) * 0.05 + 1e-9
        # the optical axis passes within U(±0.05)^3 of the origin
        off = -cam.position - (-cam.position @ cam.forward) * cam.forward
        assert np.linalg.norm(off) <= np.sqrt(3) * 0.05 + 1e-9
        assert np.allclose(cam.extrinsic_matrix() @ cam.pose_matrix(), np.eye(4), atol=1e-12)
        # every object vertex projects inside the virtual crop
        k = cam.intrinsics
        pc = (cam.extrinsic_matrix() @ np.c_[verts, np.ones(len(verts))].T)[:3].T
        u = k.fx * pc[:, 0] / pc[:, 2] + k.cx
        v = k.fy * pc[:, 1] / pc[:, 2] + k.cy
        assert (u >= 0).all() and (u <= k.width).all() and (v >= 0).all() and (v <= k.height).all()
        assert max(k.width, k.height) == 160 and k.fx == k.fy
    # same seed -> same cameras; views do not depend on n_views
    again = sample_cameras(asset, 4, seed=3)
    for a, b in zip(cams[:4], again):
        assert np.array_equal(a.extrinsic_matrix(), b.extrinsic_matrix())
    other = sample_cameras(asset, 4, seed=4)
    assert not np.allclose(other[0].position, cams[0].position)


# ------------------------------------------------------------------------------------ backends
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("kind", OBJECT_KINDS)
@pytest.mark.parametrize("scale", SCALES)
def test_points_on_visible_surface(backend, kind, scale):
    asset, pv = views_for(kind, scale, backend)
    assert pv.backend == backend
    assert pv.points.shape == (4, 4096, 3) and pv.points.dtype == np.float32
    assert pv.extrinsics.shape == (4, 4, 4)
    assert np.isfinite(pv.points).all()
    assert (pv.n_hits >= 4096).all()  # no duplicated points at these sizes
    for v, cam_pos in enumerate(pv.camera_positions):
        d, cos, tol = surface_check(asset, pv.points[v], cam_pos)
        assert d.max() < 2e-3, f"{backend}/{kind}: point {d.max() * 1e3:.3f} mm off the surface"
        bad = cos < -tol
        assert not bad.any(), f"{backend}/{kind} view {v}: {bad.sum()} back-facing points, min cos {cos.min():.4f}"
        assert len(np.unique(pv.points[v], axis=0)) == 4096
    # negative control: seen from the antipodal camera, (nearly) all points are back-facing
    _, cos, tol = surface_check(asset, pv.points[0], -pv.camera_positions[0])
    assert (cos < -tol).mean() > 0.9


@pytest.mark.parametrize("backend", BACKENDS)
def test_same_seed_bitwise_different_seed_differs(backend):
    asset = make_object("compound", 0.06)
    a = render_partial_views(asset, seed=11, backend=backend)
    b = render_partial_views(asset, seed=11, backend=backend)
    c = render_partial_views(asset, seed=12, backend=backend)
    assert a.points.tobytes() == b.points.tobytes()
    assert np.array_equal(a.extrinsics, b.extrinsics)
    assert not np.array_equal(a.points, c.points)
    assert not np.allclose(a.camera_positions, c.camera_positions)
    # view k depends only on (seed, k)
    two = render_partial_views(asset, n_views=2, seed=11, backend=backend)
    assert two.points.tobytes() == a.points[:2].tobytes()


@pytest.mark.skipif("egl" not in BACKENDS, reason="EGL unavailable here")
def test_egl_unprojection_matches_exact_rays():
    """Pixel by pixel, EGL depth unprojection equals mj_multiRay's exact hit (flat faces)."""
    asset = make_object("compound", 0.12)
    cams = sample_cameras(asset, 3, seed=5)
    with make_backend("egl", asset) as egl, make_backend("multiray", asset) as mr:
        for cam in cams:
            i_e, p_e = egl.cast(cam)
            i_m, p_m = mr.cast(cam)
            common, ie, im = np.intersect1d(i_e, i_m, return_indices=True)
            assert len(common) > 0.99 * max(len(i_e), len(i_m))  # only silhouette pixels may differ
            assert np.abs(p_e[ie] - p_m[im]).max() < 2e-5


@pytest.mark.parametrize("kind", OBJECT_KINDS)
@pytest.mark.parametrize("scale", SCALES)
def test_backends_agree(kind, scale):
    ref = views_for(kind, scale, "multiray")[1]
    for other in BACKENDS:
        pv = views_for(kind, scale, other)[1]
        assert np.array_equal(pv.extrinsics, ref.extrinsics)
        for v in range(4):
            cd = chamfer(pv.points[v], ref.points[v])
            assert cd < 3e-3, f"{other} vs multiray on {kind}: chamfer {cd * 1e3:.3f} mm"


def test_auto_falls_back_without_egl(monkeypatch):
    asset = make_object("box", 0.06)
    monkeypatch.setattr(be_mod, "egl_available", lambda: (False, "no EGL in this test"))
    pv = render_partial_views(asset, n_views=1, backend="auto")
    assert pv.backend == "multiray" and pv.points.shape == (1, 4096, 3)

    def broken(*a, **k):
        raise RuntimeError("EGL context lost")

    monkeypatch.setattr(be_mod, "egl_available", lambda: (True, "ok"))
    monkeypatch.setattr(be_mod, "EglBackend", broken)
    assert render_partial_views(asset, n_views=1, backend="auto").backend == "multiray"

    class FailingEgl:  # EGL initialises but dies while rendering
        name = "egl"

        def __init__(self, asset):
            pass

        def cast(self, camera):
            raise RuntimeError("GL_OUT_OF_MEMORY")

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            pass

    monkeypatch.setattr(be_mod, "EglBackend", FailingEgl)
    assert render_partial_views(asset, n_views=2, backend="auto").backend == "multiray"
    with pytest.raises(RuntimeError, match="GL_OUT_OF_MEMORY"):  # explicit "egl" does not hide it
        render_partial_views(asset, n_views=1, backend="egl")
    with pytest.raises(ValueError, match="unknown point-cloud backend"):
        render_partial_views(asset, n_views=1, backend="raytracer")


def _render_in_child(seed):
    pv = render_partial_views(make_object("box", 0.06), n_views=1, seed=seed, backend="auto")
    return pv.backend, pv.points.shape


@pytest.mark.skipif("egl" not in BACKENDS, reason="EGL unavailable here")
def test_forked_child_after_egl_falls_back():
    """Mesa EGL state does not survive fork(): a forked child must fall back, not hang."""
    import multiprocessing as mp

    render_partial_views(make_object("box", 0.06), n_views=1, backend="egl")  # EGL live in parent
    with mp.get_context("fork").Pool(1) as pool:
        backend, shape = pool.apply_async(_render_in_child, (3,)).get(timeout=60)
    assert backend == "multiray" and shape == (1, 4096, 3)


def test_thin_object_refines_grid_then_duplicates(monkeypatch):
    he = np.array([1.0, 1.0, 0.02])
    plate = _normalised("plate_000", 0.12, [(trimesh.creation.box(extents=2 * he), Primitive("box", tuple(he)))])
    pv = render_partial_views(plate, n_views=4, seed=1, backend="multiray", grid=40)
    assert pv.points.shape == (4, 4096, 3) and (pv.n_hits >= 4096).all()
    assert (pv.image_sizes.max(1) > 40).all()  # the 40-pixel crop was refined for every view
    monkeypatch.setattr(pc_mod, "MAX_GRID", 48)
    dup = render_partial_views(plate, n_views=2, seed=1, backend="multiray", grid=40)
    assert dup.points.shape == (2, 4096, 3) and (dup.n_hits < 4096).all()
    assert len(np.unique(dup.points[0], axis=0)) == dup.n_hits[0]  # every hit used, rest duplicates


def test_timing_print():
    asset = make_object("hull", 0.12)
    line = []
    for backend in BACKENDS:
        pv = render_partial_views(asset, n_views=4, seed=0, backend=backend)
        line.append(f"{backend} {np.median(pv.timings_ms):.1f} ms/view")
    print("partial-view timing (median of 4):", ", ".join(line))


# --------------------------------------------------------------------------------------- store
def _mtimes(path):
    out = {}
    for dirpath, _, files in os.walk(path):
        out[dirpath] = os.stat(dirpath).st_mtime_ns
        for f in files:
            out[os.path.join(dirpath, f)] = os.stat(os.path.join(dirpath, f)).st_mtime_ns
    return out


def test_store_round_trip_and_idempotence(tmp_path):
    asset, pv = views_for("compound", 0.06, "multiray")
    assert asset.scene_id == "compound_000/scale060"
    assert write_views(tmp_path, pv) is True
    path = scene_dir(tmp_path, asset.scene_id)
    assert path == tmp_path / "compound_000" / "scale060.zarr" and path.is_dir()
    back = read_views(tmp_path, asset.scene_id)
    assert back.points.tobytes() == pv.points.tobytes() and back.points.dtype == np.float32
    assert np.array_equal(back.extrinsics, pv.extrinsics)
    assert np.array_equal(back.intrinsics, pv.intrinsics)
    assert np.array_equal(back.n_hits, pv.n_hits)
    assert np.allclose(back.camera_positions, pv.camera_positions, atol=1e-12)
    assert (back.backend, back.seed, back.scene_id) == (pv.backend, pv.seed, asset.scene_id)
    attrs = dict(zarr.open_group(store=LocalStore(path, read_only=True), mode="r").attrs)
    assert attrs["schema_version"] == 1 and attrs["complete"] is True and attrs["backend"] == pv.backend

    before = _mtimes(tmp_path)
    time.sleep(0.01)
    assert write_views(tmp_path, pv) is False
    assert _mtimes(tmp_path) == before  # nothing touched
    assert write_views(tmp_path, pv, overwrite=True) is True
    assert read_views(tmp_path, asset.scene_id).points.tobytes() == pv.points.tobytes()
    assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]  # no temp left behind

    _, pv2 = views_for("box", 0.12, "multiray")
    write_views(tmp_path, pv2)
    (tmp_path / "box_000" / ".scale999.zarr.tmp-1-deadbeef").mkdir()  # a crashed writer's leftover
    assert list_scenes(tmp_path) == ["box_000/scale120", "compound_000/scale060"]


def test_store_incomplete_and_unknown_schema(tmp_path):
    asset, pv = views_for("box", 0.06, "multiray")
    sid = asset.scene_id
    with pytest.raises(StoreError, match="no stored views"):
        read_views(tmp_path, sid)
    # a bare directory (e.g. a half-copied scene)
    path = scene_dir(tmp_path, sid)
    path.mkdir(parents=True)
    with pytest.raises(StoreError) as exc:
        read_views(tmp_path, sid)
    assert str(path) in str(exc.value)
    assert not is_complete(tmp_path, sid)
    assert list_scenes(tmp_path) == [] and list_scenes(tmp_path, include_incomplete=True) == [sid]
    assert write_views(tmp_path, pv) is True  # replaced, not skipped
    assert read_views(tmp_path, sid).points.tobytes() == pv.points.tobytes()
    # arrays present but the complete marker missing
    group = zarr.open_group(store=LocalStore(path), mode="r+")
    group.attrs["complete"] = False
    with pytest.raises(StoreError, match="incomplete") as exc:
        read_views(tmp_path, sid)
    assert str(path) in str(exc.value)
    # unknown schema version
    group.attrs.update({"complete": True, "schema_version": 99})
    with pytest.raises(StoreError, match="schema_version=99"):
        read_views(tmp_path, sid)
    with pytest.raises(StoreError, match="invalid scene id"):
        read_views(tmp_path, "../evil/scale060")


def test_ensure_views_renders_once(tmp_path):
    asset = make_object("sphere", 0.06)
    a = ensure_views(tmp_path, asset, seed=5, backend="multiray")
    stamp = _mtimes(tmp_path)
    b = ensure_views(tmp_path, asset, seed=5, backend="multiray")
    assert a.points.tobytes() == b.points.tobytes() and _mtimes(tmp_path) == stamp
    with pytest.raises(StoreError, match="seed"):
        ensure_views(tmp_path, asset, seed=6, backend="multiray")
    c = ensure_views(tmp_path, asset, seed=6, backend="multiray", overwrite=True)
    assert c.seed == 6 and read_views(tmp_path, asset.scene_id).seed == 6


# ------------------------------------------------------------------------------------ resample
def test_resample_shape_and_determinism():
    pts = np.random.default_rng(0).normal(size=(4096, 3)).astype(np.float32)
    a = resample(pts, 1024, 3)
    b = resample(pts, 1024, np.random.default_rng(3))
    assert a.shape == (1024, 3) and a.dtype == np.float32
    assert np.array_equal(a, b)
    assert not np.array_equal(a, resample(pts, 1024, 4))
    assert cKDTree(pts).query(a)[0].max() == 0.0  # every output row is an input point
    small = resample(pts[:10], 1024, 0)  # with replacement
    assert small.shape == (1024, 3) and len(np.unique(small, axis=0)) <= 10
    batch = resample(np.stack([pts, pts + 1]), 256, 0, center=True)
    assert batch.shape == (2, 256, 3) and np.abs(batch.mean(1)).max() < 1e-5
    centred, mean = center_points(a)
    assert np.allclose(centred + mean, a, atol=1e-6)
    one, view = sample_view(np.stack([pts, pts + 1, pts + 2]), 1024, 9)
    assert one.shape == (1024, 3) and 0 <= view < 3
    with pytest.raises(ValueError):
        resample(pts, 1024, None)
    with pytest.raises(ValueError):
        resample(pts[:, :2], 1024, 0)


def test_derive_seed_is_stable():
    assert derive_seed(0, "box_000/scale060") == derive_seed(0, "box_000/scale060")
    assert derive_seed(0, "box_000/scale060") != derive_seed(0, "box_000/scale080")
    assert derive_seed(1, "box_000/scale060") != derive_seed(0, "box_000/scale060")
    assert 0 <= derive_seed(123, "x/scale100") < 2**63
