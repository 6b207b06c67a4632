"""Object ids of a configured object set, without loading a mesh.

Why a module of its own: ids decide what a run touches. Profile validation refuses a test object set
whose ids meet the run's (their views would share the point-cloud store and the split would be
meaningless), and two sources of one set must not name objects alike; both need the ids cheaply, at
config load, and must agree exactly with the ids `ragrasp.objects.library.raw_objects` produces.
Procedural and random_urdfs ids are pure functions of the config; mesh-folder ids need the folder
listing (``files_too``), pybullet_data meshes the file names only. The id rules of mesh files live
here too (`mesh_object_id`, `mesh_folder_ids`), not beside the mesh loader, so that reading a profile
imports no trimesh.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path, PurePosixPath

from ragrasp.errors import ConfigError
# ObjectSetConfig / ObjectSource (ragrasp.objects.config) appear in annotations only and are not imported:
# objects.config calls into this module from its validators, so an import back would be a cycle.

__all__ = ["MESH_SUFFIXES", "N_RANDOM_URDFS", "check_unique_ids", "disjointness_problem", "mesh_files", "mesh_folder_ids",
           "mesh_object_id", "object_ids", "origins", "source_ids"]  # fmt: skip

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".glb", ".gltf", ".off")  # what a mesh folder lists
N_RANDOM_URDFS = 1000  # pybullet_data/random_urdfs/000 ... 999


def mesh_object_id(rel: Path) -> str:
    """'sub/dir/mug.obj' -> 'sub__dir__mug'; '/' is reserved for scene ids."""
    stem = "__".join(rel.with_suffix("").parts)
    return re.sub(r"[^A-Za-z0-9_.-]", "_", stem)


def mesh_files(mesh_dir: str | Path, limit: int | None = None) -> list[Path]:
    """Mesh files under `mesh_dir` (recursive), sorted for determinism, at most `limit`."""
    root = Path(mesh_dir)
    if not root.is_dir():
        raise ConfigError(f"mesh_dir {str(root)!r} is not a directory")
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
    return files if limit is None else files[:limit]


def mesh_folder_ids(root: Path, files: list[Path]) -> list[str]:
    """Object ids of mesh files, unique or a ConfigError naming the two files that collide.

    'a.obj' next to 'a.stl' (one name, two formats) become 'a' and 'a_stl'. Names that differ only
    in characters an id cannot hold ('a b.obj', 'a+b.obj' -> 'a_b') are refused: one would
    silently hide the other, and a renamed file is better than an id nobody recognises.
    """
    owner: dict[str, Path] = {}
    out = []
    for path in files:
        rel = path.relative_to(root)
        oid = mesh_object_id(rel)
        if oid in owner and owner[oid].with_suffix("") == rel.with_suffix(""):
            oid = f"{oid}_{path.suffix.lower().lstrip('.')}"
        if oid in owner:
            raise ConfigError(f"mesh_dir {str(root)!r}: {str(owner[oid])!r} and {str(rel)!r} both map to object id "
                              f"{oid!r} (ids keep letters, digits, '_', '.', '-'); rename one of them")  # fmt: skip
        owner[oid] = rel
        out.append(oid)
    return out




_CATALOGUE_PREFIX = {"libero": "libero_", "metaworld": "metaworld_"}  # = ID_PREFIX of each source module


def catalogue_ids(src: ObjectSource) -> list[str]:
    """Ids (without ``id_prefix``) of a catalogue source's objects: ``names``, checked against the
    installed package's catalogue (ConfigError naming a variant or a skipped entry), or all it keeps."""
    if src.source == "libero":
        from ragrasp.objects.libero import libero_catalogue as catalogue
    else:
        from ragrasp.objects.metaworld_set import metaworld_catalogue as catalogue
    return [o.object_id for o in catalogue().select(src.names)]


def source_ids(src: ObjectSource, *, files_too: bool = True) -> list[str] | None:
    """The ids one source yields (prefix applied) in its order; None when ``files_too`` is false
    for a mesh folder (its ids need a directory listing) or a catalogue source without ``names``
    (its ids need the installed package)."""
    if src.source == "procedural":
        raw = [f"{src.kinds[i % len(src.kinds)]}_{i:03d}" for i in range(src.n_objects)]
    elif src.source == "pybullet_random_urdfs":
        n = N_RANDOM_URDFS if src.limit is None else min(src.limit, N_RANDOM_URDFS)
        raw = [f"random_urdf_{i:03d}" for i in range(n)]
    elif src.source == "pybullet_data_meshes":
        raw = [mesh_object_id(PurePosixPath(f)) for f in src.files]
    elif src.source in ("libero", "metaworld"):
        if not files_too and not src.names:
            return None
        raw = catalogue_ids(src) if files_too else [_CATALOGUE_PREFIX[src.source] + n for n in src.names]
        raw = raw if src.limit is None else raw[:src.limit]
    elif not files_too:
        return None
    else:
        files = mesh_files(src.mesh_dir, src.limit)
        raw = mesh_folder_ids(src.mesh_dir, files)
    return [src.id_prefix + i for i in raw]


def check_unique_ids(sources: Sequence[ObjectSource], *, files_too: bool = True) -> dict[str, ObjectSource]:
    """{id: its source} over ``sources``; ConfigError naming both sources when two yield one id."""
    owner: dict[str, ObjectSource] = {}
    for k, src in enumerate(sources):
        ids = source_ids(src, files_too=files_too)
        if ids is None:
            continue
        dup = [i for i in ids if i in owner]
        if dup:
            first = owner[dup[0]]
            other = f"source {list(sources).index(first) + 1} ({first.describe()})"
            raise ConfigError(f"objects: source {k + 1} ({src.describe()}) and {other} both yield object id "
                              f"{dup[0]!r} ({len(dup)} ids collide); give one of them an id_prefix")  # fmt: skip
        if len(set(ids)) != len(ids):
            raise ConfigError(f"objects: source {k + 1} ({src.describe()}) repeats object ids (e.g. a file listed twice)")
        owner.update((i, src) for i in ids)
    return owner


def object_ids(cfg: ObjectSetConfig, *, files_too: bool = True) -> list[str]:
    """Every object id of the set (all sources, ``exclude`` removed), in build order; with
    ``files_too`` false, mesh-folder sources are left out (their ids need the folder)."""
    ids = list(check_unique_ids(cfg.source_list(), files_too=files_too))
    exclude = set(cfg.exclude)
    return [i for i in ids if i not in exclude]


def origins(cfg: ObjectSetConfig) -> dict[tuple, str]:
    """{what an object is made from: its id} for the sources known without a listing.

    Why besides ids: an ``id_prefix`` renames, it does not make a new object. A test source that
    re-reads a training mesh ('test_random_urdf_000' is 'random_urdf_000') shares no id with the run
    yet is a training object; the origin -- (kind, seed, index) of a procedural shape, the index of a
    random_urdfs blob, the file of a pybullet_data mesh, the resolved file of a mesh folder, the
    catalogue name of a LIBERO / Meta-World object -- is what must be disjoint."""
    out: dict[tuple, str] = {}
    exclude = set(cfg.exclude)
    for src in cfg.source_list():
        ids = source_ids(src)
        if src.source == "procedural":
            keys = [("procedural", src.kinds[i % len(src.kinds)], src.seed, i) for i in range(src.n_objects)]
        elif src.source == "pybullet_random_urdfs":
            keys = [("pybullet_random_urdfs", i) for i in range(len(ids))]
        elif src.source == "pybullet_data_meshes":
            keys = [("pybullet_data", str(PurePosixPath(f))) for f in src.files]
        elif src.source in _CATALOGUE_PREFIX:
            keys = [(src.source, i[len(src.id_prefix):]) for i in ids]
        else:
            keys = [("file", str(Path(f).resolve())) for f in mesh_files(src.mesh_dir, src.limit)]
        out.update((k, i) for k, i in zip(keys, ids) if i not in exclude)
    return out


def disjointness_problem(run: ObjectSetConfig, test: ObjectSetConfig, *, files_too: bool = True) -> str | None:
    """Why ``test`` is not disjoint from ``run`` (shared ids, or the same source objects under other
    ids), or None. ``files_too`` false: mesh folders are left out (profile load; checked again with
    the listing before a test read)."""
    run_ids = set(object_ids(run, files_too=files_too))
    shared = [i for i in object_ids(test, files_too=files_too) if i in run_ids]
    if shared:
        return (f"test_objects: {len(shared)} object id(s) are also objects of the run ({shared[:4]}); a test set "
                "must be disjoint from everything the run touches: give its sources an id_prefix (e.g. 'test_')")
    if not files_too and any(s.source == "mesh_folder" or (s.source in _CATALOGUE_PREFIX and not s.names)
                             for s in (*run.source_list(), *test.source_list())):  # fmt: skip
        return None
    run_origin = origins(run)
    same = [(i, run_origin[k]) for k, i in origins(test).items() if k in run_origin]
    if same:
        return (f"test_objects: {len(same)} test object(s) are run objects under another id (e.g. {same[0][0]!r} "
                f"is the run's {same[0][1]!r}); a test set needs objects the run never sees")
    return None
