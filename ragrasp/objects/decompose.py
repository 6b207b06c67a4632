"""Convex collision parts: keep convex pieces, decompose the rest (CoACD, cached) or hull them.

MuJoCo collides a mesh geom through its convex hull, so a non-convex piece must be split into
convex parts or it silently becomes its hull. CoACD is optional (pip `coacd`) and slow (seconds
to a minute per mesh, platform_notes §3), hence: already-convex pieces are used as they are,
CoACD runs with the fast settings, results are cached on disk keyed by a hash of the mesh bytes
and the parameters, and without CoACD the piece falls back to its single convex hull, which is
recorded in the object status ("ok_hull_approx") so nobody mistakes it for the real shape.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import logging
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from ragrasp.atomic import atomic_path
from ragrasp.errors import ConfigError, ObjectError
from ragrasp.objects.config import CoacdParams
from ragrasp.objects.normalize import RawPart

CONVEX_RATIO = 0.99  # mesh volume / hull volume at or above which a closed mesh counts as convex

STATUS_OK = "ok"
STATUS_COACD = "ok_coacd"
STATUS_HULL = "ok_hull_approx"
_STATUS_RANK = {STATUS_OK: 0, STATUS_COACD: 1, STATUS_HULL: 2}

log = logging.getLogger(__name__)

DEFAULT_CACHE_DIR = Path(__file__).resolve().parents[2] / "storage" / "cache" / "decomposition"


def coacd_available() -> bool:
    return importlib.util.find_spec("coacd") is not None


def _hull_volume(mesh: trimesh.Trimesh) -> float:
    """Volume of the hull of the vertices (scipy directly: 5x faster than trimesh's hull mesh)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if len(v) < 4:
        return 0.0
    try:
        return float(ConvexHull(v).volume)
    except (QhullError, ValueError):  # flat / degenerate point sets
        return 0.0


def is_convex(mesh: trimesh.Trimesh, min_ratio: float = CONVEX_RATIO) -> bool:
    """A closed, consistently wound mesh whose volume is >= `min_ratio` of its hull's volume.

    The volume test (rather than trimesh's exact `is_convex`) tolerates the tiny dents that
    float noise and re-tessellation leave in convex pieces exported by other tools.
    """
    if len(mesh.faces) < 4 or not (mesh.is_watertight and mesh.is_winding_consistent):
        return False
    hull = _hull_volume(mesh)
    return hull > 0 and abs(float(mesh.volume)) >= min_ratio * hull


@dataclass(frozen=True, eq=False)
class Decomposition:
    parts: tuple[RawPart, ...]
    status: str  # one of STATUS_*
    cache_hit: bool = False


def cache_key(vertices: np.ndarray, faces: np.ndarray, params: CoacdParams) -> str:
    """sha256 over the mesh bytes, the parameters and the CoACD version (results depend on all)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(vertices, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(faces, dtype="<i8").tobytes())
    h.update(json.dumps(params.model_dump(), sort_keys=True).encode())
    try:
        h.update(version("coacd").encode())
    except PackageNotFoundError:
        pass
    return h.hexdigest()


def _load_cached(path: Path) -> tuple[RawPart, ...] | None:
    try:
        with np.load(path) as z:
            n = int(z["n_parts"])
            return tuple(RawPart(z[f"v{i}"], z[f"f{i}"]) for i in range(n))
    except (OSError, KeyError, ValueError):
        return None  # missing or corrupt: recompute (and overwrite)


def _save_cached(path: Path, parts: tuple[RawPart, ...]) -> None:
    """Atomic: write a temp file in the same directory, then os.replace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {"n_parts": np.array(len(parts))}
    for i, p in enumerate(parts):
        arrays[f"v{i}"], arrays[f"f{i}"] = p.vertices, p.faces
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)


def _run_coacd(vertices: np.ndarray, faces: np.ndarray, params: CoacdParams) -> tuple[RawPart, ...]:
    import coacd  # optional dependency, imported only when used

    coacd.set_log_level("error")
    result = coacd.run_coacd(coacd.Mesh(vertices, faces), **params.model_dump())
    parts = []
    for v, f in result:
        m = trimesh.Trimesh(np.asarray(v, float), np.asarray(f, np.int64), process=True)
        if len(m.faces) >= 4 and _hull_volume(m) > 0:
            hull = m.convex_hull  # CoACD hulls are convex; re-hull to get closed, outward faces
            parts.append(RawPart(hull.vertices, hull.faces))
    if not parts:
        raise ObjectError("CoACD returned no usable convex parts")
    return tuple(parts)


def _hull_part(mesh: trimesh.Trimesh) -> RawPart:
    if _hull_volume(mesh) <= 0:
        raise ObjectError("zero volume: the convex hull of the mesh is flat")
    hull = mesh.convex_hull
    return RawPart(hull.vertices, hull.faces)


def decompose(
    part: RawPart,
    *,
    method: str = "auto",
    params: CoacdParams | None = None,
    cache_dir: str | Path | None = None,
) -> Decomposition:
    """Convex parts for one piece.

    method: "auto" (CoACD if installed, else hull), "coacd" (required: ConfigError if missing)
        or "hull" (always the single convex hull).
    A primitive or already-convex piece is returned unchanged with status "ok".
    """
    if method not in ("auto", "coacd", "hull"):
        raise ConfigError(f"decomposition method must be 'auto', 'coacd' or 'hull', got {method!r}")
    mesh = part.mesh
    if part.primitive is not None or is_convex(mesh):
        return Decomposition((part,), STATUS_OK)
    use_coacd = method == "coacd" or (method == "auto" and coacd_available())
    if method == "coacd" and not coacd_available():
        raise ConfigError("decomposition='coacd' but the optional package coacd is not installed (pip install coacd)")
    if not use_coacd:
        return Decomposition((_hull_part(mesh),), STATUS_HULL)
    params = params or CoacdParams()
    cache = Path(cache_dir) if cache_dir is not None else DEFAULT_CACHE_DIR
    path = cache / f"{cache_key(part.vertices, part.faces, params)}.npz"
    if path.exists():
        cached = _load_cached(path)
        if cached is not None:
            return Decomposition(cached, STATUS_COACD, cache_hit=True)
    try:
        parts = _run_coacd(part.vertices, part.faces, params)
    except Exception as e:  # a CoACD failure on one mesh must not stop a run: hull it, say so
        log.warning("CoACD failed (%s: %s); using the convex hull", type(e).__name__, e)
        return Decomposition((_hull_part(mesh),), STATUS_HULL)
    _save_cached(path, parts)
    return Decomposition(parts, STATUS_COACD)


def collision_parts(
    parts: tuple[RawPart, ...] | list[RawPart],
    *,
    method: str = "auto",
    params: CoacdParams | None = None,
    cache_dir: str | Path | None = None,
) -> tuple[tuple[RawPart, ...], str]:
    """Decompose every piece; the status is the worst over pieces (ok < ok_coacd < ok_hull_approx)."""
    out: list[RawPart] = []
    status = STATUS_OK
    for p in parts:
        d = decompose(p, method=method, params=params, cache_dir=cache_dir)
        out.extend(d.parts)
        if _STATUS_RANK[d.status] > _STATUS_RANK[status]:
            status = d.status
    return tuple(out), status
