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
- `format_version`: the store's format version and the refusal of another one (with the conversion command).
- `describe` / `card`: the store's self-description ``meta/info.json`` and its dataset card ``README.md``.
- `validate` / `upgrade`: `ragrasp dataset validate` (a store vs its description) and `upgrade` / `describe`.
- `hf_export`: `ragrasp export --format hf`, Parquet + card that Hugging Face `datasets` reads.
- `fingerprint`: a content hash of the valid grasps (the training cache key's data part).
- `torch_dataset`: `GraspDataset` (torch; imported lazily).
- `importers` / `exporters` / `formats`: DexGraspBench, Dexonomy and BODex files in and out (DGB layout out).
- `object_match`: which profile object (mesh file) and scale a peer grasp belongs to, checked before writing.
- `verdicts`: our evaluator's verdicts on stored grasps, written back the way Stage 0 shards hold them.
- `source`: a profile's ``dataset: {source: import}`` (import + per-shard validation, replacing Stage 0).
"""

from ragrasp.lazy import lazy_exports

_WHERE = {
    "export_dgb": "exporters", "export_shard_dgb": "exporters", "ImportReport": "importers", "import_bodex": "importers",
    "import_dataset": "importers", "import_dexonomy": "importers", "import_dgb": "importers",
    "revalidate": "importers", "build_manifest": "manifest", "read_manifest": "manifest",
    "type_success_rates": "manifest", "SCHEMA_VERSION": "schema", "TYPE_NAMES": "schema", "parse_type": "schema",
    "type_folder": "schema", "type_name": "schema", "Rejections": "shard", "ShardData": "shard",
    "make_shard": "shard", "with_evaluation": "shard", "is_complete": "store", "iter_shards": "store",
    "list_shards": "store", "read_shard": "store", "shard_dir": "store", "write_shard": "store",
    "read_shard_dir": "zarr_io", "GraspDataset": "torch_dataset",
}  # fmt: skip
__getattr__, __dir__, __all__ = lazy_exports(__name__, _WHERE)
