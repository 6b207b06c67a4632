"""Object library: procedural shapes, mesh folders, pybullet random_urdfs, LIBERO and Meta-World objects;
normalisation and manifest."""

from ragrasp.lazy import lazy_exports

_WHERE = {
    "ConvexPart": "asset", "ObjectAsset": "asset", "Primitive": "asset", "scene_id": "asset",
    "CoacdParams": "config", "ObjectSetConfig": "config", "ObjectSet": "library", "build_object_set": "library",
    "raw_objects": "library", "read_manifest": "manifest", "write_manifest": "manifest", "BadObject": "normalize",
    "DEFAULT_SCALES": "normalize", "RawObject": "normalize", "RawPart": "normalize", "normalize_object": "normalize",
    "ALL_KINDS": "kinds", "DEFAULT_KINDS": "kinds", "procedural_objects": "procedural",
}  # fmt: skip
__getattr__, __dir__, __all__ = lazy_exports(__name__, _WHERE)
