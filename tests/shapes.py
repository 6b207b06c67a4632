"""Small exact ObjectAssets for tests (independent of the procedural library)."""

from __future__ import annotations

import numpy as np
import trimesh

from ragrasp.objects.asset import ConvexPart, ObjectAsset, Primitive


def box_asset(half=(0.025, 0.025, 0.025), object_id: str = "cube") -> ObjectAsset:
    mesh = trimesh.creation.box(extents=2 * np.asarray(half))
    part = ConvexPart(mesh.vertices, mesh.faces, Primitive("box", tuple(half)))
    return ObjectAsset(object_id, "test", float(np.linalg.norm(half)), (part,))


def cylinder_asset(radius=0.025, half_length=0.05, object_id: str = "cylinder") -> ObjectAsset:
    mesh = trimesh.creation.cylinder(radius=radius, height=2 * half_length, sections=48)
    part = ConvexPart(mesh.vertices, mesh.faces, Primitive("cylinder", (radius, half_length)))
    return ObjectAsset(object_id, "test", float(np.hypot(np.hypot(radius, radius), half_length)), (part,))
