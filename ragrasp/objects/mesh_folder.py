"""Objects from a folder of mesh files (OBJ, STL, PLY, GLB/GLTF, OFF) and a tiny OBJ group parser.

Why a parser of our own: OBJ files such as pybullet's random_urdfs are unions of convex parts,
one `o convex_i` group each, and trimesh 5.2.4 does not split them (platform_notes §3). Reading
the groups keeps those ready-made convex parts, so no decomposition is needed.

Bad files (empty, unreadable, non-finite, flat) become `BadObject`s with a reason; they never
raise, so one broken file cannot stop a run over a thousand.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import trimesh

from ragrasp.errors import ConfigError, ObjectError
from ragrasp.objects.ids import mesh_files, mesh_folder_ids
from ragrasp.objects.normalize import BadObject, RawObject, RawPart, check_mesh

SOURCE = "mesh_folder"


def parse_obj_groups(text: str, *, split_on: tuple[str, ...] = ("o",)) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """Split OBJ text into (name, vertices, faces) per group; a group starts at each `o` line.

    Vertex indices in OBJ are global (1-based; negative = relative to the last vertex read);
    each group's faces are remapped to its own compact vertex array. Polygons are fan-
    triangulated; `f a/b/c` forms keep the vertex index only; groups without faces are dropped.
    Vertices are not checked here (NaN stays NaN, for `check_mesh` to report).
    """
    verts: list[list[float]] = []
    groups: list[tuple[str, list[list[int]]]] = [("default", [])]
    for number, line in enumerate(text.splitlines(), 1):
        if not line or line[0] == "#":
            continue
        tok = line.split()
        if not tok:
            continue
        key = tok[0]
        if key == "v":
            if len(tok) < 4:
                raise ValueError(f"line {number} {line.strip()!r}: a vertex needs 3 coordinates (file cut mid-line?)")
            verts.append([float(x) for x in tok[1:4]])
        elif key == "f":
            if len(tok) < 4:
                raise ValueError(f"line {number} {line.strip()!r}: a face needs >= 3 vertex indices (file cut mid-line?)")
            idx = []
            for t in tok[1:]:
                i = int(t.split("/", 1)[0])
                idx.append(i - 1 if i > 0 else len(verts) + i)
            groups[-1][1].extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
        elif key in split_on:
            groups.append((" ".join(tok[1:]) or f"group{len(groups)}", []))
    v_all = np.asarray(verts, dtype=np.float64).reshape(-1, 3)
    out = []
    for name, faces in groups:
        if not faces:
            continue
        f = np.asarray(faces, dtype=np.int64)
        if f.min() < 0 or f.max() >= len(v_all):
            raise ObjectError(f"OBJ group {name!r}: face index out of range (file has {len(v_all)} vertices)")
        used, inverse = np.unique(f, return_inverse=True)
        out.append((name, v_all[used], inverse.reshape(-1, 3).astype(np.int64)))
    return out


def _clean_part(vertices: np.ndarray, faces: np.ndarray, what: str) -> RawPart:
    """Validate on the raw arrays, then merge duplicate vertices (STL stores each triangle apart)."""
    check_mesh(vertices, faces, what)
    m = trimesh.Trimesh(vertices, faces, process=True)
    check_mesh(m.vertices, m.faces, what)
    return RawPart(m.vertices, m.faces)


def load_mesh_parts(path: str | Path) -> tuple[RawPart, ...]:
    """Raw parts of one file: one per OBJ `o` group when there are several, else the whole mesh.

    Raises ObjectError with the reason for anything unusable.
    """
    path = Path(path)
    what = path.name
    try:
        size = path.stat().st_size
    except OSError as e:
        raise ObjectError(f"{what}: unreadable ({e})") from e
    if size == 0:
        raise ObjectError(f"{what}: empty file")
    if path.suffix.lower() == ".obj":
        text = path.read_text(errors="replace")
        try:
            groups = parse_obj_groups(text)
        except (ValueError, IndexError) as e:
            raise ObjectError(f"{what}: unreadable OBJ ({e})") from e
        if not groups:
            raise ObjectError(f"{what}: unreadable OBJ (no face records in {size} bytes: corrupt or not an OBJ file)")
        _check_not_truncated(text, groups, what)
        if len(groups) > 1:
            return tuple(_clean_part(v, f, f"{what}[{name}]") for name, v, f in groups)
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many types for corrupt files
        raise ObjectError(f"{what}: unreadable ({type(e).__name__}: {e})") from e
    if not isinstance(mesh, trimesh.Trimesh):
        raise ObjectError(f"{what}: unreadable (no triangle mesh, got {type(mesh).__name__})")
    if len(mesh.faces) == 0:  # a non-empty file that parses to nothing is corrupt, not an "empty mesh"
        raise ObjectError(f"{what}: unreadable (no triangles parsed from {size} bytes: corrupt, truncated or not a "
                          f"{path.suffix.lower()} file)")  # fmt: skip
    return (_clean_part(np.asarray(mesh.vertices), np.asarray(mesh.faces), what),)


def _check_not_truncated(text: str, groups: list[tuple[str, np.ndarray, np.ndarray]], what: str) -> None:
    """An OBJ that ends mid-record and is not closed was cut short: refuse it rather than use a
    fraction of the object (a complete mesh without a final newline is closed and passes)."""
    last = text.rstrip("\r\n").rsplit("\n", 1)[-1].strip()
    if text.endswith("\n") or not last.startswith(("f ", "v ")):
        return
    if not all(trimesh.Trimesh(v, f, process=True).is_watertight for _, v, f in groups):
        raise ObjectError(f"{what}: unreadable OBJ (truncated: ends mid-line at {last[:40]!r} and the mesh is not "
                          "closed)")  # fmt: skip


def mesh_folder_objects(mesh_dir: str | Path, limit: int | None = None) -> Iterator[RawObject | BadObject]:
    """One RawObject (or BadObject) per mesh file; ids from relative paths, unique (see `ragrasp.objects.ids.mesh_folder_ids`)."""
    root = Path(mesh_dir)
    files = mesh_files(root, limit)
    for path, oid in zip(files, mesh_folder_ids(root, files)):
        try:
            parts = load_mesh_parts(path)
        except ObjectError as e:
            yield BadObject(object_id=oid, source=SOURCE, reason=str(e), path=str(path))
            continue
        yield RawObject(object_id=oid, source=SOURCE, parts=parts, kind="mesh", path=str(path))
