"""The grasp dataset store (Zarr v3 shards + Parquet manifest), its torch Dataset, and
importers / exporters for DexGraspBench, Dexonomy and BODex files. Layout: storage/README.md.

Modules, one job each:

- `schema`: array names, dtypes, fill values, schema version and the grasp-type table.
- `shard`: one shard in memory (`ShardData`, `Rejections`, `make_shard`, `with_evaluation`) and its checks.
- `zarr_io`: one shard directory <-> Zarr v3 group (`open_shard`, `read_arrays`, `read_shard_dir`,
  `write_group`; the ``complete`` marker goes last).
- `store`: the dataset-root layout: scene id -> path, listing, completeness, atomic `write_shard`,
  `GraspStore`.
- `manifest`: the Parquet manifest over all shards (counts, success rates per type).
- `fingerprint`: a content hash of the valid grasps (the training cache key's data part).
- `torch_dataset`: `GraspDataset` (torch; imported lazily).
- `importers` / `exporters` / `formats`: DexGraspBench, Dexonomy and BODex files in and out.
- `object_match`: which profile object (mesh file) and scale a peer grasp belongs to, checked before writing.
- `verdicts`: our evaluator's verdicts on stored grasps, written back the way Stage 0 shards hold them.
- `source`: a profile's ``dataset: {source: import}`` (import + per-shard validation, replacing Stage 0).
- `make_fixture`: the offline peer-format fixture of the `tiny_import` profile (meshes + DGB files).
"""

from ragrasp.dataset.exporters import export_dgb, export_shard_dgb
from ragrasp.dataset.importers import (
    ImportReport,
    RecordFormatError,
    Revalidation,
    import_bodex,
    import_dataset,
    import_dexonomy,
    import_dgb,
    revalidate,
)
from ragrasp.dataset.manifest import build_manifest, read_manifest, type_success_rates
from ragrasp.dataset.schema import SCHEMA_VERSION, TYPE_NAMES, parse_type, type_folder, type_name
from ragrasp.dataset.shard import Rejections, ShardData, make_shard, with_evaluation
from ragrasp.dataset.store import is_complete, iter_shards, list_shards, read_shard, shard_dir, write_shard
from ragrasp.dataset.zarr_io import read_shard_dir

def __getattr__(name: str):
    """`GraspDataset` is imported lazily: it pulls in torch, which store-only users do not need."""
    if name == "GraspDataset":
        from ragrasp.dataset.torch_dataset import GraspDataset

        return GraspDataset
    raise AttributeError(f"module 'ragrasp.dataset' has no attribute {name!r}")


__all__ = [
    "SCHEMA_VERSION", "TYPE_NAMES", "GraspDataset", "ImportReport", "RecordFormatError", "Rejections",
    "Revalidation", "ShardData", "build_manifest", "export_dgb", "export_shard_dgb", "import_bodex",
    "import_dataset", "import_dexonomy", "import_dgb", "is_complete", "iter_shards", "list_shards", "make_shard",
    "parse_type", "read_manifest", "read_shard", "read_shard_dir", "revalidate", "shard_dir", "type_folder",
    "type_name", "type_success_rates", "with_evaluation", "write_shard",
]  # fmt: skip
