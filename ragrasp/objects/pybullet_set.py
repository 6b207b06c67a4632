"""The 1000 pybullet_data random_urdfs blobs, when the optional pybullet wheel is installed.

Why: they are the only large, licence-clean, offline object set on PyPI, and each file is
already a union of convex parts (`o convex_i` groups), so they need no decomposition
(platform_notes §3). The URDFs all scale the mesh by 0.015; 168.obj has all-NaN vertices and is
reported as bad by the generic checks.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Iterator
from pathlib import Path

from ragrasp.errors import AssetNotFoundError, ObjectError
from ragrasp.objects.ids import N_RANDOM_URDFS, mesh_object_id
from ragrasp.objects.mesh_folder import parse_obj_groups
from ragrasp.objects.normalize import BadObject, RawObject, RawPart, check_mesh

SOURCE = "pybullet_random_urdfs"
URDF_SCALE = 0.015  # <mesh scale="0.015 0.015 0.015"> in every random_urdfs/NNN/NNN.urdf
KIND = "random_urdf"


def pybullet_available() -> bool:
    return importlib.util.find_spec("pybullet_data") is not None


def pybullet_data_dir(source: str = SOURCE) -> Path:
    """The installed pybullet_data package folder, or AssetNotFoundError with the install hint."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or not spec.submodule_search_locations:
        raise AssetNotFoundError(f"source {source!r} needs the optional pybullet package: pip install pybullet==3.2.7")
    return Path(next(iter(spec.submodule_search_locations)))


def random_urdfs_dir() -> Path:
    """pybullet_data/random_urdfs, or AssetNotFoundError with the install hint."""
    d = pybullet_data_dir() / "random_urdfs"
    if not d.is_dir():
        raise AssetNotFoundError(f"pybullet is installed but {d} is missing")
    return d


def load_random_urdf(obj_path: str | Path) -> tuple[RawPart, ...]:
    """Convex parts of one NNN.obj, in metres (URDF scale applied). ObjectError if unusable."""
    obj_path = Path(obj_path)
    try:
        groups = parse_obj_groups(obj_path.read_text())
    except (OSError, ValueError, IndexError) as e:
        raise ObjectError(f"{obj_path.name}: unreadable ({e})") from e
    if not groups:
        raise ObjectError(f"{obj_path.name}: empty mesh (no faces)")
    parts = []
    for name, v, f in groups:
        check_mesh(v, f, f"{obj_path.name}[{name}]")
        parts.append(RawPart(v * URDF_SCALE, f))
    return tuple(parts)


def random_urdf_objects(limit: int | None = None, root: str | Path | None = None) -> Iterator[RawObject | BadObject]:
    """'random_urdf_NNN' objects in index order (first `limit`); bad ones as BadObject."""
    root = Path(root) if root is not None else random_urdfs_dir()
    n = N_RANDOM_URDFS if limit is None else min(limit, N_RANDOM_URDFS)
    for i in range(n):
        oid = f"random_urdf_{i:03d}"
        path = root / f"{i:03d}" / f"{i:03d}.obj"
        if not path.exists():
            yield BadObject(oid, SOURCE, f"{path.name}: missing file", KIND, str(path))
            continue
        try:
            parts = load_random_urdf(path)
        except ObjectError as e:
            yield BadObject(oid, SOURCE, str(e), KIND, str(path))
            continue
        yield RawObject(
            object_id=oid, source=SOURCE, parts=parts, kind=KIND, path=str(path), meta={"urdf_scale": URDF_SCALE}
        )


DATA_MESHES = "pybullet_data_meshes"


def pybullet_data_meshes(files: tuple[str, ...] | list[str], root: str | Path | None = None) -> Iterator[RawObject | BadObject]:
    """Named mesh files of pybullet_data (e.g. the household meshes 'bunny.obj', 'duck_vhacd.obj',
    'objects/mug_col.obj', 'teddy2_VHACD_CHs.obj'), ids as a mesh folder names them ('objects__mug_col').

    Why named files and not a folder: pybullet_data's top level mixes meshes with robots, planes and
    terrain, so a profile picks the graspable ones by name. Units vary per file; normalisation
    rescales every object to the profile's scales anyway."""
    from ragrasp.objects.mesh_folder import load_mesh_parts

    root = Path(root) if root is not None else pybullet_data_dir(DATA_MESHES)
    for name in files:
        rel = Path(name)
        path = root / rel
        oid = mesh_object_id(rel)
        if rel.is_absolute() or ".." in rel.parts:
            yield BadObject(oid, DATA_MESHES, f"{name}: not a path inside pybullet_data", "mesh", str(path))
            continue
        try:
            parts = load_mesh_parts(path)
        except ObjectError as e:
            yield BadObject(oid, DATA_MESHES, str(e), "mesh", str(path))
            continue
        yield RawObject(object_id=oid, source=DATA_MESHES, parts=parts, kind="mesh", path=str(path))
