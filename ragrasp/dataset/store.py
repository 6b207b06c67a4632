"""The grasp dataset store: one Zarr v3 group ("shard") per object x scale under a dataset root.

Layout (see storage/README.md)::

    <root>/shards/<object_id>/scaleSSS.zarr     (SSS = scale in mm, as `scene_id`)

This module owns that layout: scene id -> path (`shard_dir`), listing and completeness
(`list_shards`, `is_complete`), and the root-level read / atomic write (`read_shard`,
`write_shard`, `GraspStore`). What a shard holds is `ragrasp.dataset.shard` (`ShardData`,
`Rejections`, `make_shard`, `with_evaluation`); how it is stored is `ragrasp.dataset.zarr_io`
(`open_shard`, `read_arrays`, `read_shard_dir`); import those names from their own modules.

The root also holds the manifests (`ragrasp.dataset.manifest`) and the store's self-description
(``meta/info.json`` + the card ``README.md``, `ragrasp.dataset.describe`); `list_shards` and
`read_shard` refuse a root whose description states another format version (`ragrasp.dataset.format_version`).

Why this shape: a shard is the unit of work of Stage 0 (one Prefect task per object x scale), so
one shard = one atomic write, and a crashed or re-run task can never corrupt another scene.
Writes build the group in a hidden temporary sibling, set ``complete=True`` last and rename it
into place. A complete shard is left alone unless ``overwrite=True``; a directory without the
marker is never read as valid (StoreError naming the path) and is replaced by the next write;
hidden ``.tmp-`` leftovers of crashed writers are ignored by listing and refused by reading.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

from ragrasp.atomic import publish_dir
from ragrasp.dataset.format_version import check_format
from ragrasp.dataset.shard import SAFE_NAME, ShardData
from ragrasp.dataset.zarr_io import open_shard, read_shard_dir, write_group
from ragrasp.errors import StoreError

__all__ = [
    "SHARDS_DIR", "SUFFIX", "GraspStore", "is_complete", "iter_shards", "list_shards", "read_shard", "shard_dir",
    "write_shard",
]  # fmt: skip

SHARDS_DIR = "shards"
SUFFIX = ".zarr"


def shard_dir(root: str | os.PathLike, scene_id: str) -> Path:
    """``<root>/shards/<object_id>/scaleSSS.zarr`` for a scene id ``'<object_id>/scaleSSS'``."""
    parts = str(scene_id).split("/")
    if len(parts) != 2 or any(not SAFE_NAME.match(p) for p in parts):
        raise StoreError(f"invalid scene id {scene_id!r}: expected '<object_id>/scaleSSS' of letters, digits, "
                         "'_', '-', '.' (no empty or hidden parts)")  # fmt: skip
    return Path(root) / SHARDS_DIR / parts[0] / (parts[1] + SUFFIX)


def read_shard(root: str | os.PathLike, scene_id: str) -> ShardData:
    """Read the shard of `scene_id` ('<object_id>/scaleSSS') under the dataset root (a root whose
    ``meta/info.json`` states another format version is refused first, `ragrasp.dataset.format_version`)."""
    check_format(root)
    return read_shard_dir(shard_dir(root, scene_id))


def is_complete(root: str | os.PathLike, scene_id: str) -> bool:
    """True when a complete shard of the current schema exists (never raises for a broken one)."""
    try:
        open_shard(shard_dir(root, scene_id))
    except StoreError:
        return False
    return True


def list_shards(root: str | os.PathLike, *, include_incomplete: bool = False) -> list[str]:
    """Sorted scene ids of the shards under `root` (complete ones only unless `include_incomplete`).
    Hidden temporary directories of interrupted writes are never listed; a root of another format
    version is refused (StoreError with the conversion command)."""
    check_format(root)
    base = Path(root) / SHARDS_DIR
    out: list[str] = []
    if not base.is_dir():
        return out
    for obj in sorted(p for p in base.iterdir() if p.is_dir() and not p.name.startswith(".")):
        for shard in sorted(p for p in obj.iterdir() if p.is_dir() and p.name.endswith(SUFFIX)):
            if shard.name.startswith("."):
                continue
            sid = f"{obj.name}/{shard.name[: -len(SUFFIX)]}"
            if include_incomplete or is_complete(root, sid):
                out.append(sid)
    return out


def iter_shards(root: str | os.PathLike) -> Iterator[ShardData]:
    """Every complete shard under `root`, in scene-id order."""
    for sid in list_shards(root):
        yield read_shard(root, sid)


def write_shard(root: str | os.PathLike, data: ShardData, *, overwrite: bool = False) -> bool:
    """Store `data` atomically. Returns True if written, False if a complete shard was already there
    (then nothing on disk changes) and `overwrite` is False. An incomplete directory is replaced."""
    path = shard_dir(root, data.scene_id)
    return publish_dir(path, lambda tmp: write_group(tmp, data), overwrite=overwrite,
                       is_complete=lambda: is_complete(root, data.scene_id))  # fmt: skip


class GraspStore:
    """The grasp store under one dataset root as a `ragrasp.store_api.SceneStore` of `ShardData`
    (the functions above do the work; `MemoryStore(check_id=shard_dir)` is its in-memory twin)."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)

    def is_complete(self, scene_id: str) -> bool:
        return is_complete(self.root, scene_id)

    def list(self, *, include_incomplete: bool = False) -> list[str]:
        return list_shards(self.root, include_incomplete=include_incomplete)

    def read(self, scene_id: str) -> ShardData:
        return read_shard(self.root, scene_id)

    def write(self, scene_id: str, item: ShardData, *, overwrite: bool = False) -> bool:
        if shard_dir(self.root, scene_id) and item.scene_id != scene_id:  # an invalid id fails first
            raise StoreError(f"GraspStore.write: shard of {item.scene_id!r} given for scene {scene_id!r}")
        return write_shard(self.root, item, overwrite=overwrite)
