"""Object ids of a configured object set, without loading a mesh.

Why a module of its own: ids decide what a run touches. Profile validation refuses a test object set
whose ids meet the run's (their views would share the point-cloud store and the split would be
meaningless), and two sources of one set must not name objects alike; both need the ids cheaply, at
config load, and must agree exactly with the ids `ragrasp.objects.library.raw_objects` produces.
Procedural and random_urdfs ids are pure functions of the config; mesh-folder ids need the folder
listing (``files_too``), pybullet_data meshes the file names only.
"""

from __future__ import annotations

from collections.abc import Sequence

from ragrasp.errors import ConfigError
# ObjectSetConfig / ObjectSource (ragrasp.objects.config) appear in annotations only and are not imported:
# objects.config calls into this module from its validators, so an import back would be a cycle.

__all__ = ["check_unique_ids", "object_ids", "origins", "source_ids", "disjointness_problem"]


def source_ids(src: ObjectSource, *, files_too: bool = True) -> list[str] | None:
    """The ids one source yields (prefix applied) in its order; None for a mesh folder when
    ``files_too`` is false (its ids need a directory listing)."""
    from ragrasp.objects.mesh_folder import _object_id, mesh_files, object_ids as folder_ids
    from ragrasp.objects.pybullet_set import N_RANDOM_URDFS
    from pathlib import PurePosixPath

    if src.source == "procedural":
        raw = [f"{src.kinds[i % len(src.kinds)]}_{i:03d}" for i in range(src.n_objects)]
    elif src.source == "pybullet_random_urdfs":
        n = N_RANDOM_URDFS if src.limit is None else min(src.limit, N_RANDOM_URDFS)
        raw = [f"random_urdf_{i:03d}" for i in range(n)]
    elif src.source == "pybullet_data_meshes":
        raw = [_object_id(PurePosixPath(f)) for f in src.files]
    elif not files_too:
        return None
    else:
        files = mesh_files(src.mesh_dir, src.limit)
        raw = folder_ids(src.mesh_dir, files)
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
    random_urdfs blob, the file of a pybullet_data mesh, the resolved file of a mesh folder -- is what
    must be disjoint."""
    from pathlib import Path, PurePosixPath

    from ragrasp.objects.mesh_folder import mesh_files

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
    if not files_too and any(s.source == "mesh_folder" for s in (*run.source_list(), *test.source_list())):
        return None
    run_origin = origins(run)
    same = [(i, run_origin[k]) for k, i in origins(test).items() if k in run_origin]
    if same:
        return (f"test_objects: {len(same)} test object(s) are run objects under another id (e.g. {same[0][0]!r} "
                f"is the run's {same[0][1]!r}); a test set needs objects the run never sees")
    return None
