"""Typed grasp templates for ragrasp's Shadow Hand (Dexonomy numbering, Feix GRASP taxonomy).

A template is what Dexonomy annotates per grasp type, re-authored for *our* hand model
(gymnasium-robotics kinematics and collision primitives):
- a 22-value joint preshape (pose order of `JOINT_NAMES`), with the wrist at the identity;
- contact bodies, each with a pad point and an outward pad normal in the body frame, computed
  on our collision capsules/boxes (`pad_point`): the palmar (-y) face of a finger phalanx at
  ~60 % of its length, the fingertip cap, the flexion (-x) side of the thumb, the -y palm face;
- required contact groups: per Dexonomy `body_group` (5 fingers {proximal, middle, distal},
  plus {palm, lfmetacarpal}), the annotated bodies of every group that has one; a grasp is
  only labelled with the type if at least one body of each group touches the object.

Each type comes in a few *variants* (the same posture at different apertures, i.e. nominal
object sizes), playing the role of Dexonomy's evolved templates: the rigid fit picks whichever
variant matches the local object size. The joint numbers were authored with
`author_preshape` (least squares of the template contacts onto a nominal primitive of the
variant's size, no hand-object penetration) starting from a hand-written guess, then frozen
here so synthesis never re-optimises them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import mujoco
import numpy as np

from ragrasp.hand.constants import JOINT_NAMES, PREFIX
from ragrasp.synthesis.config import TEMPLATED_TYPES

# ---------------------------------------------------------------------------------------------
# the taxonomy

#: Dexonomy / Feix type ids and names (33 types): one table, the dataset schema's.
from ragrasp.dataset.schema import TYPE_NAMES  # noqa: E402

#: Feix class (power / precision / intermediate) of the types authored here.
TYPE_CLASS: dict[int, str] = {
    1: "power", 2: "power", 3: "power", 11: "power", 26: "power",
    6: "precision", 7: "precision", 8: "precision", 9: "precision", 13: "precision", 14: "precision",
    24: "precision", 27: "precision", 16: "intermediate",
}  # fmt: skip

#: Dexonomy body groups (`body_group.yaml`): the five fingers and the palm group.
BODY_GROUPS: dict[str, tuple[str, ...]] = {
    "ff": ("ffproximal", "ffmiddle", "ffdistal"),
    "mf": ("mfproximal", "mfmiddle", "mfdistal"),
    "rf": ("rfproximal", "rfmiddle", "rfdistal"),
    "lf": ("lfproximal", "lfmiddle", "lfdistal"),
    "th": ("thproximal", "thmiddle", "thdistal"),
    "palm": ("palm", "lfmetacarpal"),
}

_J = {n: i for i, n in enumerate(JOINT_NAMES)}


def joints(**values: float) -> np.ndarray:
    """A 22-vector (pose order) from keyword joint values; unnamed joints are 0."""
    q = np.zeros(len(JOINT_NAMES))
    for k, v in values.items():
        q[_J[k]] = v
    return q


# ---------------------------------------------------------------------------------------------
# hand geometry: collision primitives and pads, read from our compiled model


@lru_cache(maxsize=1)
def _model() -> mujoco.MjModel:
    from ragrasp.hand.kinematics import _hand_model

    return _hand_model()


@dataclass(frozen=True)
class CollisionShape:
    body: str
    kind: str  # "capsule" or "box"
    size: tuple[float, ...]
    pos: tuple[float, float, float]  # in the body frame (all our hand geoms are unrotated)


@lru_cache(maxsize=1)
def collision_shapes() -> dict[str, CollisionShape]:
    """Hand collision geoms by body name (the primary geom of each body; palm: C_palm0)."""
    m = _model()
    out: dict[str, CollisionShape] = {}
    for g in range(m.ngeom):
        name = m.geom(g).name
        if not name.startswith(PREFIX + "C_"):
            continue
        body = m.body(int(m.geom_bodyid[g])).name.removeprefix(PREFIX)
        kind = {int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule", int(mujoco.mjtGeom.mjGEOM_BOX): "box"}[int(m.geom_type[g])]
        size = tuple(float(s) for s in (m.geom_size[g][:2] if kind == "capsule" else m.geom_size[g]))
        shape = CollisionShape(body, kind, size, tuple(float(p) for p in m.geom_pos[g]))
        key = name.removeprefix(PREFIX + "C_")
        out[key] = shape
    return out


def pad_point(body: str, where: str = "pad", frac: float = 0.6, angle_deg: float = 45.0,
              x: float = 0.0, z: float = 0.0) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(point, outward normal) on a body's collision geom, in the body frame.

    where:
      "pad"  finger: palmar (-y) face at `frac` of the capsule axis; thumb: flexion (-x) side.
      "tip"  the fingertip cap, `angle_deg` from the axis toward the pad side.
      "side" the radial (+x, thumb-facing) side of a finger phalanx at `frac`.
      "face" palm / lfmetacarpal: the -y face of the box at in-plane offsets (x, z) from its centre.
    """
    shapes = collision_shapes()
    shape = shapes["palm0" if body == "palm" else body]
    if shape.kind == "box":
        hx, hy, hz = shape.size
        px, _, pz = shape.pos
        return (px + x, -hy, pz + z), (0.0, -1.0, 0.0)
    r, hl = shape.size
    z0 = shape.pos[2] - hl
    thumb = body.startswith("th")
    pad_dir = np.array([-1.0, 0.0, 0.0]) if thumb else np.array([0.0, -1.0, 0.0])
    if where == "pad":
        n = pad_dir
        p = np.array([0.0, 0.0, z0 + frac * 2 * hl]) + r * n
    elif where == "tip":
        a = np.radians(angle_deg)
        n = np.sin(a) * pad_dir + np.cos(a) * np.array([0.0, 0.0, 1.0])
        p = np.array([0.0, 0.0, z0 + 2 * hl]) + r * n
    elif where == "side":
        n = np.array([1.0, 0.0, 0.0]) if not thumb else np.array([0.0, 1.0, 0.0])
        p = np.array([0.0, 0.0, z0 + frac * 2 * hl]) + r * n
    else:
        raise ValueError(f"unknown pad location {where!r} for body {body!r}")
    return tuple(float(v) for v in p), tuple(float(v) for v in n)


@dataclass(frozen=True)
class TemplateContact:
    body: str
    point: tuple[float, float, float]  # body frame [m]
    normal: tuple[float, float, float]  # body frame, out of the hand toward the object


def contact(body: str, where: str = "pad", **kw) -> TemplateContact:
    p, n = pad_point(body, where, **kw)
    return TemplateContact(body, p, n)


def _fk(q: np.ndarray) -> mujoco.MjData:
    m = _model()
    d = mujoco.MjData(m)
    qadr = [m.jnt_qposadr[m.joint(PREFIX + n).id] for n in JOINT_NAMES]
    d.qpos[qadr] = q
    mujoco.mj_kinematics(m, d)
    return d


def hand_frame_contacts(q: np.ndarray, contacts: tuple[TemplateContact, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Contact points and normals (C, 3) in the wrist (palm) frame at joints `q`."""
    m, d = _model(), _fk(q)
    pts, nrm = [], []
    for c in contacts:
        b = m.body(PREFIX + c.body).id
        rot = d.xmat[b].reshape(3, 3)
        pts.append(d.xpos[b] + rot @ np.asarray(c.point))
        nrm.append(rot @ np.asarray(c.normal))
    return np.array(pts), np.array(nrm)


def skeleton(q: np.ndarray, spacing: float = 0.008) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points inside the hand's collision geoms at joints `q` (wrist frame), their clearance radii
    and the index of their geom in `sorted(collision_shapes())`: capsule axes, and the box
    mid-planes with the half-thickness as radius. Object distance < radius means penetration."""
    m, d = _model(), _fk(q)
    pts, rad, body = [], [], []
    for k, (key, s) in enumerate(sorted(collision_shapes().items())):
        g = m.geom(PREFIX + "C_" + key).id
        rot = d.geom_xmat[g].reshape(3, 3)
        c = d.geom_xpos[g]
        if s.kind == "capsule":
            r, hl = s.size
            n = max(2, int(np.ceil(2 * hl / spacing)) + 1)
            local = np.zeros((n, 3))
            local[:, 2] = np.linspace(-hl, hl, n)
            pts.append(c + local @ rot.T)
            rad.append(np.full(n, r))
        else:
            hx, hy, hz = s.size
            nx = max(2, int(np.ceil(2 * hx / spacing)) + 1)
            nz = max(2, int(np.ceil(2 * hz / spacing)) + 1)
            gx, gz = np.meshgrid(np.linspace(-hx, hx, nx), np.linspace(-hz, hz, nz), indexing="ij")
            local = np.stack([gx.ravel(), np.zeros(gx.size), gz.ravel()], axis=1)
            pts.append(c + local @ rot.T)
            rad.append(np.full(len(local), hy))
        body.append(np.full(len(local), k))
    return np.concatenate(pts), np.concatenate(rad), np.concatenate(body)


# ---------------------------------------------------------------------------------------------
# templates


@dataclass(frozen=True, eq=False)
class GraspTemplate:
    """One template variant of one grasp type (see module docstring)."""

    type_id: int
    variant: str
    joints: np.ndarray  # (22,) preshape, pose order
    contacts: tuple[TemplateContact, ...]
    required_groups: tuple[tuple[str, ...], ...]
    size: float = 0.0  # nominal object size of the variant [m] (radius or half-width)
    meta: dict = field(default_factory=dict)

    @property
    def name(self) -> str:
        return TYPE_NAMES[self.type_id]

    @property
    def key(self) -> str:
        return f"{self.type_id}_{self.name}/{self.variant}"

    @property
    def contact_bodies(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(c.body for c in self.contacts))

    @cached_property
    def hand_contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """(points, normals) of the contacts in the wrist frame at the preshape."""
        return hand_frame_contacts(self.joints, self.contacts)

    @cached_property
    def hand_skeleton(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return skeleton(self.joints)


def required_groups_of(bodies) -> tuple[tuple[str, ...], ...]:
    """Dexonomy's default `required_cbody`: per body group, the annotated bodies in it."""
    out = []
    for members in BODY_GROUPS.values():
        hit = tuple(b for b in members if b in bodies)
        if hit:
            out.append(hit)
    return tuple(out)


# ---------------------------------------------------------------------------------------------
# the authored types (contacts, then variants: nominal size [m] -> 22 joints in pose order)

_F4 = ("ff", "mf", "rf", "lf")


def _pads(fingers, parts) -> list[TemplateContact]:
    return [contact(f + p) for f in fingers for p in parts]


def _contacts(type_id: int) -> tuple[TemplateContact, ...]:
    wrap = _pads(_F4, ("proximal", "middle", "distal"))
    table = {
        1: wrap + [contact("thmiddle"), contact("thdistal"), contact("palm", "face", z=0.03),
                   contact("lfmetacarpal", "face")],
        2: wrap + [contact("palm", "face", z=0.03)],
        3: wrap + [contact("thdistal"), contact("palm", "face", z=0.03)],
        11: _pads(_F4, ("middle", "distal")) + [contact("thmiddle"), contact("thdistal")],
        26: wrap + [contact("thmiddle"), contact("thdistal"), contact("palm", "face", z=0.03)],
        6: [contact(f + "distal") for f in _F4] + [contact("thdistal")],
        7: [contact(f + "distal") for f in ("ff", "mf", "rf")] + [contact("thdistal")],
        8: [contact(f + "distal") for f in ("ff", "mf")] + [contact("thdistal")],
        13: [contact(f + "distal", "tip") for f in _F4] + [contact("thdistal", "tip")],
        14: [contact(f + "distal", "tip") for f in ("ff", "mf")] + [contact("thdistal", "tip")],
        27: [contact(f + "distal", "tip") for f in ("ff", "mf", "rf")] + [contact("thdistal", "tip")],
        24: [contact("ffdistal", "tip"), contact("thdistal", "tip")],
        9: [contact("ffdistal"), contact("thdistal")],
        16: [contact("ffmiddle", "side"), contact("thdistal")],
    }
    return tuple(table[type_id])


# Lateral (16) is a two-contact pinch: its variants were authored as antipodal pinches (pad normals
# opposed along the line between the pads, pad gap = 2 x size, no skeleton point inside the slab
# between them), since a pinch whose normals are tens of degrees off antiparallel cannot pass the
# fit's init QP (friction cone 11 deg at mu 0.2); tests/test_synthesis.py checks both properties.
# fmt: off
_VARIANTS: dict[int, list[tuple[float, tuple[float, ...]]]] = {
    1: [(0.030, (-0.329, 0.563, 0.855, 0.554, -0.329, 0.866, 0.816, 0.560, -0.329, 0.991, 0.789, 0.553, 0.020, -0.329, 1.045, 0.789, 0.550, 0.357, 1.202, 0.189, 0.086, -0.660)),
        (0.038, (-0.329, 0.558, 0.756, 0.474, -0.329, 0.845, 0.687, 0.488, -0.329, 0.969, 0.650, 0.490, 0.020, -0.329, 1.016, 0.651, 0.490, 0.018, 1.202, 0.189, -0.080, -0.672)),
        (0.046, (-0.329, 0.557, 0.679, 0.397, -0.329, 0.810, 0.579, 0.420, -0.329, 0.897, 0.541, 0.425, 0.039, -0.329, 0.879, 0.566, 0.432, -0.278, 1.202, 0.189, -0.186, -0.615)),
        (0.055, (-0.329, 0.513, 0.559, 0.344, -0.329, 0.726, 0.484, 0.363, -0.329, 0.801, 0.458, 0.369, 0.042, -0.329, 0.758, 0.513, 0.366, -0.448, 1.202, 0.189, -0.177, -0.532))],
    2: [(0.012, (-0.016, 1.385, 1.270, 0.960, -0.016, 1.445, 1.174, 0.910, -0.016, 1.362, 1.212, 0.933, 0.020, -0.014, 1.197, 1.298, 0.964, 0.651, 1.194, 0.000, 0.300, -0.300))],
    3: [(0.020, (-0.078, 0.922, 1.045, 0.716, -0.076, 1.074, 0.980, 0.706, -0.077, 1.028, 0.973, 0.706, 0.040, -0.080, 0.898, 1.014, 0.727, 0.537, 1.202, 0.189, 0.007, -0.722)),
        (0.026, (-0.185, 0.916, 0.964, 0.624, -0.182, 1.162, 0.848, 0.646, -0.182, 1.168, 0.839, 0.641, 0.041, -0.187, 1.079, 0.899, 0.644, 0.174, 1.202, 0.189, -0.217, -0.833)),
        (0.032, (-0.301, 0.799, 0.875, 0.534, -0.301, 1.104, 0.727, 0.568, -0.301, 1.163, 0.703, 0.557, 0.082, -0.309, 1.106, 0.768, 0.559, -0.049, 1.202, 0.189, -0.288, -0.793))],
    11: [(0.030, (0.329, 1.158, 0.379, 0.466, 0.054, 1.149, 0.372, 0.495, -0.329, 1.147, 0.381, 0.473, 0.725, 0.329, 0.357, 0.701, 0.577, 0.325, 1.202, 0.189, 0.330, -0.608)),
         (0.037, (0.329, 1.260, 0.197, 0.467, 0.006, 1.242, 0.198, 0.483, -0.329, 1.261, 0.197, 0.467, 0.765, 0.329, 0.335, 0.692, 0.511, -0.018, 1.202, 0.189, 0.083, -0.644)),
         (0.045, (0.329, 1.274, 0.074, 0.433, -0.033, 1.257, 0.081, 0.439, -0.329, 1.291, 0.066, 0.430, 0.754, 0.329, 0.332, 0.634, 0.430, -0.298, 1.202, 0.189, -0.088, -0.577)),
         (0.053, (0.329, 1.241, 0.020, 0.389, -0.050, 1.231, 0.020, 0.394, -0.329, 1.262, 0.020, 0.378, 0.714, 0.329, 0.330, 0.571, 0.367, -0.511, 1.202, 0.189, -0.195, -0.502))],
    26: [(0.030, (0.329, 1.262, 0.665, 0.482, 0.085, 1.238, 0.686, 0.502, -0.329, 1.237, 0.682, 0.495, 0.679, -0.329, 0.678, 0.981, 0.558, 0.067, 1.202, 0.189, -0.278, -0.685)),
         (0.037, (0.329, 1.294, 0.528, 0.448, 0.035, 1.268, 0.545, 0.457, -0.329, 1.281, 0.537, 0.451, 0.642, -0.329, 0.707, 0.859, 0.483, -0.278, 1.202, 0.024, -0.504, -0.661)),
         (0.045, (0.329, 1.199, 0.431, 0.401, 0.041, 1.165, 0.449, 0.406, -0.329, 1.179, 0.442, 0.404, 0.546, -0.329, 0.640, 0.740, 0.414, -0.474, 1.202, -0.081, -0.504, -0.580)),
         (0.053, (0.329, 1.101, 0.366, 0.357, 0.054, 1.060, 0.386, 0.361, -0.329, 1.072, 0.379, 0.360, 0.470, -0.329, 0.575, 0.649, 0.359, -0.625, 1.202, -0.127, -0.504, -0.495))],
    6: [(0.015, (-0.059, 0.605, 0.436, 0.173, -0.058, 0.683, 0.423, 0.125, -0.058, 0.657, 0.425, 0.142, 0.020, -0.053, 0.554, 0.450, 0.195, 1.027, 0.859, -0.171, 0.504, -0.020)),
        (0.025, (-0.049, 0.617, 0.442, 0.090, -0.053, 0.709, 0.408, 0.029, -0.064, 0.654, 0.435, 0.036, 0.021, -0.046, 0.529, 0.446, 0.123, 0.710, 1.109, -0.059, 0.504, -0.370)),
        (0.035, (-0.206, 0.515, 0.434, 0.188, -0.209, 0.672, 0.408, 0.070, -0.219, 0.707, 0.426, 0.031, 0.123, -0.188, 0.580, 0.440, 0.059, 0.566, 1.072, -0.056, 0.504, -0.221)),
        (0.045, (-0.209, 0.565, 0.444, 0.183, -0.231, 0.684, 0.445, 0.079, -0.218, 0.715, 0.422, 0.031, 0.118, -0.193, 0.562, 0.442, 0.068, 0.175, 1.059, -0.010, 0.442, -0.152)),
        (0.055, (-0.135, 0.456, 0.291, 0.109, -0.266, 0.535, 0.331, 0.060, -0.249, 0.581, 0.336, 0.028, 0.110, -0.227, 0.488, 0.343, 0.025, 0.097, 1.034, -0.044, 0.426, -0.042))],
    7: [(0.015, (-0.076, 0.604, 0.422, 0.192, -0.076, 0.684, 0.407, 0.149, -0.076, 0.663, 0.409, 0.162, 0.020, 0.002, 1.250, 1.450, 1.000, 0.969, 0.817, -0.128, 0.454, -0.025)),
        (0.025, (-0.030, 0.574, 0.411, 0.122, -0.034, 0.671, 0.404, 0.057, -0.038, 0.621, 0.424, 0.117, 0.020, -0.032, 1.294, 1.450, 1.000, 0.659, 0.850, -0.110, 0.459, -0.145)),
        (0.035, (-0.030, 0.623, 0.444, 0.231, -0.016, 0.668, 0.441, 0.127, -0.016, 0.587, 0.415, 0.269, 0.020, -0.031, 1.353, 1.451, 1.000, 0.233, 0.920, -0.033, 0.208, -0.524)),
        (0.045, (-0.011, 0.636, 0.449, 0.233, -0.000, 0.664, 0.452, 0.154, 0.002, 0.583, 0.419, 0.283, 0.020, -0.031, 1.353, 1.451, 1.000, -0.129, 1.111, -0.066, -0.003, -0.438)),
        (0.055, (0.046, 0.692, 0.484, 0.265, 0.084, 0.658, 0.492, 0.225, -0.123, 0.606, 0.413, 0.273, 0.020, -0.031, 1.353, 1.451, 1.000, -0.083, 1.103, -0.178, -0.130, -0.482))],
    8: [(0.015, (-0.135, 0.595, 0.389, 0.125, -0.134, 0.686, 0.385, 0.066, 0.000, 1.250, 1.450, 1.000, 0.020, 0.000, 1.250, 1.450, 1.000, 1.027, 0.903, -0.149, 0.457, -0.020)),
        (0.025, (-0.008, 0.598, 0.331, 0.051, -0.037, 0.607, 0.350, 0.030, 0.000, 1.292, 1.450, 1.000, 0.020, 0.000, 1.250, 1.450, 1.000, 0.590, 0.882, -0.123, 0.453, -0.026)),
        (0.035, (0.234, 0.700, 0.380, 0.121, 0.058, 0.579, 0.374, 0.140, 0.000, 1.318, 1.461, 1.000, 0.020, 0.000, 1.250, 1.450, 1.000, 0.272, 0.944, -0.086, 0.136, -0.332)),
        (0.045, (0.313, 0.761, 0.438, 0.148, -0.228, 0.697, 0.352, 0.051, 0.000, 1.421, 1.461, 1.000, 0.020, -0.000, 1.250, 1.440, 1.000, 0.442, 1.094, -0.052, 0.087, -0.197)),
        (0.055, (0.319, 0.519, 0.484, 0.243, -0.168, 0.575, 0.379, 0.162, -0.000, 1.421, 1.461, 1.000, 0.020, -0.000, 1.250, 1.440, 1.000, -0.041, 1.196, 0.110, 0.132, -0.061))],
    13: [(0.022, (-0.329, 0.431, 0.531, 0.413, -0.004, 0.494, 0.579, 0.446, 0.329, 0.433, 0.531, 0.412, 0.336, 0.329, 0.220, 0.474, 0.422, 0.852, 1.123, 0.008, 0.304, -0.020)),
         (0.030, (-0.329, 0.320, 0.537, 0.462, 0.010, 0.347, 0.587, 0.511, 0.329, 0.317, 0.535, 0.461, 0.342, 0.329, 0.078, 0.483, 0.487, 0.850, 1.112, 0.000, 0.313, -0.020)),
         (0.038, (-0.329, 0.242, 0.528, 0.481, 0.010, 0.257, 0.576, 0.534, 0.329, 0.241, 0.527, 0.480, 0.318, 0.329, 0.020, 0.463, 0.511, 0.835, 1.110, -0.001, 0.332, -0.020)),
         (0.046, (-0.329, 0.199, 0.509, 0.474, 0.006, 0.208, 0.553, 0.525, 0.329, 0.198, 0.508, 0.474, 0.282, 0.329, 0.020, 0.413, 0.512, 0.811, 1.112, 0.001, 0.358, -0.020))],
    14: [(0.016, (-0.329, 0.489, 0.643, 0.514, 0.329, 0.512, 0.667, 0.533, -0.000, 1.250, 1.450, 1.000, 0.020, -0.000, 1.250, 1.450, 1.000, 0.837, 1.075, -0.011, 0.305, -0.020)),
         (0.022, (-0.329, 0.404, 0.641, 0.542, 0.329, 0.426, 0.665, 0.561, 0.000, 1.250, 1.450, 1.000, 0.020, -0.000, 1.250, 1.450, 1.000, 0.824, 1.073, -0.011, 0.311, -0.020)),
         (0.030, (-0.329, 0.353, 0.604, 0.518, 0.329, 0.372, 0.627, 0.537, 0.000, 1.250, 1.450, 1.000, 0.020, -0.000, 1.250, 1.450, 1.000, 0.792, 1.077, -0.008, 0.336, -0.020)),
         (0.037, (-0.315, 0.325, 0.567, 0.484, 0.308, 0.340, 0.589, 0.503, 0.000, 1.250, 1.450, 1.000, 0.020, -0.000, 1.250, 1.450, 1.000, 0.764, 1.080, -0.006, 0.359, -0.020))],
    27: [(0.020, (-0.329, 0.352, 0.567, 0.484, 0.024, 0.402, 0.622, 0.528, 0.329, 0.338, 0.564, 0.487, 0.020, 0.000, 1.250, 1.450, 1.000, 0.891, 1.099, 0.000, 0.286, -0.020)),
         (0.027, (-0.329, 0.203, 0.584, 0.560, 0.017, 0.228, 0.639, 0.615, 0.329, 0.196, 0.581, 0.561, 0.020, 0.000, 1.250, 1.450, 1.000, 0.909, 1.087, -0.005, 0.288, -0.020)),
         (0.035, (-0.329, 0.105, 0.573, 0.586, 0.011, 0.117, 0.624, 0.644, 0.329, 0.104, 0.571, 0.586, 0.020, 0.000, 1.250, 1.450, 1.000, 0.901, 1.082, -0.006, 0.306, -0.020)),
         (0.043, (-0.329, 0.031, 0.551, 0.590, 0.007, 0.036, 0.600, 0.646, 0.329, 0.032, 0.549, 0.589, 0.020, -0.000, 1.250, 1.450, 1.000, 0.885, 1.079, -0.008, 0.327, -0.020))],
    24: [(0.015, (-0.041, 0.282, 0.623, 1.050, -0.000, 1.183, 1.471, 1.000, 0.000, 1.250, 1.450, 1.000, 0.020, 0.000, 1.250, 1.450, 1.000, 0.876, 0.905, -0.078, 0.296, -0.250)),
         (0.025, (0.217, 0.330, 0.600, 1.042, 0.054, 0.877, 1.382, 0.952, 0.000, 1.250, 1.450, 1.000, 0.020, 0.000, 1.250, 1.450, 1.000, 0.529, 0.808, -0.039, 0.281, -0.594))],
    9: [(0.010, (-0.162, 0.704, 0.421, 0.321, -0.002, 1.246, 1.450, 1.000, 0.000, 1.250, 1.450, 1.000, 0.020, 0.000, 1.250, 1.450, 1.000, 0.714, 1.046, 0.033, 0.331, -0.095)),
        (0.020, (-0.323, 0.816, 0.360, 0.176, -0.011, 1.233, 1.447, 1.000, 0.000, 1.250, 1.450, 1.000, 0.020, -0.000, 1.250, 1.450, 1.000, 0.732, 0.957, -0.027, 0.456, -0.025)),
        (0.030, (-0.327, 0.918, 0.354, 0.143, 0.136, 1.223, 1.425, 1.035, 0.000, 1.250, 1.450, 1.000, 0.020, -0.000, 1.250, 1.450, 1.000, 0.698, 1.007, -0.003, 0.390, -0.095))],
    16: [(0.020, (0.329, 1.510, 0.544, 0.783, 0.000, 1.250, 1.450, 1.000, 0.000, 1.250, 1.450, 1.000, 0.020, -0.000, 1.250, 1.450, 1.000, -0.402, 0.538, 0.157, -0.135, -0.467)),
         (0.025, (0.329, 1.551, 0.546, 0.783, 0.000, 1.250, 1.450, 1.000, 0.000, 1.250, 1.450, 1.000, 0.020, 0.000, 1.250, 1.450, 1.000, -0.443, 0.543, 0.189, 0.124, -0.720)),
         (0.029, (0.329, 1.526, 0.532, 0.783, 0.000, 1.250, 1.450, 1.000, 0.000, 1.250, 1.450, 1.000, 0.020, 0.000, 1.250, 1.450, 1.000, -0.489, 0.567, 0.189, 0.322, -0.885)),
         (0.032, (0.329, 1.454, 0.725, 0.783, 0.000, 1.250, 1.450, 1.000, 0.000, 1.250, 1.450, 1.000, 0.020, -0.000, 1.250, 1.450, 1.000, -0.609, 0.605, 0.189, 0.375, -0.949))],
}
# fmt: on

#: The types synthesised by default (power, precision and intermediate).
DEFAULT_TYPES: tuple[int, ...] = tuple(_VARIANTS)
AUTHORED_TYPES: tuple[int, ...] = tuple(_VARIANTS)
if AUTHORED_TYPES != TEMPLATED_TYPES:  # the profile check reads TEMPLATED_TYPES; the two must agree
    raise ImportError(f"ragrasp.synthesis.config.TEMPLATED_TYPES {TEMPLATED_TYPES} != the templates' {AUTHORED_TYPES}")


@lru_cache(maxsize=None)
def templates_for(type_id: int) -> tuple[GraspTemplate, ...]:
    """All variants of one authored type; KeyError names the authored types."""
    if type_id not in _VARIANTS:
        raise KeyError(f"no template authored for type {type_id} "
                       f"({TYPE_NAMES.get(type_id, 'unknown')}); authored: {sorted(_VARIANTS)}")  # fmt: skip
    cs = _contacts(type_id)
    groups = required_groups_of({c.body for c in cs})
    return tuple(
        GraspTemplate(type_id, f"s{int(round(size * 1000)):03d}", np.array(q, dtype=float), cs, groups, size)
        for size, q in _VARIANTS[type_id]
    )


# ---------------------------------------------------------------------------------------------
# authoring (offline; the frozen numbers above came from it)


def author_preshape(q0: np.ndarray, contacts: tuple[TemplateContact, ...], kind: str, size, shape0,
                    w_reg: float = 0.3, pen_w: float = 30.0, max_nfev: int = 3000) -> dict:
    """Least-squares preshape for a nominal primitive (how the variants above were authored).

    Unknowns: all 22 joints (within limits, 0.02 rad inside) and the nominal object's pose in
    the wrist frame (rotation vector, position: `shape0`, 6 values). Residuals: the fit loss of
    the contacts (sqrt(1000) * signed distance, normal mismatch), hand skeleton penetration
    (weight `pen_w`) and a pull toward the hand-written guess `q0` (weight `w_reg`).
    kind: "cylinder" (size = radius, long axis), "sphere" (radius) or "slab" (size =
    (half-width, half-extent a, half-extent b), a box whose thin axis is its local y).
    Returns q, shape, per-contact distance [m] and normal error [deg], max penetration [m].
    """
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    from ragrasp.hand.limits import joint_limits
    from ragrasp.objects.asset import Primitive
    from ragrasp.synthesis.sdf import PrimitiveSDF

    lo, hi = joint_limits()

    def shape_sdf(params):
        quat = tuple(Rotation.from_rotvec(params[:3]).as_quat(scalar_first=True))
        pos = tuple(params[3:6])
        if kind == "cylinder":
            return PrimitiveSDF(Primitive("cylinder", (float(size), 0.15), pos, quat))
        if kind == "sphere":
            return PrimitiveSDF(Primitive("sphere", (float(size),), pos))
        return PrimitiveSDF(Primitive("box", (size[1], size[0], size[2]), pos, quat))

    n = len(JOINT_NAMES)
    x0 = np.concatenate([np.clip(q0, lo + 0.02 + 1e-6, hi - 0.02 - 1e-6), np.asarray(shape0, dtype=float)])
    bounds = (np.concatenate([lo + 0.02, np.full(6, -np.inf)]), np.concatenate([hi - 0.02, np.full(6, np.inf)]))

    def residuals(x):
        q, sdf = x[:n], shape_sdf(x[n:])
        p, m = hand_frame_contacts(q, contacts)
        r = sdf.query(p)
        sp, sr, _ = skeleton(q)
        pen = np.maximum(sr - sdf.query(sp).dist, 0.0)
        return np.concatenate([np.sqrt(1000.0) * r.dist, (r.normal + m).ravel(), np.sqrt(1000.0 * pen_w) * pen,
                               np.sqrt(w_reg) * (q - q0)])  # fmt: skip

    sol = least_squares(residuals, x0, bounds=bounds, diff_step=1e-4, max_nfev=max_nfev)
    q, sdf = sol.x[:n], shape_sdf(sol.x[n:])
    p, m = hand_frame_contacts(q, contacts)
    r = sdf.query(p)
    sp, sr, _ = skeleton(q)
    ang = np.degrees(np.arccos(np.clip(-np.sum(r.normal * m, axis=1), -1.0, 1.0)))
    return {"q": q, "shape": sol.x[n:], "dist": r.dist, "normal_deg": ang,
            "penetration": float(np.max(sr - sdf.query(sp).dist))}  # fmt: skip
