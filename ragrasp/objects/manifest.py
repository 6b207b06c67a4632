"""The object manifest: one Parquet row per object x scale, bad objects included with a reason.

Why Parquet via pyarrow alone: the manifest is the index other stages, notebooks and reports
read without importing ragrasp; a fixed schema makes it comparable across runs.

``twin_group`` (version 2): objects with one value are one shape in different guises (LIBERO's colour
variants at another scale, products of one packaging; see `ragrasp.objects.catalogue`), so a split
keeps a group on one side. An object with no known twin is its own group (its id); a catalogue
source's group names carry no ``id_prefix``, so a test set's object meets its training twin. Writes are
atomic (temp file + os.replace) so a crash never leaves a half-written manifest behind.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ragrasp.errors import StoreError
from ragrasp.objects.asset import ObjectAsset, scene_id
from ragrasp.objects.normalize import BadObject

MANIFEST_VERSION = "2"  # 2: the twin_group column
STATUS_BAD = "bad"

MANIFEST_SCHEMA = pa.schema(
    [
        ("object_id", pa.string()),
        ("scene_id", pa.string()),
        ("source", pa.string()),
        ("kind", pa.string()),
        ("scale", pa.float64()),
        ("extent_x", pa.float64()),
        ("extent_y", pa.float64()),
        ("extent_z", pa.float64()),
        ("volume", pa.float64()),
        ("n_parts", pa.int32()),
        ("status", pa.string()),
        ("reason", pa.string()),
        ("path", pa.string()),
        ("seed", pa.int64()),
        ("twin_group", pa.string()),
    ],
    metadata={"ragrasp.manifest_version": MANIFEST_VERSION},
)


def asset_row(asset: ObjectAsset) -> dict:
    ext = asset.extents
    return {
        "object_id": asset.object_id,
        "scene_id": asset.scene_id,
        "source": asset.source,
        "kind": str(asset.meta.get("kind", "")),
        "scale": float(asset.scale),
        "extent_x": float(ext[0]),
        "extent_y": float(ext[1]),
        "extent_z": float(ext[2]),
        "volume": asset.volume,
        "n_parts": len(asset.parts),
        "status": str(asset.meta.get("status", "ok")),
        "reason": str(asset.meta.get("reason", "")),
        "path": str(asset.meta.get("path", "") or ""),
        "seed": asset.meta.get("seed"),
        "twin_group": str(asset.meta.get("twin_group") or asset.object_id),
    }


def bad_row(bad: BadObject, scale: float) -> dict:
    return {
        "object_id": bad.object_id,
        "scene_id": scene_id(bad.object_id, scale),
        "source": bad.source,
        "kind": bad.kind,
        "scale": float(scale),
        "extent_x": np.nan,
        "extent_y": np.nan,
        "extent_z": np.nan,
        "volume": np.nan,
        "n_parts": 0,
        "status": STATUS_BAD,
        "reason": bad.reason,
        "path": bad.path,
        "seed": bad.seed,
        "twin_group": bad.object_id,
    }


def manifest_table(rows: list[dict]) -> pa.Table:
    return pa.Table.from_pylist(rows, schema=MANIFEST_SCHEMA)


def write_manifest(table: pa.Table, path: str | Path) -> Path:
    """Write atomically: Parquet to a temp file in the target directory, then os.replace."""
    from ragrasp.atomic import write_parquet  # one atomic writer (file modes from the umask)

    return write_parquet(table, path)


def read_manifest(path: str | Path) -> pa.Table:
    """Read a manifest; StoreError if missing columns or of an unknown version."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowInvalid) as e:
        raise StoreError(f"manifest {str(path)!r} could not be read: {e}") from e
    meta = table.schema.metadata or {}
    ver = meta.get(b"ragrasp.manifest_version", b"").decode()
    if ver != MANIFEST_VERSION:
        raise StoreError(f"manifest {str(path)!r} has version {ver!r}, expected {MANIFEST_VERSION!r}")
    missing = [n for n in MANIFEST_SCHEMA.names if n not in table.column_names]
    if missing:
        raise StoreError(f"manifest {str(path)!r} lacks columns {missing}")
    return table
