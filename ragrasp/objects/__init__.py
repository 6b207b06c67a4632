"""Object library: procedural shapes, mesh folders, pybullet random_urdfs; normalisation and manifest."""

from ragrasp.objects.asset import ConvexPart, ObjectAsset, Primitive, scene_id
from ragrasp.objects.config import CoacdParams, ObjectSetConfig
from ragrasp.objects.library import ObjectSet, build_object_set, raw_objects
from ragrasp.objects.manifest import read_manifest, write_manifest
from ragrasp.objects.normalize import DEFAULT_SCALES, BadObject, RawObject, RawPart, normalize_object
from ragrasp.objects.procedural import ALL_KINDS, DEFAULT_KINDS, procedural_objects

__all__ = [
    "ALL_KINDS",
    "DEFAULT_KINDS",
    "DEFAULT_SCALES",
    "BadObject",
    "CoacdParams",
    "ConvexPart",
    "ObjectAsset",
    "ObjectSet",
    "ObjectSetConfig",
    "Primitive",
    "RawObject",
    "RawPart",
    "build_object_set",
    "normalize_object",
    "procedural_objects",
    "raw_objects",
    "read_manifest",
    "scene_id",
    "write_manifest",
]
