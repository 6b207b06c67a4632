"""`ragrasp dataset validate ROOT`: check a store against its own description, one reason on a mismatch.

Why: a description that nobody checks drifts (a shard rewritten after the stage described the store,
a file copied half, a hand-edited array). `validate_store` re-derives what ``meta/info.json`` states
and raises `StoreError` with the first difference, in this order: the format version (refused with
the conversion command), every listed data file present with its sha256 and size and no unlisted
one, the counts (the manifest rebuilt in memory from the shards), then each shard's arrays against
the described dtypes and per-row shapes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ragrasp.dataset.describe import data_files, describe_store, feature_dtype
from ragrasp.dataset.format_version import INFO_FILE, check_format, describe_command, read_info, upgrade_command
from ragrasp.dataset.manifest import build_manifest
from ragrasp.dataset.store import SHARDS_DIR, list_shards, shard_dir
from ragrasp.dataset.zarr_io import REJECTED_GROUP, open_shard
from ragrasp.errors import StoreError

__all__ = ["StoreCheck", "validate_store"]


@dataclass(frozen=True)
class StoreCheck:
    root: Path
    n_files: int
    n_shards: int
    n_grasps: int

    def line(self) -> str:
        return (f"{self.root}: valid (format {read_info(self.root)['format_version']}; {self.n_files} files match "
                f"their sha256, {self.n_shards} shards, {self.n_grasps} grasps match the counts, dtypes and shapes)")


def _check_files(root: Path, stated: dict) -> None:
    actual = data_files(root)
    for rel, want in stated.items():
        got = actual.get(rel)
        if got is None:
            raise StoreError(f"{root / rel}: listed in {INFO_FILE} but missing")
        if got != want:
            raise StoreError(f"{root / rel}: sha256/size differ from {INFO_FILE} (stated {want['sha256'][:12]}, "
                             f"{want['bytes']} B; found {got['sha256'][:12]}, {got['bytes']} B); changed after the store was "
                             f"described (re-describe with '{describe_command(root)}') or damaged")  # fmt: skip
    extra = sorted(set(actual) - set(stated))
    if extra:
        raise StoreError(f"{root / extra[0]}: data file not listed in {INFO_FILE} ({len(extra)} unlisted); written after "
                         f"the store was described? Re-describe it with '{describe_command(root)}'")  # fmt: skip


def _check_counts(root: Path, stated: dict, derived: dict) -> None:
    for key, value in derived.items():
        if key != "per_object_type" and stated.get(key) != value:
            what = f"counts.{key}" if not isinstance(value, dict) else f"counts.{key} (per grasp type)"
            raise StoreError(f"{root / INFO_FILE}: {what} = {stated.get(key)!r} but the shards hold {value!r}")
    if stated.get("per_object_type") != derived["per_object_type"]:
        bad = next((d for d in derived["per_object_type"] if d not in stated.get("per_object_type", [])), None)
        raise StoreError(f"{root / INFO_FILE}: counts.per_object_type differs from the shards"
                         + (f" (e.g. {bad['object_id']} type {bad['type_id']}: {bad['n_grasps']} grasps)" if bad else ""))


def _check_arrays(root: Path, sid: str, features: dict) -> None:
    path = shard_dir(root, sid)
    group, attrs = open_shard(path)
    n = {"": int(attrs["n_grasps"]), REJECTED_GROUP: int(attrs["n_rejected"])}
    for name, f in features.items():
        sub, _, key = name.rpartition("/")
        try:
            arr = (group[sub] if sub else group)[key]
        except KeyError:
            raise StoreError(f"{path}: no array '{name}' (described in {INFO_FILE})") from None
        dtype = feature_dtype(np.asarray(arr[:0]).dtype if arr.shape[0] == 0 else np.asarray(arr[:1]).dtype)
        shape = (n[sub], *f["shape"])
        if dtype != f["dtype"] or tuple(arr.shape) != shape:
            raise StoreError(f"{path}: array '{name}' is {dtype} {tuple(arr.shape)}, described as {f['dtype']} {shape}")


def validate_store(root: str | os.PathLike) -> StoreCheck:
    """Check the store under `root` against its ``meta/info.json``; StoreError with the first mismatch."""
    root = Path(root)
    if not (root / SHARDS_DIR).is_dir():
        raise StoreError(f"{root}: not a dataset store (no {SHARDS_DIR}/ folder)")
    info = read_info(root)
    if info is None:
        raise StoreError(f"{root / INFO_FILE}: missing: the store is undescribed (format 1, or still being written); "
                         f"describe it with '{upgrade_command(root)}'")  # fmt: skip
    check_format(root)
    for key in ("files", "counts", "features"):
        if not isinstance(info.get(key), dict):
            raise StoreError(f"{root / INFO_FILE}: field '{key}' missing or not an object")
    _check_files(root, info["files"])
    derived = describe_store(root, info.get("generator", {}), manifest=build_manifest(root, write=False))
    _check_counts(root, info["counts"], derived["counts"])
    if info["features"] != derived["features"]:
        name = next(k for k in {*info["features"], *derived["features"]}
                    if info["features"].get(k) != derived["features"].get(k))  # fmt: skip
        raise StoreError(f"{root / INFO_FILE}: feature '{name}' is described as {info['features'].get(name)!r}; this "
                         f"ragrasp's format {info['format_version']} says {derived['features'].get(name)!r}")  # fmt: skip
    sids = list_shards(root)
    for sid in sids:
        _check_arrays(root, sid, info["features"])
    return StoreCheck(root, len(info["files"]), len(sids), int(info["counts"]["n_grasps"]))
