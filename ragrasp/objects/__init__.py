"""Object library: procedural shapes, mesh folders, pybullet random_urdfs; normalisation and manifest."""

from ragrasp.objects.asset import ConvexPart, ObjectAsset, Primitive, scene_id

__all__ = ["ConvexPart", "ObjectAsset", "Primitive", "scene_id"]
