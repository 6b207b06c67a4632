"""`ragrasp dataset upgrade ROOT`: convert a store of an old format version to the current one.

Why: readers refuse a store whose ``meta/info.json`` states an old format (`ragrasp.dataset.format_version`)
rather than guess; this is the conversion they name. Format 1 -> 2: the shards (shard schema 1) and
manifests are unchanged, the store gains its description and card, so the conversion rebuilds the
manifests from the shards and writes ``meta/info.json`` + ``README.md``, keeping the generator a
format-1 description stated. The old description is moved to a hidden sibling first and restored if
the conversion fails, so a failed upgrade leaves the store as it was.
"""

from __future__ import annotations

import os
from pathlib import Path

from ragrasp.atomic import tmp_sibling
from ragrasp.dataset.describe import generator_info, write_description
from ragrasp.dataset.format_version import FORMAT_VERSION, INFO_FILE, UPGRADABLE, describe_command, read_info
from ragrasp.dataset.store import SHARDS_DIR, list_shards, shard_dir
from ragrasp.dataset.zarr_io import open_shard
from ragrasp.errors import StoreError

__all__ = ["describe", "upgrade_store"]


def _store_root(root: Path) -> Path:
    if not (root / SHARDS_DIR).is_dir():
        raise StoreError(f"{root}: not a dataset store (no {SHARDS_DIR}/ folder)")
    return root


_STAGE_OF_SOURCE = {"synth": "stage0", "model": "dsucc"}


def _legacy_generator(root: Path) -> dict:
    """What a format-1 store (no description) can say about its generator: the stage read off its
    shards' sources; the generating commit and config are unknown (the commit that described it is
    recorded as ``described_by_commit``, never as the generating one)."""
    sources = sorted({s for sid in list_shards(root) for s in open_shard(shard_dir(root, sid))[1].get("sources", [])})
    stages = sorted({_STAGE_OF_SOURCE.get(s, s) for s in sources})
    gen = generator_info(stages[0] if len(stages) == 1 else "mixed:" + ",".join(stages) if stages else "unknown",
                         note="format 1 store described by 'ragrasp dataset upgrade': generating commit and config unknown")  # fmt: skip
    return {**gen, "commit": None, "dirty": None, "described_by_commit": gen["commit"]}


def upgrade_store(root: str | os.PathLike) -> str:
    """Convert the store under `root` to format `FORMAT_VERSION`; a one-line summary of what was done."""
    root = _store_root(Path(root))
    info = read_info(root)
    version = 1 if info is None else info.get("format_version")
    if version == FORMAT_VERSION:
        return (f"{root}: already format {FORMAT_VERSION}; nothing to do (re-describe changed files with "
                f"'{describe_command(root)}')")  # fmt: skip
    if version not in UPGRADABLE:
        raise StoreError(f"{root / INFO_FILE}: format_version={version!r} cannot be converted (this ragrasp converts "
                         f"{', '.join(map(str, UPGRADABLE))} to {FORMAT_VERSION})")  # fmt: skip
    generator = (info or {}).get("generator") or _legacy_generator(root)
    path = root / INFO_FILE
    backup = tmp_sibling(path, "v1") if info is not None else None
    if backup is not None:
        os.rename(path, backup)  # readers must not refuse the store while it is being converted
    try:
        new = write_description(root, generator)
    except BaseException:
        if backup is not None:
            os.replace(backup, path)
        raise
    if backup is not None:
        backup.unlink()
    c = new["counts"]
    return (f"{root}: format {version} -> {FORMAT_VERSION}: {c['n_grasps']} grasps in {c['n_scenes']} scenes described, "
            f"{len(new['files'])} files hashed -> {path}")  # fmt: skip


def describe(root: str | os.PathLike) -> str:
    """Re-describe a current-format store whose files changed (keeps its generator); a summary line."""
    root = _store_root(Path(root))
    info = read_info(root)
    if info is None or info.get("format_version") != FORMAT_VERSION:
        version = 1 if info is None else info.get("format_version")
        raise StoreError(f"{root / INFO_FILE}: format {version!r}, not {FORMAT_VERSION}: convert it with "
                         f"'ragrasp dataset upgrade {root}'")  # fmt: skip
    new = write_description(root)
    return f"{root}: described ({new['counts']['n_grasps']} grasps, {len(new['files'])} files) -> {root / INFO_FILE}"
