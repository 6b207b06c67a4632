"""`ragrasp export --format hf`: a store as Parquet files + card that `datasets` reads with no ragrasp code.

Layout of the output folder::

    OUT/data/grasps-00000.parquet      one row per stored grasp (all shards, scene-id order)
    OUT/data/rejected-00000.parquet    one row per rejected attempt (stage, reason); absent when there is none
    OUT/meta/info.json                 the export's description (columns, frames, counts, sha256 per file,
                                       the source store's generator)
    OUT/README.md                      the card; its front matter's ``configs`` name the two Parquet sets

``datasets.load_dataset("parquet", data_files="OUT/data/grasps-*.parquet")`` (or the hub reading the
card) gives the rows; poses are fixed-size lists of 29 float64 in the store's layout and frame
(object frame, metres, wxyz quaternion, 22 joints in radians, names in ``meta/info.json``).

Why Parquet and not the Zarr shards: every dataframe and hub tool reads Parquet; the shards need
ragrasp's reader. The whole folder is built in a hidden sibling and renamed into place, and an
existing ``OUT`` is only replaced when it is an earlier HF export (never the store, never a folder of
anything else).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ragrasp.atomic import publish_dir, write_text
from ragrasp.dataset.card import render_card
from ragrasp.dataset.describe import CONVENTIONS, POSE_NAMES, count_summary, features, generator_info, sha256_file
from ragrasp.dataset.format_version import FORMAT_VERSION, INFO_FILE, read_info
from ragrasp.dataset.manifest import build_manifest
from ragrasp.dataset.schema import METRIC_FIELDS, POSE_FIELDS, REJECTED_FIELDS, type_name
from ragrasp.dataset.shard import ShardData
from ragrasp.dataset.store import SHARDS_DIR, list_shards, read_shard
from ragrasp.errors import StoreError
from ragrasp.hand.constants import POSE_DIM

__all__ = ["EXPORT_KIND", "export_hf", "grasp_table", "rejected_table"]

EXPORT_KIND = "hf-export"
GRASPS_FILE = "data/grasps-00000.parquet"
REJECTED_FILE = "data/rejected-00000.parquet"
_POSE_TYPE = pa.list_(pa.float64(), POSE_DIM)


def grasp_table(shards: list[ShardData], *, only_valid: bool = False) -> pa.Table:
    """One row per grasp: scene, object, scale, type, provenance, verdicts, metrics, the three poses."""
    cols: dict[str, list] = {k: [] for k in ("scene_id", "object_id", "scale", "type_id", "type_name", "record_id",
                                             "source", "evaluated", "success", "source_success", "valid", "fail_stage",
                                             *METRIC_FIELDS, *POSE_FIELDS)}  # fmt: skip
    for s in shards:
        idx = np.flatnonzero(s.valid_mask()) if only_valid else np.arange(len(s))
        valid = s.valid_mask()
        cols["scene_id"] += [s.scene_id] * len(idx)
        cols["object_id"] += [s.object_id] * len(idx)
        cols["scale"] += [s.scale] * len(idx)
        cols["type_id"] += s.type_id[idx].tolist()
        cols["type_name"] += [type_name(t) for t in s.type_id[idx].tolist()]
        for key in ("record_id", "source", "evaluated", "success", "source_success", "fail_stage"):
            cols[key] += getattr(s, key)[idx].tolist()
        cols["valid"] += valid[idx].tolist()
        for key in METRIC_FIELDS:
            cols[key] += s.metrics[key][idx].tolist()
        for key in POSE_FIELDS:
            cols[key] += getattr(s, key)[idx].tolist()
    types = {"scale": pa.float64(), "type_id": pa.int16(), "source_success": pa.int8(),
             **{k: pa.from_numpy_dtype(d) for k, (d, _) in METRIC_FIELDS.items()},
             **dict.fromkeys(POSE_FIELDS, _POSE_TYPE)}  # fmt: skip
    bools = ("evaluated", "success", "valid")
    return pa.table({k: pa.array(v, type=types.get(k, pa.bool_() if k in bools else pa.string())) for k, v in cols.items()})


def rejected_table(shards: list[ShardData]) -> pa.Table:
    """One row per rejected attempt, with its scene."""
    parts = []
    for s in shards:
        t = s.rejected.to_table().cast(pa.schema([(k, pa.int16() if k == "type_id" else pa.string())
                                                  for k in REJECTED_FIELDS]))  # fmt: skip
        parts.append(t.add_column(0, "scene_id", pa.array([s.scene_id] * len(s.rejected), pa.string())))
    if not parts:
        return pa.table({"scene_id": pa.array([], pa.string())})
    return pa.concat_tables(parts)


def _columns(table: pa.Table) -> dict[str, dict]:
    """The export's column descriptions: the store's features where a column is one, with the Arrow type."""
    store = features()
    extra = {"scene_id": "'<object_id>/scaleSSS' (scale in millimetres)", "object_id": "the object's id",
             "scale": "the object's AABB half-diagonal, metres", "type_name": "the grasp type's name",
             "valid": "training data: our evaluator's success where evaluated, else source_success == 1"}  # fmt: skip
    out = {}
    for field in table.schema:
        desc = dict(store.get(field.name) or {"description": extra.get(field.name, "")})
        desc["arrow_type"] = str(field.type)
        out[field.name] = desc
    return out


def _refuse_target(root: Path, out: Path) -> None:
    if out.resolve() == root.resolve() or root.resolve() in out.resolve().parents:
        raise StoreError(f"{out}: the export folder must not be the store or inside it ({root}); nothing written")
    if out.exists():
        info = read_info(out) if out.is_dir() else None
        empty = out.is_dir() and not any(out.iterdir())
        if not empty and (info is None or info.get("kind") != EXPORT_KIND):
            raise StoreError(f"{out}: exists and is not an earlier 'ragrasp export --format hf' folder (no {INFO_FILE} "
                             "of kind 'hf-export'); choose a new folder; nothing written")  # fmt: skip


def export_hf(root: str | os.PathLike, out: str | os.PathLike, *, only_valid: bool = False) -> dict:
    """Write the HF folder of the store under `root` to `out` (atomically); returns its description."""
    root, out = Path(root), Path(out)
    if not (root / SHARDS_DIR).is_dir():
        raise StoreError(f"{root}: no dataset store to export (no {SHARDS_DIR}/ folder)")
    _refuse_target(root, out)
    shards = [read_shard(root, sid) for sid in list_shards(root)]
    if not shards:
        raise StoreError(f"{root}: no complete grasp shard under {root / SHARDS_DIR} to export")
    grasps, rejected = grasp_table(shards, only_valid=only_valid), rejected_table(shards)
    if grasps.num_rows == 0:  # an empty Parquet file is no dataset (and `datasets` cannot read one)
        raise StoreError(f"{root}: no {'valid ' if only_valid else ''}grasp to export (" + (
            "none passed our evaluator or carries a source success flag" if only_valid else
            "the shards hold rejected attempts only") + "); nothing written")  # fmt: skip
    store_info = read_info(root) or {}
    counts = count_summary(build_manifest(root, write=False))
    counts["n_rows"] = grasps.num_rows
    source = {"root": str(root), "format_version": store_info.get("format_version"),
              "info_sha256": sha256_file(root / INFO_FILE) if store_info else None,
              "generating_commit": (store_info.get("generator") or {}).get("commit")}  # fmt: skip
    generator = {**(store_info.get("generator") or generator_info("unknown")), "exported_by": generator_info(EXPORT_KIND)}
    info: dict = {}

    def build(tmp: Path) -> None:
        tmp.mkdir(parents=True)
        (tmp / "data").mkdir()
        pq.write_table(grasps, tmp / GRASPS_FILE)
        if rejected.num_rows:  # no file for no rows: `datasets` refuses an empty Parquet file
            pq.write_table(rejected, tmp / REJECTED_FILE)
        files = _hashes(tmp)
        info.update({
            "codebase": "ragrasp", "kind": EXPORT_KIND, "format_version": FORMAT_VERSION, "only_valid": only_valid,
            "conventions": CONVENTIONS, "pose_names": list(POSE_NAMES), "features": _columns(grasps),
            "rejected_features": _columns(rejected), "counts": counts, "files": files, "generator": generator,
            "source_store": source,
        })  # fmt: skip
        write_text(json.dumps(info, indent=1, allow_nan=False) + "\n", tmp / INFO_FILE)
        configs = [{"config_name": "default", "data_files": [{"split": "train", "path": "data/grasps-*.parquet"}]}]
        if rejected.num_rows:
            configs.append({"config_name": "rejected",
                            "data_files": [{"split": "train", "path": "data/rejected-*.parquet"}]})
        usage = ["```python", "from datasets import load_dataset", "",
                 'grasps = load_dataset("parquet", data_files="data/grasps-*.parquet", split="train")',
                 'rejected = load_dataset("parquet", data_files="data/rejected-*.parquet", split="train")', "```", "",
                 "Each row's `pregrasp` / `grasp` / `squeeze` is a list of 29 float64 in the order of `pose_names` "
                 "in `meta/info.json`; `valid` marks training data. The sha256 of each Parquet file is in "
                 "`meta/info.json` (`files`), the source store's in `source_store`."]  # fmt: skip
        write_text(render_card(info, configs=configs,
                               title="ragrasp grasp dataset (Parquet export)", usage=usage), tmp / "README.md")

    publish_dir(out, build, overwrite=True, is_complete=lambda: False)
    return info


def _hashes(folder: Path) -> dict[str, dict]:
    """sha256 and size of the export's Parquet files (relative paths)."""
    return {p.relative_to(folder).as_posix(): {"sha256": sha256_file(p), "bytes": p.stat().st_size}
            for p in sorted((folder / "data").glob("*.parquet"))}  # fmt: skip
