"""The user's object: a mesh file or a captured partial point cloud, validated and put in our frame.

Why one module: every way a user's file can be wrong (missing, a directory, truncated, empty, too few
or degenerate points, NaN, the wrong units) must stop the command with *one* line naming the file and
what was expected, before anything is computed or written. The frame convention is the object
library's (`ragrasp.objects.normalize`): origin at the object's AABB centre, metres, +z up.

Meshes are read by the object library's own loader (`ragrasp.objects.mesh_folder.load_mesh_parts`):
what a mesh-folder object set accepts, `ragrasp grasp` accepts — several bodies, open surfaces, OBJ
groups, faces that do not share vertices. The view is rendered from the mesh as it is; `--verify`
decomposes the parts into convex pieces as the library does (`pipeline.physics_asset`).

Scale. The input's own size is kept (a robot grasps the real object): ``units`` (m, cm, mm; default m)
converts the file to metres, or ``size`` (meshes only) rescales the mesh so its AABB half-diagonal is
``size`` metres — for a mesh whose units are unknown. Without either, a half-diagonal outside
`SIZE_RANGE` is refused with the measured value and the units under which it would be plausible.

Degenerate inputs are judged by the singular values of the centred points, so the rule is the same in
every orientation: a cloud must span a surface (its second singular value at least `LINE_RATIO` of the
first; a flat patch, e.g. one face of a box seen head-on, is a valid partial view) and hold at least
`MIN_POINTS` distinct points; a mesh must not be flat (third singular value at least `FLAT_RATIO` of
the first).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ragrasp.errors import ObjectError
from ragrasp.inference.errors import InputError
from ragrasp.inference.filecheck import check_complete, read_pcd_header, read_ply_header
from ragrasp.inference.request import finite_number

__all__ = ["CLOUD_SUFFIXES", "FLAT_RATIO", "LINE_RATIO", "MESH_SUFFIXES", "MIN_POINTS", "SIZE_RANGE", "UNITS",
           "UserMesh", "UserObject", "check_object_args", "check_table", "input_kind", "load_cloud", "load_mesh", "load_user_object",
           "parse_camera", "parse_up"]  # fmt: skip

MESH_SUFFIXES = (".obj", ".stl", ".glb", ".gltf", ".off")
CLOUD_SUFFIXES = (".pcd", ".npy", ".xyz", ".txt")
#: .ply is both: a PLY whose header declares faces is a mesh, one without is a cloud.
MIN_POINTS = 100
#: Plausible AABB half-diagonal [m] of a hand-graspable object; outside it the units are wrong.
SIZE_RANGE = (0.01, 0.5)
UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
#: A cloud whose spread across its main axis is below this fraction of the spread along it is a line.
LINE_RATIO = 0.01
#: A mesh whose thinnest principal spread is below this fraction of its largest is flat (no volume).
FLAT_RATIO = 1e-3
#: Points closer than this [m] (after units) count as one when counting distinct points.
DISTINCT_RESOLUTION = 1e-6
_NUMBERS = re.compile(r"^[\s,;+\-0-9.eE]+$")


@dataclass(frozen=True, eq=False)
class UserMesh:
    """The user's mesh as arrays (object frame [m], outward faces when watertight). Plain numpy, so a
    `UserObject` read in another process (`ragrasp.inference.companion`) pickles without trimesh."""

    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64

    @property
    def bounds(self) -> np.ndarray:
        return np.stack([self.vertices.min(axis=0), self.vertices.max(axis=0)])


@dataclass
class UserObject:
    """The user's object in our frame: its partial cloud (N, 3) float32 [m] (None for a mesh until a
    view is rendered), the mesh (object frame) and its parts (`RawPart`s as the file holds them, for
    the convex decomposition of `--verify`) when one was given, and the frame change."""

    path: Path
    kind: str  # "mesh" | "cloud"
    points: np.ndarray | None
    mesh: UserMesh | None
    #: input frame -> ours: p_ours = rotation @ (units * p_input) - offset  (offset in our axes)
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    units: float = 1.0  # metres per input unit (from --units, or the --size rescale factor)
    parts: tuple = ()
    n_bodies: int = 1
    watertight: bool = True
    #: a mesh's rendered partial view: the backend that drew it (None until rendered) and its seconds
    view_backend: str | None = None
    view_seconds: float = 0.0

    @property
    def name(self) -> str:
        return self.path.stem

    @property
    def half_diagonal(self) -> float:
        pts = self.mesh.vertices if self.mesh is not None else self.points
        lo, hi = np.min(pts, axis=0), np.max(pts, axis=0)
        return 0.5 * float(np.linalg.norm(hi - lo))


#: --up axis -> the rotation taking it to +z (a quarter / half turn about x or y; numbers, no library needed).
_UP = {"z": np.eye(3), "-z": np.diag([1.0, -1.0, -1.0]),
       "x": np.array([[0.0, 0, -1], [0, 1, 0], [1, 0, 0]]), "-x": np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
       "y": np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]), "-y": np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])}  # fmt: skip


def parse_up(up: str | None) -> np.ndarray:
    """Rotation taking the named input axis ('x', '-y', 'z', ...) to +z (identity for None / 'z')."""
    if up is None:
        return np.eye(3)
    key = str(up).strip().lower().removeprefix("+")
    if key not in _UP:
        raise InputError(f"--up {up!r}: expected one of x, y, z, -x, -y, -z")
    return _UP[key].copy()


def parse_camera(camera: str | None) -> np.ndarray | None:
    """A 4x4 camera-to-world pose: 16 numbers (comma / space separated), or a file (.npy, or text
    holding 16 numbers). A value that is not all numbers is a path, and a missing path says so."""
    if camera is None:
        return None
    text = str(camera)
    p = Path(text)
    expect = "expected a 4x4 camera-to-world matrix (a .npy / text file, or 16 numbers)"
    if _NUMBERS.match(text) and not p.is_file():
        try:
            m = np.array([float(x) for x in text.replace(",", " ").replace(";", " ").split()])
        except ValueError:
            raise InputError(f"--camera {text!r}: not 16 numbers; {expect}") from None
    else:
        if p.is_dir():
            raise InputError(f"--camera {text}: is a directory; {expect}")
        if not p.is_file():
            raise InputError(f"--camera {text}: no such file; {expect}")
        try:
            m = np.load(p, allow_pickle=False) if p.suffix.lower() == ".npy" else np.loadtxt(p)
        except (ValueError, OSError, EOFError) as exc:
            raise InputError(f"--camera {text}: unreadable ({type(exc).__name__}: {exc}); {expect}") from None
    m = np.asarray(m, dtype=np.float64).reshape(-1)
    if m.size != 16 or not np.isfinite(m).all():
        raise InputError(f"--camera {text!r}: expected 16 finite numbers (a 4x4 camera-to-world matrix), got "
                         f"{m.size}{'' if np.isfinite(m).all() else ' with NaN/inf'}")  # fmt: skip
    m = m.reshape(4, 4)
    r = m[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
        raise InputError(f"--camera {text!r}: the upper-left 3x3 block is not a rotation")
    if not np.allclose(m[3], [0, 0, 0, 1], atol=1e-9):
        raise InputError(f"--camera {text!r}: the last row must be 0 0 0 1")
    return m


def input_kind(path: str | Path) -> str:
    """'mesh' or 'cloud' from the file name (and a PLY's header): cheap, reads no geometry."""
    path = Path(path)
    kinds = (f"expected a mesh ({', '.join(MESH_SUFFIXES)}, .ply) or a point cloud "
             f"({', '.join(CLOUD_SUFFIXES)}, .ply)")  # fmt: skip
    if path.is_dir():
        raise InputError(f"{path}: is a directory; {kinds} file")
    if not path.is_file():
        raise InputError(f"{path}: no such file; {kinds}")
    suffix = path.suffix.lower()
    if suffix == ".ply":
        if path.stat().st_size == 0:
            raise InputError(f"{path}: empty file (0 bytes); {kinds}")
        return "mesh" if read_ply_header(path).n_faces > 0 else "cloud"
    if suffix in MESH_SUFFIXES:
        return "mesh"
    if suffix in CLOUD_SUFFIXES:
        return "cloud"
    raise InputError(f"{path}: unknown file type {path.suffix!r}; {kinds}")


def check_object_args(path: str | Path, units: str | None = None, up: str | None = None, camera: str | None = None,
                      size: float | str | None = None) -> str:  # fmt: skip
    """Every object argument checked without reading the geometry; returns the input kind.

    Rule for scale: ``units`` (m / cm / mm) applies to meshes and clouds; ``size`` (a half-diagonal in
    metres) is for meshes only and replaces ``units`` (giving both is refused: which would win?)."""
    if units is not None and units not in UNITS:
        raise InputError(f"--units {units!r}: expected one of {', '.join(UNITS)}")
    parse_up(up)
    kind = input_kind(path)
    if size is not None:
        h = finite_number(size, "--size")
        lo, hi = SIZE_RANGE
        if not lo <= h <= hi:
            raise InputError(f"--size {size}: expected an AABB half-diagonal of {lo}-{hi} m (a hand-graspable object)")
        if kind == "cloud":
            raise InputError(f"--size applies to meshes: a partial view's extent is not the object's size; give the "
                             f"cloud's --units (m, cm, mm) for {path}")  # fmt: skip
        if units is not None:
            raise InputError("--size and --units both given: --size rescales the mesh to a known half-diagonal, "
                             "--units converts known units; pass one of them")  # fmt: skip
    if camera is not None:
        if kind == "mesh":
            raise InputError(f"{path}: --camera applies to captured point clouds, not meshes")
        parse_camera(camera)
    return kind


def _read_cloud(path: Path) -> np.ndarray:
    """(N, 3) float64 raw points of a PLY / PCD / NPY / XYZ file, in the file's own units."""
    suffix = path.suffix.lower()
    try:
        if suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        elif suffix in (".xyz", ".txt"):
            arr = np.loadtxt(path, ndmin=2)
        elif suffix == ".pcd":
            arr = _read_pcd(path)
        else:  # .ply point cloud
            import trimesh

            geom = trimesh.load(path, process=False)
            arr = np.asarray(getattr(geom, "vertices", np.zeros((0, 3))))
    except InputError:
        raise
    except Exception as exc:  # noqa: BLE001 - numpy / trimesh raise many types for corrupt files
        raise InputError(f"{path}: unreadable point cloud ({type(exc).__name__}: {exc})") from None
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 2 or (arr.shape[1] < 3 and arr.size):
        raise InputError(f"{path}: expected an (N, 3) array of points (x y z per row), got shape {arr.shape}")
    return arr[:, :3] if arr.size else np.zeros((0, 3))


def _read_pcd(path: Path) -> np.ndarray:
    """ASCII or binary PCD (x y z first, float32/float64 fields): the common output of RGB-D drivers."""
    raw = path.read_bytes()
    header, pos = read_pcd_header(path, raw)
    data_kind = header["DATA"][0].lower() if header["DATA"] else "ascii"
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


def _size_error(path: Path, raw_half_diag: float, units: str | None, kind: str) -> InputError | None:
    """None when the half-diagonal (``raw_half_diag`` in file units) is plausible under ``units``;
    else the error naming the measurement and the units under which it would be plausible."""
    lo, hi = SIZE_RANGE
    unit = units or "m"
    h = raw_half_diag * UNITS[unit]
    if lo <= h <= hi:
        return None
    fits = [u for u in UNITS if u != unit and lo <= raw_half_diag * UNITS[u] <= hi]
    hint = "; ".join(f"if the file is in {u}, pass --units {u} (half-diagonal {raw_half_diag * UNITS[u]:.3g} m)"
                     for u in fits)  # fmt: skip
    if kind == "mesh":
        hint = (hint + "; " if hint else "") + "if its units are unknown, pass --size HALF_DIAGONAL_M to rescale it"
    elif not hint:
        hint = "no unit makes it hand-sized: crop the cloud to the object"
    given = f"--units {unit}" if units else "units m (the default)"
    return InputError(f"{path}: object half-diagonal is {h:.4g} m with {given}; expected {lo}-{hi} m "
                      f"(a hand-graspable object); {hint}")  # fmt: skip


def _principal_spread(points: np.ndarray) -> np.ndarray:
    """Singular values of the centred points (descending): the spread along the principal axes."""
    c = points - points.mean(axis=0)
    return np.sqrt(np.clip(np.linalg.eigvalsh(c.T @ c)[::-1], 0.0, None))


def _check_cloud_shape(path: Path, pts: np.ndarray) -> None:
    distinct = len(np.unique(np.round(pts / DISTINCT_RESOLUTION).astype(np.int64), axis=0))
    if distinct < MIN_POINTS:
        raise InputError(f"{path}: only {distinct} distinct points of {len(pts)} (the rest repeat them); expected at "
                         f"least {MIN_POINTS} distinct points for a usable partial view")  # fmt: skip
    s = _principal_spread(pts)
    if s[1] <= LINE_RATIO * s[0]:
        raise InputError(f"{path}: the points lie on one line (spread across it {s[1] / max(s[0], 1e-300):.2%} of the "
                         f"spread along it, below {LINE_RATIO:.0%}); expected a surface patch of the object")  # fmt: skip


def load_cloud(path: str | Path, units: str | None = None, up: str | None = None, camera: str | None = None) -> UserObject:
    """A captured partial cloud in our frame: camera pose applied, units to metres, +z up, origin at
    the cloud's AABB centre (refined later on the completed shape, see `pipeline._centre_on_completion`)."""
    path = Path(path)
    check_object_args(path, units, up, camera)
    check_complete(path)
    pts = _read_cloud(path)
    if len(pts) == 0:
        raise InputError(f"{path}: empty point cloud; expected at least {MIN_POINTS} points")
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        raise InputError(f"{path}: {int(bad.sum())} of {len(pts)} points are NaN/inf (row {int(np.argmax(bad))}); "
                         "expected finite x y z (drop invalid depth pixels first)")  # fmt: skip
    if len(pts) < MIN_POINTS:
        raise InputError(f"{path}: only {len(pts)} points; expected at least {MIN_POINTS} for a usable partial view")
    scale = UNITS[units or "m"]
    cam = parse_camera(camera)
    if cam is not None:
        pts = pts @ cam[:3, :3].T + cam[:3, 3] / scale
    rot = parse_up(up)
    ours = (pts * scale) @ rot.T
    lo, hi = ours.min(axis=0), ours.max(axis=0)
    err = _size_error(path, 0.5 * float(np.linalg.norm(hi - lo)) / scale, units, "cloud")
    if err is not None:
        raise err
    _check_cloud_shape(path, ours)
    offset = 0.5 * (lo + hi)
    return UserObject(path, "cloud", (ours - offset).astype(np.float32), None, rot, offset, scale)


def _mesh_parts(path: Path) -> tuple:
    """The object library's parts of the file (ObjectError -> InputError naming the full path)."""
    from ragrasp.objects.mesh_folder import load_mesh_parts

    try:
        return load_mesh_parts(path)
    except ObjectError as exc:
        msg = str(exc)
        msg = msg[len(path.name):] if msg.startswith(path.name) else ": " + msg
        raise InputError(f"{path}{msg}") from None


def load_mesh(path: str | Path, units: str | None = None, up: str | None = None,
              size: float | None = None) -> UserObject:  # fmt: skip
    """A mesh in our frame (units or --size, +z up, origin at its AABB centre). Several bodies and open
    surfaces are kept as they are (the view is rendered from them); only unreadable, non-finite or
    flat meshes are refused."""
    import trimesh

    path = Path(path)
    check_object_args(path, units, up, None, size)
    check_complete(path)
    parts = _mesh_parts(path)
    v_raw = np.concatenate([p.vertices for p in parts])
    faces = np.concatenate([p.faces + off for p, off in zip(parts, np.cumsum([0] + [len(p.vertices) for p in parts]))])
    s = _principal_spread(v_raw)
    if s[2] <= FLAT_RATIO * s[0]:
        raise InputError(f"{path}: zero volume (flat: every vertex lies in one plane, thinnest spread "
                         f"{s[2] / max(s[0], 1e-300):.2e} of the largest); expected a solid object")  # fmt: skip
    raw_half = 0.5 * float(np.linalg.norm(v_raw.max(axis=0) - v_raw.min(axis=0)))
    if size is not None:
        scale = float(size) / raw_half
    else:
        err = _size_error(path, raw_half, units, "mesh")
        if err is not None:
            raise err
        scale = UNITS[units or "m"]
    rot = parse_up(up)
    v = (v_raw * scale) @ rot.T
    lo, hi = v.min(axis=0), v.max(axis=0)
    offset = 0.5 * (lo + hi)
    out = trimesh.Trimesh(v - offset, faces, process=False)
    watertight = bool(out.is_watertight)
    if watertight and out.volume < 0:
        out.invert()
    bodies = len(trimesh.graph.connected_components(out.face_adjacency, nodes=np.arange(len(out.faces)),
                                                    min_len=1))  # fmt: skip
    from ragrasp.objects.normalize import RawPart

    ours = tuple(RawPart((p.vertices * scale) @ rot.T - offset, p.faces) for p in parts)
    mesh = UserMesh(np.asarray(out.vertices, dtype=np.float64), np.asarray(out.faces, dtype=np.int64))
    return UserObject(path, "mesh", None, mesh, rot, offset, scale, ours, bodies, watertight)


def check_table(obj: UserObject, table_z: float | str | None) -> None:
    """Refuse a tabletop at or above the object's top (input frame, after --up) before any work: no hand
    pose could clear it. ("bottom" is the object's lowest point, always below its top.)"""
    if table_z is None or table_z == "bottom":
        return
    pts = obj.mesh.vertices if obj.mesh is not None else obj.points
    top = float(np.max(pts[:, 2])) + float(obj.offset[2])
    if float(table_z) >= top - 1e-6:  # at the top within a micrometre is at the top
        raise InputError(f"--table {table_z:g}: at or above the object's top (z = {top:.4f} m in the input frame, "
                         "after --up); expected a tabletop below the object")  # fmt: skip


def load_user_object(path: str | Path, units: str | None = None, up: str | None = None, camera: str | None = None,
                     size: float | None = None) -> UserObject:  # fmt: skip
    """Dispatch on the file: meshes (OBJ/STL/GLB/OFF, PLY with faces) or clouds (PCD/NPY/XYZ, PLY without)."""
    kind = check_object_args(path, units, up, camera, size)
    if kind == "mesh":
        return load_mesh(path, units, up, None if size is None else float(size))
    return load_cloud(path, units, up, camera)
