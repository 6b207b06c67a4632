"""Shape twins: a test object whose normalised shape is a run object's, found by a surface distance.

Why: ids and origins (`ragrasp.objects.ids.disjointness_problem`) tell objects apart by *name*. Two
objects with different names can still be one shape once normalised (the protocol scales every object
to a fixed AABB half-diagonal): a procedural sphere's only parameter, its radius, is what normalisation
removes, so every sphere of every seed is one shape, and a scanned football is that sphere to within
0.1 % of its size. Such a test object measures the run on its own training data.

The distance (`shape_distance`): both objects are centred on their AABB and scaled to a unit AABB
*diagonal*; ``N_SAMPLES`` points are sampled (area-weighted, seeded) on each surface and measured to the
*other* surface (`trimesh.proximity.closest_point`), and the larger of the two mean distances is the
score. Surface, not sample-to-sample: sample-to-sample Chamfer with 2,000 points scores identical
meshes 0.010-0.019 (pure sampling noise, the gaps between samples), where this scores them 0 (1e-15),
so a threshold can sit far below the noise floor of Chamfer. The larger direction, not the mean of
both: a shape that covers only part of the other (a cube inside a cube with a handle) scores low one
way. The minimum over the 24 rotations that map the normalised AABB onto itself (axis permutations and
sign flips with determinant +1; normalisation is defined up to them, and a mesh file exported lying on
its side is still the same object); mirror images are not twins (the hand is a right hand).

The threshold, ``TWIN_DISTANCE`` = 0.01 of the diagonal (2 mm at the protocol's 10 cm half-diagonal):
identical shapes score below 1e-12; different products of one packaging shape (LIBERO's butter and
cream cheese, orange juice and milk) 0.002-0.008; the pybullet football against a procedural sphere
0.0008; two procedural cylinders of close aspect ratio can score 0.001, which is what they are to a
hand. Distinct shapes score above it: the closest pairs of different procedural kinds in the demo
(a box and a rounded box, a rounded box and a cylinder) 0.017-0.03, the household meshes against
any procedural shape 0.05 and more. 0.01 sits above the packaging pairs (one shape to a hand and to
the evaluator's mm-scale contact tolerance) and a factor 2 below the nearest distinct shapes.

Cost: the exact measure is ~0.1 s per pair (rtree queries), too slow for every (test, run) pair, so
two necessary conditions filter first, each far looser than the threshold: the sorted normalised AABB
extents (rotation-invariant) must agree within ``EXTENT_GAP``, and a sample-to-sample Chamfer (KD-tree,
``N_COARSE`` points) at a candidate rotation must be under ``COARSE_GAP``. On the demo's 54 training and
23 test objects the whole check takes a few seconds, most of it building the raw objects.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ragrasp.objects.normalize import BadObject, RawObject

if TYPE_CHECKING:
    from ragrasp.objects.config import ObjectSetConfig

__all__ = ["COARSE_GAP", "EXTENT_GAP", "N_SAMPLES", "TWIN_DISTANCE", "Twin", "ShapeSignature", "find_twins",
           "set_twin_problem", "shape_distance", "signature", "twin_problem"]  # fmt: skip

TWIN_DISTANCE = 0.01  # unit AABB diagonal; see the module docstring for why
N_SAMPLES = 1000  # surface samples per object for the exact measure (sampling error of the mean ~3 %)
N_COARSE = 500  # samples for the KD-tree prefilter
N_QUICK = 100  # samples for the exact measure's first pass
QUICK_GAP = 0.03  # that first pass above this (3x the threshold; its sampling error is ~10 %): not twins
EXTENT_GAP = 0.1  # sorted normalised AABB extents further apart than this (any axis): not twins
COARSE_GAP = 0.06  # sample-to-sample Chamfer above this at every rotation: not twins (noise floor ~0.02-0.04)


def _rotations() -> list[np.ndarray]:
    """The 24 proper rotations that map the axes onto themselves (signed permutations, det +1)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[np.arange(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return out


_ROTATIONS = _rotations()


@dataclass(frozen=True, eq=False)
class ShapeSignature:
    """One object's normalised surface (unit AABB diagonal, centred) and its samples."""

    object_id: str
    vertices: np.ndarray
    faces: np.ndarray
    samples: np.ndarray  # (N_SAMPLES, 3) on the surface
    extents: np.ndarray  # (3,) normalised AABB extents, in axis order
    mesh: object = None  # the trimesh.Trimesh, kept so its triangle tree is built once per object
    tree: object = None  # scipy cKDTree of samples[:N_COARSE]


def signature(raw: RawObject, n_samples: int = N_SAMPLES, seed: int = 0) -> ShapeSignature:
    """All parts of ``raw`` as one surface, centred on the joint AABB and scaled to a unit diagonal
    (the protocol's normalisation up to its scale), with ``n_samples`` seeded surface samples."""
    import trimesh

    verts = [p.vertices for p in raw.parts]
    offsets = np.cumsum([0] + [len(v) for v in verts[:-1]])
    v = np.concatenate(verts)
    f = np.concatenate([p.faces + o for p, o in zip(raw.parts, offsets)])
    lo, hi = v.min(axis=0), v.max(axis=0)
    v = (v - 0.5 * (lo + hi)) / float(np.linalg.norm(hi - lo))
    mesh = trimesh.Trimesh(v, f, process=False)
    from scipy.spatial import cKDTree

    samples = np.asarray(trimesh.sample.sample_surface(mesh, n_samples, seed=seed)[0])
    ext = (hi - lo) / float(np.linalg.norm(hi - lo))
    return ShapeSignature(raw.object_id, v, f, samples, ext, mesh, cKDTree(samples[:N_COARSE]))


def _surface_mean(points: np.ndarray, sig: ShapeSignature) -> float:
    import trimesh

    _, dist, _ = trimesh.proximity.closest_point(sig.mesh, points)
    return float(np.mean(dist))


def shape_distance(a: ShapeSignature, b: ShapeSignature) -> float:
    """The twin distance of two normalised shapes (module docstring): the larger directed mean of
    surface samples to the other surface, minimised over the AABB's 24 rotations. ``inf`` where the
    prefilters already show it exceeds ``COARSE_GAP`` (far above ``TWIN_DISTANCE``)."""
    if np.max(np.abs(np.sort(a.extents) - np.sort(b.extents))) > EXTENT_GAP:
        return float("inf")
    coarse_a, coarse_b = a.samples[:N_COARSE], b.samples[:N_COARSE]
    candidates = []
    for rot in _ROTATIONS:
        if np.max(np.abs(np.abs(rot) @ a.extents - b.extents)) > EXTENT_GAP:
            continue  # this rotation does not map a's box onto b's
        # sample-to-sample, larger direction: a rotated into b's frame, b rotated back into a's
        c = max(float(np.mean(b.tree.query(coarse_a @ rot.T)[0])), float(np.mean(a.tree.query(coarse_b @ rot)[0])))
        if c <= COARSE_GAP:
            candidates.append((c, rot))
    best = float("inf")
    for _, rot in sorted(candidates, key=lambda t: t[0])[:2]:
        # b measured in a's rotated frame: rotate b's samples back instead of a's mesh (same distance)
        def directed(n: int) -> float:
            return max(_surface_mean(a.samples[:n] @ rot.T, b), _surface_mean(b.samples[:n] @ rot, a))

        if directed(N_QUICK) > QUICK_GAP:  # the exact measure on few samples, 3x the threshold: not a twin
            continue
        best = min(best, directed(len(a.samples)))
    return best


@dataclass(frozen=True)
class Twin:
    """A test object and the run object it matches, with their distance."""

    test_id: str
    run_id: str
    distance: float


def find_twins(test: Iterable[ShapeSignature], run: Iterable[ShapeSignature],
               threshold: float = TWIN_DISTANCE) -> list[Twin]:  # fmt: skip
    """Each test shape that has a run shape within ``threshold``, with the first such run shape
    found (test order kept). Run shapes are tried nearest AABB first and the search stops at the
    first twin: whether a twin exists is the question, not which one is nearest."""
    run = list(run)
    out = []
    for t in test:
        order = sorted(run, key=lambda r: float(np.max(np.abs(np.sort(t.extents) - np.sort(r.extents)))))
        for r in order:
            d = shape_distance(t, r)
            if d <= threshold:
                out.append(Twin(t.object_id, r.object_id, d))
                break
    return out


def _signatures(objects: Iterable[RawObject | BadObject]) -> list[ShapeSignature]:
    return [signature(o) for o in objects if isinstance(o, RawObject)]


def twin_problem(run_objects: Iterable[RawObject | BadObject], test_objects: Iterable[RawObject | BadObject],
                 threshold: float = TWIN_DISTANCE) -> str | None:  # fmt: skip
    """Why the test objects are not disjoint by shape from the run's (one line naming the first
    twin, the run object it matches and their distance, and how many there are), or None.
    Bad objects (unreadable meshes) are skipped: a run skips them too."""
    twins = find_twins(_signatures(test_objects), _signatures(run_objects), threshold)
    if not twins:
        return None
    t = twins[0]
    more = f" ({len(twins)} test objects have twins: {[x.test_id for x in twins]})" if len(twins) > 1 else ""
    return (f"test_objects: test object {t.test_id!r} has the normalised shape of run object {t.run_id!r} "
            f"(shape distance {t.distance:.2g} <= {threshold} of the unit diagonal){more}; a test set needs shapes "
            "the run never sees: leave it out (test_objects.exclude) or draw another object")  # fmt: skip


def set_twin_problem(run: ObjectSetConfig, test: ObjectSetConfig, threshold: float = TWIN_DISTANCE) -> str | None:
    """`twin_problem` over two configured object sets (every source, ``exclude`` applied): the
    measured check `python -m ragrasp.testset.read` runs before a read. Profile load cannot run it (it
    needs every mesh, trimesh and seconds of work; reading a profile imports neither), so there only
    the exact rule holds: a kind without a shape parameter (`kinds.SINGLE_SHAPE_KINDS`) in both sets."""
    from ragrasp.objects.library import raw_objects

    return twin_problem(raw_objects(run), raw_objects(test), threshold)
