"""`grasp_object`: completion -> grasp-type choice -> GAI sampling from a run's D^succ -> top-k.

The same library calls as Stage III (`ragrasp.gai.sampler.gai_candidates`, `ragrasp.gai.retrieve`),
on one scene that is not in any store: the user's partial view stands in for a stored view, so the
+Comp model, its retrieval feature and the inversion of retrieved successes see exactly what they
saw in the pipeline. Why the model is loaded separately (`load_trained`): a robot cell keeps it warm
and asks for grasps per object, and the ≤ 5 s budget is for the per-object part.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from collections.abc import Callable
from functools import partial

import numpy as np
import torch

from ragrasp.dataset.schema import type_name
from ragrasp.inference.errors import InputError
from ragrasp.inference.inputs import UserObject, check_table
from ragrasp.inference.request import GraspRequest, check_run_types
from ragrasp.inference.runs import TrainedRun
from ragrasp.inference.view import object_id, render_view, view_asset

__all__ = ["GraspResult", "LoadedRun", "grasp_object", "load_trained", "type_plan"]


@dataclass
class LoadedRun:
    """A trained run (or a model bundle, `ragrasp.inference.bundle`) in memory: +Comp model, retrieval index, D^succ
    bank, ledger types, DAS net, and where the training scenes' views come from (inverting a retrieved
    grasp conditions on its training scene's view)."""

    run: TrainedRun
    net: object
    tag: str
    n_points: int
    index: object
    bank: object
    types: tuple[int, ...]
    das: object | None
    views_for: Callable[[str], object]
    seconds: float = 0.0


def _load(what: str, path, fn):
    """``fn()``, any failure of a run file one InputError naming it (a corrupt checkpoint, a half-copied
    index: torch / pickle / numpy / pyarrow raise many types, none of them the user's to read)."""
    from ragrasp.safe_torch import UnsafeCheckpointError

    try:
        return fn()
    except (InputError, UnsafeCheckpointError):  # already one line naming the file
        raise
    except Exception as exc:  # noqa: BLE001 - see above
        msg = " ".join(str(exc).split())[:200]
        raise InputError(f"{path}: unreadable {what} ({type(exc).__name__}: {msg}); expected the file the pipeline "
                         "writes (re-run it for this run, or pass another --run)") from None  # fmt: skip


def load_trained(run: TrainedRun) -> LoadedRun:
    """Load everything `grasp_object` needs from a run (once per process); an unreadable file of the run
    is an InputError naming it."""
    from ragrasp.gai.retrieve import GraspBank
    from ragrasp.inference.runs import run_types
    from ragrasp.models.sampling import resolve_model
    from ragrasp.perception.store import read_views
    from ragrasp.retrieval.index import RetrievalIndex

    t0 = time.perf_counter()
    types = run_types(run)
    net, n_points, tag = _load("+Comp checkpoint", run.checkpoint, lambda: resolve_model(run.checkpoint))
    if getattr(net, "completion", None) is None:
        raise InputError(f"{run.checkpoint}: the model has no completion network attached; expected the +Comp model")
    index = _load("retrieval index", run.index_dir, lambda: RetrievalIndex.load(run.index_dir))
    das = None
    if run.das_checkpoint is not None:
        from ragrasp.das import load_selector

        das = _load("DAS checkpoint", run.das_checkpoint, lambda: load_selector(run.das_checkpoint))
    bank = _load("D^succ store", run.dsucc_root, lambda: GraspBank(run.dsucc_root, index))
    _warm_up()
    _load("+Comp checkpoint", run.checkpoint, net.exact_copy)  # the float64 copy now, not in the per-object timing
    views_for = partial(read_views, run.pointcloud_root)
    return LoadedRun(run, net, tag, n_points, index, bank, types, das, views_for, time.perf_counter() - t0)


def _warm_up() -> None:
    """Pay one-off lazy costs at load time, not per object: the heads' joint limits (`ragrasp.hand.limits`,
    read from the hand's range table: this process compiles no hand model). (The models broadcast shapes with numpy, not `torch.broadcast_shapes`, whose first
    call imports sympy: 0.7 s of every `ragrasp grasp`; `tests/test_lazy_imports.py` checks.)"""
    from ragrasp.hand.limits import joint_limits

    joint_limits()


@dataclass
class GraspResult:
    """The top-k grasps (object frame, sorted by decreasing flow log-likelihood) and how they came about."""

    obj: UserObject
    run: TrainedRun
    scene_id: str
    partial: np.ndarray  # (N, 3) the partial view (object frame)
    completed: np.ndarray  # (M, 3) its completion
    type_source: str
    plan: dict[int, int]
    pregrasp: np.ndarray
    grasp: np.ndarray
    squeeze: np.ndarray
    type_id: np.ndarray
    log_prob: np.ndarray
    from_retrieval: dict[int, int]
    n_candidates: int
    table_z_obj: float | None = None
    n_table_dropped: int = 0
    verdicts: object | None = None  # pyarrow Table of evaluator rows, or None
    asset: object | None = None  # ObjectAsset used for rendering / verification
    timings: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    request: GraspRequest | None = None

    def __len__(self) -> int:
        return len(self.log_prob)

    @property
    def record_ids(self) -> list[str]:
        return [f"{self.obj.name}:{type_name(int(t))}:{i:02d}" for i, t in enumerate(self.type_id)]


def physics_asset(obj: UserObject, storage_root):
    """The mesh's parts made convex (already-convex parts kept, the rest CoACD, cached, or their hull: the
    object library's `collision_parts`) for MuJoCo; several bodies and open surfaces included."""
    from pathlib import Path

    from ragrasp.objects.asset import ConvexPart, ObjectAsset
    from ragrasp.objects.decompose import collision_parts
    from ragrasp.objects.normalize import RawPart

    raw = obj.parts or (RawPart(obj.mesh.vertices, obj.mesh.faces),)
    parts, status = collision_parts(raw, cache_dir=Path(storage_root) / "cache" / "decomposition")
    lo, hi = obj.mesh.bounds
    return ObjectAsset(object_id(obj.name), "user", 0.5 * float(np.linalg.norm(hi - lo)),
                       tuple(ConvexPart(p.vertices, p.faces) for p in parts), 0.1,
                       {"kind": "mesh", "path": str(obj.path), "status": status})  # fmt: skip


def type_plan(loaded: LoadedRun, req: GraspRequest, feature: np.ndarray, scene_id: str) -> tuple[dict[int, int], str]:
    """({type id: grasps}, how it was chosen)."""
    known = loaded.types
    check_run_types(req, loaded.run.name, known)
    if req.type_id is not None:
        return {int(req.type_id): req.k}, f"--type {req.type_id}"
    if req.types is None and loaded.das is not None:
        from ragrasp.das import SuccessTable, retrieved_inputs, select_types

        table = SuccessTable.from_ledger(loaded.run.ledger, type_ids=loaded.das.type_ids)
        s = retrieved_inputs(loaded.das, loaded.index, table, feature[None])
        picks = select_types(loaded.das, feature[None], s, req.k, req.tau, req.seed, scene_ids=[scene_id])[0]
        ids, counts = np.unique(picks, return_counts=True)
        return {int(t): int(c) for t, c in zip(ids, counts)}, f"DAS (tau {req.tau:g})"
    if req.types is None or req.types == "all":
        chosen, how = list(known), ("all run types (no DAS selector in this run)" if req.types is None
                                    else "--types all")  # fmt: skip
        if len(chosen) > req.k:
            how += f" (the first {req.k} of {len(chosen)}: -k {req.k})"
    else:
        chosen = [int(t) for t in req.types]
        if len(set(chosen)) != len(chosen) or len(chosen) > req.k:
            raise InputError(f"--types {chosen} with -k {req.k}: expected distinct types, at most k of them")
        how = "--types " + ",".join(map(str, chosen))
    chosen = chosen[: req.k]
    base, extra = divmod(req.k, len(chosen))
    return {t: base + (1 if i < extra else 0) for i, t in enumerate(chosen)}, how


def _centre_on_completion(loaded: LoadedRun, pts: np.ndarray, rounds: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """A captured cloud's origin: the AABB centre of its *completion* (what the object library uses),
    not of the visible patch, which lies towards the camera. Two fixed-point rounds."""
    from ragrasp.perception.resample import resample

    shift = np.zeros(3)
    exact = loaded.net.exact_copy()
    for r in range(rounds):
        sub = resample(pts - shift, loaded.n_points, r)
        with torch.no_grad():
            dense = exact.prepare_points(sub[None], complete=True)[0].numpy()
        lo, hi = dense.min(axis=0), dense.max(axis=0)
        shift = shift + 0.5 * (lo + hi)
    return (pts - shift).astype(np.float32), shift


def hand_min_z(scene, pose: np.ndarray) -> float:
    """Lowest point of the hand's collision geoms at ``pose`` (object frame), exact per geom shape."""
    import mujoco

    scene.set_pose(np.asarray(pose, dtype=float))
    m, d = scene.model, scene.data
    low = np.inf
    for g in scene.hand_geom_body:
        R, p, size, kind = d.geom_xmat[g].reshape(3, 3), d.geom_xpos[g], m.geom_size[g], m.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_MESH:
            mid = m.geom_dataid[g]
            v = m.mesh_vert[m.mesh_vertadr[mid] : m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
            z = float((v @ R.T + p)[:, 2].min())
        elif kind == mujoco.mjtGeom.mjGEOM_SPHERE:
            z = p[2] - size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
            z = p[2] - abs(R[2, 2]) * size[1] - size[0]
        elif kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
            z = p[2] - abs(R[2, 2]) * size[1] - size[0] * np.sqrt(max(0.0, 1 - R[2, 2] ** 2))
        else:  # box, ellipsoid (bounded by its box)
            z = p[2] - float(np.abs(R[2, :]) @ size[:3])
        low = min(low, float(z))
    return low


def grasp_object(loaded: LoadedRun, obj: UserObject, req: GraspRequest, storage_root=None) -> GraspResult:
    """Top-``req.k`` GAI grasps for the user's object (see the module docstring)."""
    from ragrasp.gai.conditioning import SceneClouds, scene_features
    from ragrasp.gai.retrieve import retrieve
    from ragrasp.gai.sampler import gai_candidates

    if req.k < 1:
        raise InputError(f"-k {req.k}: expected at least 1 grasp")
    if req.verify and obj.mesh is None:
        raise InputError(f"{obj.path}: --verify needs the object's mesh (a captured cloud has no ground-truth shape)")
    check_table(obj, req.table_z)
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    notes: list[str] = []
    if obj.mesh is not None:
        if obj.view_backend is None:  # not yet rendered (by `ragrasp grasp`'s companion process)
            render_view(obj, req.n_view_points, req.seed)
        notes.append(f"partial view rendered ({obj.view_backend}, {len(obj.points)} points)")
    else:
        obj.points, shift = _centre_on_completion(loaded, obj.points)
        obj.offset = obj.offset + shift
    timings["view"] = obj.view_seconds if obj.mesh is not None else time.perf_counter() - t0
    sid = f"{object_id(obj.name)}/scale{int(round(obj.half_diagonal * 1000)):03d}"
    own = {sid: obj.points[None]}
    clouds = SceneClouds(loaded.net, lambda s: own[s] if s in own else loaded.views_for(s), loaded.n_points, req.seed)

    t1 = time.perf_counter()
    completed = clouds([sid])[0].numpy()
    feature = scene_features(loaded.net, clouds, [sid])[0]
    plan, how = type_plan(loaded, req, feature, sid)
    timings["completion+types"] = time.perf_counter() - t1

    table_obj = None
    if req.table_z is not None:
        shape = obj.mesh.vertices if obj.mesh is not None else completed  # a cloud's bottom: of its completion
        table_obj = float(shape[:, 2].min()) if req.table_z == "bottom" else float(req.table_z) - float(obj.offset[2])
    scene = None
    if table_obj is not None:
        from ragrasp.sim.protocol import EvalProtocol
        from ragrasp.sim.scene import GraspScene

        scene = GraspScene.build(view_asset(obj, completed), EvalProtocol())

    t2 = time.perf_counter()
    groups, from_retr, n_cand, dropped = [], {}, 0, 0
    for t, k_t in sorted(plan.items()):
        n_t = k_t * req.candidates_per_grasp
        got = retrieve(loaded.bank, feature, t, min(req.n_retr, n_t))
        arrays, k = gai_candidates(loaded.net, clouds, sid, got, n_t, n_t, req.seed, req.fill, req.jitter)
        from_retr[t], n_cand = k, n_cand + n_t
        keep = np.isfinite(arrays["log_prob"])
        if scene is not None:
            ok = np.array([min(hand_min_z(scene, arrays[key][i]) for key in ("pregrasp", "grasp", "squeeze")) >= table_obj
                           for i in range(len(keep))])  # fmt: skip
            dropped += int((keep & ~ok).sum())
            keep &= ok
        rows = np.flatnonzero(keep)[:k_t]
        if len(rows) < k_t:
            notes.append(f"type {t}: only {len(rows)} of {k_t} grasps survived" +
                         (" the tabletop filter" if scene is not None else " (non-finite likelihoods)"))  # fmt: skip
        groups.append((t, {key: v[rows] for key, v in arrays.items()}))
    timings["sampling"] = time.perf_counter() - t2
    if scene is None and not any(len(g["log_prob"]) for _, g in groups):
        raise InputError(f"{obj.path}: the model gave no grasp with a finite likelihood ({n_cand} candidates)")
    if scene is not None and not any(len(g["log_prob"]) for _, g in groups):
        where = "bottom" if req.table_z == "bottom" else f"{float(req.table_z):g}"
        raise InputError(f"no grasp clears the table at z={where} ({table_obj:+.4f} m in the object frame): all "
                         f"{dropped} of {n_cand} candidates reach below it; lower --table or omit it")  # fmt: skip
    cat = lambda key: np.concatenate([g[key] for _, g in groups])  # noqa: E731
    lp = cat("log_prob")
    order = np.argsort(-lp, kind="stable")
    res = GraspResult(obj, loaded.run, sid, obj.points, completed, how, plan, cat("pregrasp")[order],
                      cat("grasp")[order], cat("squeeze")[order],
                      np.concatenate([np.full(len(g["log_prob"]), t) for t, g in groups])[order], lp[order],
                      from_retr, n_cand, table_obj, dropped, notes=notes)  # fmt: skip
    res.request = req
    res.asset = view_asset(obj, completed)
    if req.verify and len(res):
        res.verdicts, res.asset = verify(res, storage_root)
        timings["verify"] = time.perf_counter() - t2 - timings["sampling"]
    res.timings = timings
    return res


def verify(res: GraspResult, storage_root) -> tuple[object, object]:
    """The MuJoCo six-force test (DexGraspBench protocol) of every kept grasp on the real mesh."""
    from ragrasp.sim.evaluator import evaluate_grasp_set, lookup_from
    from ragrasp.sim.grasp_set import GraspSet
    from ragrasp.sim.protocol import EvalProtocol

    asset = physics_asset(res.obj, storage_root or ".")
    n = len(res)
    gs = GraspSet(np.full(n, asset.object_id), np.full(n, asset.scale), res.pregrasp, res.grasp, res.squeeze,
                  np.asarray(res.record_ids))  # fmt: skip
    return evaluate_grasp_set(gs, lookup_from([asset]), EvalProtocol(), workers=1), asset
