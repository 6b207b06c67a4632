"""The user's object: a mesh file or a captured partial point cloud, validated and put in our frame.

Why one module: every way a user's file can be wrong (empty, too few points, NaN, the wrong units, a
mesh with holes or several bodies) must stop the command with *one* line naming the file and what was
expected, before anything is computed or written. The frame convention is the object library's
(`ragrasp.objects.normalize`): origin at the object's AABB centre, metres, +z up. The input's own
size is kept (a robot grasps the real object), so only units and orientation change; the offset of
our origin in the input frame is reported so grasps can be mapped back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

from ragrasp.errors import ObjectError, RagraspError

__all__ = ["CLOUD_SUFFIXES", "InputError", "MESH_SUFFIXES", "UserObject", "load_cloud", "load_mesh",
           "load_user_object", "parse_camera", "parse_up", "MIN_POINTS", "SIZE_RANGE"]  # fmt: skip

MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf", ".off")
CLOUD_SUFFIXES = (".pcd", ".npy", ".xyz", ".txt")
#: .ply is both: a PLY with faces is a mesh, one without is a cloud.
MIN_POINTS = 100
#: Plausible AABB half-diagonal [m] of a hand-graspable object; outside it the units are wrong.
SIZE_RANGE = (0.01, 0.5)
UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}


class InputError(RagraspError, ValueError):
    """A user's object file is unusable; the message names the file and what was expected."""


@dataclass
class UserObject:
    """The user's object in our frame: its partial cloud (N, 3) float32 [m] (None for a mesh until a
    view is rendered), the mesh (trimesh, object frame) when one was given, and the frame change."""

    path: Path
    kind: str  # "mesh" | "cloud"
    points: np.ndarray | None
    mesh: trimesh.Trimesh | None
    #: input frame -> ours: p_ours = rotation @ (units * p_input) - offset  (offset in our axes)
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    units: float = 1.0

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def half_diagonal(self) -> float:
        pts = self.mesh.vertices if self.mesh is not None else self.points
        lo, hi = np.min(pts, axis=0), np.max(pts, axis=0)
        return 0.5 * float(np.linalg.norm(hi - lo))


def parse_up(up: str | None) -> np.ndarray:
    """Rotation taking the named input axis ('x', '-y', 'z', ...) to +z (identity for None / 'z')."""
    if up is None:
        return np.eye(3)
    key = up.strip().lower()
    axes = {"x": 0, "y": 1, "z": 2}
    sign = -1.0 if key.startswith("-") else 1.0
    if key.lstrip("+-") not in axes:
        raise InputError(f"--up {up!r}: expected one of x, y, z, -x, -y, -z")
    v = np.zeros(3)
    v[axes[key.lstrip("+-")]] = sign
    rot, _ = trimesh.geometry.align_vectors(v, [0.0, 0.0, 1.0], return_angle=True)
    return np.asarray(rot)[:3, :3]


def parse_camera(camera: str | None) -> np.ndarray | None:
    """A 4x4 camera-to-world pose from a file (.npy, or text with 16 numbers) or 16 comma-separated numbers."""
    if camera is None:
        return None
    p = Path(camera)
    try:
        if p.suffix == ".npy" and p.exists():
            m = np.load(p)
        elif p.exists():
            m = np.loadtxt(p)
        else:
            m = np.array([float(x) for x in camera.replace(",", " ").split()])
    except (ValueError, OSError) as exc:
        raise InputError(f"--camera {camera!r}: expected a 4x4 camera-to-world matrix (file or 16 numbers): {exc}") from None
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    if m.size != 16 or not np.isfinite(m).all():
        raise InputError(f"--camera {camera!r}: expected 16 finite numbers (a 4x4 camera-to-world matrix), got {m.size}")
    m = m.reshape(4, 4)
    r = m[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
        raise InputError(f"--camera {camera!r}: the 3x3 block is not a rotation")
    return m


def _read_cloud(path: Path) -> np.ndarray:
    """(N, 3) float64 raw points of a PLY / PCD / NPY / XYZ file, in the file's own units."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        elif suffix in (".xyz", ".txt"):
            arr = np.loadtxt(path, ndmin=2)[:, :3] if path.stat().st_size else np.zeros((0, 3))
        elif suffix == ".pcd":
            arr = _read_pcd(path)
        else:  # .ply point cloud
            geom = trimesh.load(path, process=False)
            arr = np.asarray(getattr(geom, "vertices", np.zeros((0, 3))))
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - numpy / trimesh raise many types for corrupt files
        raise InputError(f"{path}: unreadable point cloud ({type(exc).__name__}: {exc})") from None
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 3:
        raise InputError(f"{path}: expected an (N, 3) array of points, got shape {arr.shape}")
    return arr[:, :3]


def _read_pcd(path: Path) -> np.ndarray:
    """ASCII or binary PCD (x y z first, float32/float64 fields): the common output of RGB-D drivers."""
    raw = path.read_bytes()
    header, fields, sizes, types, counts, n, data_kind = {}, [], [], [], [], 0, "ascii"
    pos = 0
    while pos < len(raw):
        end = raw.index(b"\n", pos)
        line = raw[pos:end].decode("ascii", "replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            data_kind = vals[0].lower()
            break
    fields = header.get("FIELDS", [])
    sizes = [int(s) for s in header.get("SIZE", [])]
    types = header.get("TYPE", [])
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
    n = int(header.get("POINTS", ["0"])[0])
    if fields[:3] != ["x", "y", "z"]:
        raise InputError(f"{path}: PCD fields {fields}; expected x y z first")
    if data_kind == "ascii":
        text = raw[pos:].decode("ascii", "replace").strip()
        return np.loadtxt(text.splitlines(), ndmin=2)[:, :3] if text else np.zeros((0, 3))
    if data_kind != "binary":
        raise InputError(f"{path}: PCD DATA {data_kind}; expected ascii or binary (not compressed)")
    kinds = {("F", 4): "<f4", ("F", 8): "<f8", ("U", 1): "u1", ("U", 2): "<u2", ("U", 4): "<u4", ("I", 1): "i1",
             ("I", 2): "<i2", ("I", 4): "<i4"}  # fmt: skip
    dtype = np.dtype([(f, kinds[(t, s)], (c,)) for f, s, t, c in zip(fields, sizes, types, counts)])
    rec = np.frombuffer(raw, dtype=dtype, count=n, offset=pos)
    return np.stack([rec["x"][:, 0], rec["y"][:, 0], rec["z"][:, 0]], axis=1)


def _check_size(path: Path, half_diag: float, units_name: str) -> None:
    lo, hi = SIZE_RANGE
    if not lo <= half_diag <= hi:
        hint = "; the file is probably in millimetres: pass --units mm" if half_diag > hi * 10 else ""
        raise InputError(f"{path}: object half-diagonal is {half_diag:.4g} m with --units {units_name}; expected "
                         f"{lo}-{hi} m (a hand-graspable object){hint}")  # fmt: skip


def load_cloud(path: str | Path, units: str = "m", up: str | None = None, camera: str | None = None) -> UserObject:
    """A captured partial cloud in our frame: camera pose applied, units to metres, +z up, origin at
    the cloud's AABB centre (refined later on the completed shape, see `pipeline.centre_on_completion`)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file (expected a point cloud: {', '.join(CLOUD_SUFFIXES + ('.ply',))})")
    pts = _read_cloud(path)
    if len(pts) == 0:
        raise InputError(f"{path}: empty point cloud; expected at least {MIN_POINTS} points")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise InputError(f"{path}: {int(bad.sum())} of {len(pts)} points are NaN/inf (row {int(np.argmax(bad))}); "
                         "expected finite x y z (drop invalid depth pixels first)")  # fmt: skip
    if len(pts) < MIN_POINTS:
        raise InputError(f"{path}: only {len(pts)} points; expected at least {MIN_POINTS} for a usable partial view")
    cam = parse_camera(camera)
    if cam is not None:
        pts = pts @ cam[:3, :3].T + cam[:3, 3] / UNITS[units]
    scale = UNITS[units]
    rot = parse_up(up)
    ours = (pts * scale) @ rot.T
    lo, hi = ours.min(axis=0), ours.max(axis=0)
    _check_size(path, 0.5 * float(np.linalg.norm(hi - lo)), units)
    if np.ptp(ours, axis=0).min() <= 1e-9:
        raise InputError(f"{path}: all points are collinear or identical; expected a surface patch")
    offset = 0.5 * (lo + hi)
    return UserObject(path, "cloud", (ours - offset).astype(np.float32), None, rot, offset, scale)


def load_mesh(path: str | Path, units: str = "m", up: str | None = None) -> UserObject:
    """A watertight single-body mesh in our frame (units, +z up, origin at its AABB centre)."""
    from ragrasp.objects.normalize import check_mesh

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file (expected a mesh: {', '.join(MESH_SUFFIXES + ('.ply',))})")
    try:
        geom = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001
        raise InputError(f"{path}: unreadable mesh ({type(exc).__name__}: {exc})") from None
    if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
        raise InputError(f"{path}: no triangles; expected a triangle mesh (OBJ/STL/PLY/GLB)")
    try:
        check_mesh(np.asarray(geom.vertices), np.asarray(geom.faces), str(path))
    except ObjectError as exc:
        raise InputError(str(exc)) from None
    mesh = trimesh.Trimesh(geom.vertices, geom.faces, process=True)
    bodies = mesh.split(only_watertight=False)
    if len(bodies) > 1:
        raise InputError(f"{path}: {len(bodies)} separate bodies; expected one connected object (export one body)")
    if not mesh.is_watertight:
        n_open = int(len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)))
        raise InputError(f"{path}: non-manifold / not watertight mesh ({n_open} open edges); expected a closed surface "
                         "(repair it, e.g. fill holes, before grasping)")  # fmt: skip
    scale = UNITS[units]
    rot = parse_up(up)
    v = (np.asarray(mesh.vertices) * scale) @ rot.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    _check_size(path, 0.5 * float(np.linalg.norm(hi - lo)), units)
    offset = 0.5 * (lo + hi)
    out = trimesh.Trimesh(v - offset, mesh.faces, process=False)
    if out.volume < 0:
        out.invert()
    return UserObject(path, "mesh", None, out, rot, offset, scale)


def load_user_object(path: str | Path, units: str = "m", up: str | None = None, camera: str | None = None) -> UserObject:
    """Dispatch on the file: meshes (OBJ/STL/GLB/OFF, PLY with faces) or clouds (PCD/NPY/XYZ, PLY without)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if units not in UNITS:
        raise InputError(f"--units {units!r}: expected one of {sorted(UNITS)}")
    if not path.is_file():
        raise InputError(f"{path}: no such file; expected a mesh ({', '.join(MESH_SUFFIXES)}, .ply) "
                         f"or a point cloud ({', '.join(CLOUD_SUFFIXES)}, .ply)")  # fmt: skip
    if suffix == ".ply" and path.is_file():
        try:
            has_faces = len(getattr(trimesh.load(path, process=False), "faces", ())) > 0
        except Exception as exc:  # noqa: BLE001
            raise InputError(f"{path}: unreadable PLY ({type(exc).__name__}: {exc})") from None
        suffix = ".obj" if has_faces else ".xyz"
    if suffix in MESH_SUFFIXES:
        if camera is not None:
            raise InputError(f"{path}: --camera applies to captured point clouds, not meshes")
        return load_mesh(path, units, up)
    if suffix in CLOUD_SUFFIXES:
        return load_cloud(path, units, up, camera)
    raise InputError(f"{path}: unknown file type {path.suffix!r}; expected a mesh ({', '.join(MESH_SUFFIXES)}, .ply) "
                     f"or a point cloud ({', '.join(CLOUD_SUFFIXES)}, .ply)")  # fmt: skip
