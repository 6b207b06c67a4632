"""Adding an `ObjectAsset` to a MuJoCo spec: one body, one geom per convex part.

Shared by the grasp scene, the renderer and the depth-rendering point-cloud backend, so every
consumer sees the object with exactly the same geometry and mass.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ragrasp.objects.asset import ObjectAsset

_GEOM_TYPES = {
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
}

OBJECT_BODY = "object"


def add_object_body(
    spec: mujoco.MjSpec,
    asset: ObjectAsset,
    *,
    free: bool = True,
    name: str = OBJECT_BODY,
    rgba: tuple[float, float, float, float] = (0.85, 0.55, 0.25, 1.0),
    massless_view: bool = False,
) -> mujoco.MjsBody:
    """Append `asset` as a body of the worldbody and return it.

    Each part becomes one geom: the analytic primitive when the part has one, else a mesh geom
    (MuJoCo collides with its convex hull, which is the part itself). Density is set so that the
    total mass equals `asset.mass` (the protocol fixes 0.1 kg through density). ``massless_view`` (a
    model only rendered or ray-cast, never stepped) keeps MuJoCo's default density: the asset's
    volume, and with it trimesh's import, is then not needed (`ragrasp grasp`'s start-up).
    Geom names are '<name>_part<i>'; meshes '<name>_mesh<i>'.
    """
    body = spec.worldbody.add_body(name=name)
    if free:
        body.add_freejoint(name=f"{name}_free")
    density = 1000.0 if massless_view else asset.density
    for i, part in enumerate(asset.parts):
        geom = body.add_geom(name=f"{name}_part{i}", rgba=list(rgba), density=density)
        prim = part.primitive
        if prim is not None:
            geom.type = _GEOM_TYPES[prim.kind]
            size = np.zeros(3)
            size[: len(prim.size)] = prim.size
            geom.size = size
            geom.pos = list(prim.pos)
            geom.quat = list(prim.quat)
        else:
            mesh_name = f"{name}_mesh{i}"
            mesh = spec.add_mesh(name=mesh_name)
            mesh.uservert = np.asarray(part.vertices, dtype=np.float64).ravel().tolist()
            mesh.userface = np.asarray(part.faces, dtype=np.int32).ravel().tolist()
            geom.type = mujoco.mjtGeom.mjGEOM_MESH
            geom.meshname = mesh_name
    return body
