"""A grasp as triangle meshes: every visual geom of the hand at the grasp pose plus the object, each a
mesh in its own frame and a 4x4 world transform; written as glTF binary (``.glb``) or handed to the
browser viewer (`ragrasp.viewer.assets`).

Why MuJoCo's compiled model and forward kinematics rather than our own chain: they are exactly what
the evaluator simulates and what `ragrasp.sim.render` pictures (same visual group, same mesh
placement), so a ``.glb`` shows the hand where the verdict saw it. The meshes are shared: one
compiled scene yields the parts of many poses (`GraspMeshes`), and a part's ``key`` names its
geometry, so a viewer holding several grasps of one hand stores each finger mesh once.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Iterable  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ragrasp.objects.asset import ObjectAsset  # noqa: E402
from ragrasp.sim.object_spec import OBJECT_BODY  # noqa: E402
from ragrasp.sim.protocol import EvalProtocol  # noqa: E402
from ragrasp.sim.scene import GraspScene, build_scene_spec  # noqa: E402

__all__ = ["GraspMeshes", "ScenePart", "grasp_parts", "grasp_scene", "save_grasp_glb"]

#: MuJoCo geom groups the pictures show (`ragrasp.sim.render`): visual meshes and the object; group 4
#: is the collision hull set.
VISUAL_GROUPS = (0, 1, 2)
HAND_COLOR = (0.62, 0.64, 0.68, 1.0)
OBJECT_COLOR = (0.85, 0.55, 0.25, 1.0)  # the object geom's colour in the MuJoCo scene
#: glTF's +y is up, ours +z: the ``grasp`` node (the object frame) is turned so that tools show the
#: object standing; its children keep the object-frame coordinates every grasp file uses.
Z_UP_TO_Y_UP = np.array([[1.0, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]])


@dataclass(frozen=True)
class ScenePart:
    """One mesh of a grasp scene: ``vertices`` / ``faces`` in the part's own frame, placed by ``transform``."""

    name: str  # node name: "hand/<geom name>" or "object/<object id>"
    group: str  # "hand" or "object"
    key: str  # geometry identity, shared by every pose of the same hand or object
    vertices: np.ndarray  # (V, 3) float32, metres
    faces: np.ndarray  # (F, 3) int32
    transform: np.ndarray  # (4, 4) float64, part frame -> object frame (world of the grasp scene)
    rgba: tuple[float, float, float, float]


def _primitive(gtype: int, size: np.ndarray):
    """A trimesh of a MuJoCo primitive geom in the geom frame (MuJoCo's size conventions)."""
    import trimesh

    g = mujoco.mjtGeom
    if gtype == g.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size[:3])
    if gtype == g.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=size[0])
    if gtype == g.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.apply_scale(size[:3])
        return m
    if gtype == g.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[16, 16])
    if gtype == g.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    return None  # planes, height fields: not part of a hand


class GraspMeshes:
    """One compiled scene of the hand around ``asset``; `parts(pose)` gives the meshes of any pose.

    The hand's geometry is read from the model once; only the transforms change with the pose."""

    def __init__(self, asset: ObjectAsset):
        spec = build_scene_spec(asset, EvalProtocol(), massless_view=True)
        self.scene = GraspScene.from_spec(asset, EvalProtocol(), spec)
        self.asset = asset
        m = self.scene.model
        obj = m.body(OBJECT_BODY).id
        self._hand: list[tuple[int, str, str, np.ndarray, np.ndarray, tuple]] = []
        for gid in range(m.ngeom):
            if int(m.geom_group[gid]) not in VISUAL_GROUPS or int(m.geom_bodyid[gid]) == obj:
                continue
            gtype = int(m.geom_type[gid])
            if gtype == mujoco.mjtGeom.mjGEOM_MESH:
                mid = int(m.geom_dataid[gid])
                v0, nv = int(m.mesh_vertadr[mid]), int(m.mesh_vertnum[mid])
                f0, nf = int(m.mesh_faceadr[mid]), int(m.mesh_facenum[mid])
                verts, faces, key = m.mesh_vert[v0 : v0 + nv], m.mesh_face[f0 : f0 + nf], f"mesh:{m.mesh(mid).name}"
            else:
                prim = _primitive(gtype, m.geom_size[gid])
                if prim is None:
                    continue
                verts, faces = prim.vertices, prim.faces
                key = f"prim:{gtype}:" + ",".join(f"{s:.5g}" for s in m.geom_size[gid])
            name = m.geom(gid).name or f"geom{gid}"
            self._hand.append((gid, name, key, np.asarray(verts, np.float32), np.asarray(faces, np.int32), HAND_COLOR))
        mesh = asset.surface_mesh
        self._object = (obj, np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.int32))

    def parts(self, pose: np.ndarray) -> list[ScenePart]:
        """Hand parts (model order) then the object, placed for the 29-number ``pose`` (object frame)."""
        self.scene.set_pose(np.asarray(pose, dtype=float))
        d = self.scene.data
        out = []
        for gid, name, key, verts, faces, rgba in self._hand:
            out.append(ScenePart(f"hand/{name}", "hand", key, verts, faces,
                                 _matrix(d.geom_xpos[gid], d.geom_xmat[gid]), rgba))  # fmt: skip
        obj, verts, faces = self._object
        oid = self.asset.object_id
        out.append(ScenePart(f"object/{oid}", "object", f"object:{oid}:{self.asset.scale:g}", verts, faces,
                             _matrix(d.xpos[obj], d.xmat[obj]), OBJECT_COLOR))  # fmt: skip
        return out


def _matrix(pos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = np.asarray(xmat, dtype=float).reshape(3, 3)
    t[:3, 3] = pos
    return t


def grasp_parts(asset: ObjectAsset, pose: np.ndarray) -> list[ScenePart]:
    """The parts of one grasp (builds a scene; use `GraspMeshes` for many poses of one object)."""
    return GraspMeshes(asset).parts(pose)


def grasp_scene(parts: Iterable[ScenePart], metadata: dict | None = None):
    """A `trimesh.Scene` of ``parts``: one named node per part under a ``hand`` and an ``object`` node,
    both children of ``grasp`` (the object frame, turned +z -> +y for glTF)."""
    import trimesh

    scene = trimesh.Scene(base_frame="world")
    scene.graph.update(frame_to="grasp", frame_from="world", matrix=Z_UP_TO_Y_UP)
    for group in ("hand", "object"):
        scene.graph.update(frame_to=group, frame_from="grasp")
    for p in parts:
        mesh = trimesh.Trimesh(p.vertices.astype(np.float64), p.faces, process=False)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=np.round(np.asarray(p.rgba) * 255).astype(np.uint8))
        scene.add_geometry(mesh, node_name=p.name, geom_name=p.key, parent_node_name=p.group, transform=p.transform)
    if metadata:
        scene.metadata.update(metadata)
    return scene


def save_grasp_glb(asset: ObjectAsset, pose: np.ndarray, path: str | os.PathLike, metadata: dict | None = None) -> Path:
    """Write the grasp (hand at ``pose`` + the object, metres, object frame, +z up) as one ``.glb``, atomically."""
    return write_glb(grasp_parts(asset, pose), path, metadata)


def write_glb(parts: Iterable[ScenePart], path: str | os.PathLike, metadata: dict | None = None) -> Path:
    """``parts`` as a glTF binary at ``path`` (temp file, then rename)."""
    from ragrasp.atomic import atomic_path

    data = grasp_scene(parts, metadata).export(file_type="glb")
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return path
