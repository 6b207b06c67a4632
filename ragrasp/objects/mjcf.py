"""The visual geoms of an MJCF object file as raw parts in metres, and content digests of mesh files.

Why MuJoCo compiles the file instead of a parser of our own: object files of simulation benchmarks
(LIBERO, Meta-World) place their pieces with body and geom poses, default classes, `euler` angles in
either unit, mesh `scale` attributes (non-uniform ones too) and legacy binary `.msh` meshes. MuJoCo
applies all of that exactly; reading the compiled geoms in the world frame after `mj_kinematics`
keeps each piece where the benchmark put it. Only visual geoms (group 1 by these benchmarks'
convention) are read: they are the object's real shape, while their collision geoms are coarse
boxes. Primitive visual geoms keep their analytic `Primitive`, so the simulator uses it exactly.

The digests (`msh_digest`, `obj_digest`) hash vertex and face data only, so files that differ in
normals, texture coordinates or material names (colour variants) hash alike.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ragrasp.errors import ObjectError
from ragrasp.objects.asset import Primitive
from ragrasp.objects.normalize import RawPart, check_mesh

if TYPE_CHECKING:
    import mujoco

__all__ = ["VISUAL_GROUP", "compile_mjcf", "msh_digest", "obj_digest", "visual_parts"]

VISUAL_GROUP = 1  # LIBERO and Meta-World put visual geoms in group 1 (collision: 0 or 4)

# mjtGeom values (mujoco.mjtGeom): the primitive kinds an ObjectAsset knows, and the mesh type
_PRIMITIVE_KINDS = {2: "sphere", 3: "capsule", 4: "ellipsoid", 5: "cylinder", 6: "box"}
_MESH = 7


def compile_mjcf(path: str | Path | None = None, *, xml: str | None = None, what: str = "") -> mujoco.MjModel:
    """MuJoCo's compiled model of an MJCF file (or `xml` text, e.g. a wrapper that includes a
    benchmark's files by absolute path) without textures and materials: decoding their PNG files is
    ~95 % of the compile time and says nothing about the shape. ObjectError naming the file (or
    `what`) if it does not compile."""
    import mujoco

    name = what or (Path(path).name if path is not None else "MJCF text")
    try:
        spec = mujoco.MjSpec.from_file(str(path)) if xml is None else mujoco.MjSpec.from_string(xml)
        for el in [*spec.textures, *spec.materials]:
            spec.delete(el)
        for el in [*spec.geoms, *spec.sites]:
            el.material = ""
        return spec.compile()
    except (ValueError, OSError) as e:  # mujoco raises ValueError for XML and asset errors
        raise ObjectError(f"{name}: MuJoCo could not compile it ({str(e).splitlines()[0]})") from e


def _primitive_part(kind: str, size: np.ndarray, pos: np.ndarray, rot: np.ndarray, quat: np.ndarray) -> RawPart:
    """A tessellated primitive placed at (pos, rot), carrying its exact analytic shape."""
    from ragrasp.objects.procedural import box_mesh, capsule_mesh, cylinder_mesh, sphere_mesh

    if kind == "sphere":
        v, f = sphere_mesh(float(size[0]))
        prim_size: tuple[float, ...] = (float(size[0]),)
    elif kind == "ellipsoid":
        v, f = sphere_mesh(1.0)
        v = v * size[:3]
        prim_size = tuple(float(s) for s in size[:3])
    elif kind in ("capsule", "cylinder"):
        v, f = (capsule_mesh if kind == "capsule" else cylinder_mesh)(float(size[0]), float(size[1]))
        prim_size = (float(size[0]), float(size[1]))
    else:
        v, f = box_mesh(size[:3])
        prim_size = tuple(float(s) for s in size[:3])
    prim = Primitive(kind, prim_size, pos=tuple(float(x) for x in pos), quat=tuple(float(q) for q in quat))
    return RawPart(v @ rot.T + pos, f, prim)


def visual_parts(model: mujoco.MjModel, what: str, group: int = VISUAL_GROUP, *,
                 primitives: bool = True) -> tuple[RawPart, ...]:  # fmt: skip
    """Every geom of `group` (mesh, and primitive unless `primitives` is false) in the world frame at
    the model's rest pose [m].

    ObjectError if there is none or a mesh is broken (`check_mesh`); planes and height fields are
    not objects and are refused too."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    parts = []
    for g in np.flatnonzero(model.geom_group == group):
        gtype = int(model.geom_type[g])
        pos = np.array(data.geom_xpos[g], dtype=np.float64)
        rot = np.array(data.geom_xmat[g], dtype=np.float64).reshape(3, 3)
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"geom{g}"
        if gtype == _MESH:
            m = int(model.geom_dataid[g])
            va, vn = int(model.mesh_vertadr[m]), int(model.mesh_vertnum[m])
            fa, fn = int(model.mesh_faceadr[m]), int(model.mesh_facenum[m])
            v = np.asarray(model.mesh_vert[va:va + vn], dtype=np.float64)
            f = np.asarray(model.mesh_face[fa:fa + fn], dtype=np.int64)
            check_mesh(v, f, f"{what}[{name}]")
            parts.append(RawPart(v @ rot.T + pos, f))
        elif gtype in _PRIMITIVE_KINDS and not primitives:
            continue
        elif gtype in _PRIMITIVE_KINDS:
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, rot.reshape(-1))
            parts.append(_primitive_part(_PRIMITIVE_KINDS[gtype], np.asarray(model.geom_size[g]), pos, rot, quat))
        else:
            raise ObjectError(f"{what}[{name}]: visual geom of type {gtype} (plane / height field) is not an object")
    if not parts:
        raise ObjectError(f"{what}: no visual geoms (group {group}) to take the shape from")
    return tuple(parts)


def msh_digest(path: str | Path) -> str:
    """sha256 of the vertex and face blocks of a MuJoCo legacy `.msh` file (normals and texture
    coordinates left out). ObjectError if the header does not match the file size."""
    path = Path(path)
    raw = path.read_bytes()
    if len(raw) < 16:
        raise ObjectError(f"{path.name}: not a .msh file ({len(raw)} bytes, the header alone is 16)")
    nv, nn, nt, nf = (int(x) for x in np.frombuffer(raw[:16], "<i4"))
    if min(nv, nn, nt, nf) < 0 or len(raw) != 16 + 12 * nv + 12 * nn + 8 * nt + 12 * nf:
        raise ObjectError(f"{path.name}: .msh header ({nv} vertices, {nn} normals, {nt} texcoords, {nf} faces) "
                          f"does not match its {len(raw)} bytes")  # fmt: skip
    faces_at = 16 + 12 * nv + 12 * nn + 8 * nt
    h = hashlib.sha256()
    h.update(raw[16:16 + 12 * nv])
    h.update(raw[faces_at:])
    return h.hexdigest()


def obj_digest(path: str | Path) -> str:
    """sha256 of the `v` and `f` records of an OBJ file (material and texture lines left out)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for line in fh:
            if line.startswith((b"v ", b"f ")):
                h.update(line.rstrip())
                h.update(b"\n")
    return h.hexdigest()
