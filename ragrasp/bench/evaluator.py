"""Evaluator throughput benchmark (a command, not a test): `python -m ragrasp.bench.evaluator`.

Measured in one run on the same scenes and a set of grasps that pass:
(a) the pure `mj_step` ceiling of the grasped hand + object scene,
(b) evaluator grasp tests/s on 1 and 2 workers (warm process pool),
(c) simulated steps/s on 1 worker as a fraction of (a),
(d) speed-up of the branched evaluator over the naive DexGraspBench loop (six full re-runs from
    reset, same early stop), with a check that the verdicts are identical.
(e) the (b)-(d) ratios again on a realistic mixed set: unfiltered heuristic grasps with pose noise,
    the way model samples look. Most fail early (pre-grasp penetration gate or the first force
    trial), where branching saves nothing, so passing grasps are its best case and the mixed set
    says what a real evaluation run gains; its fail-stage histogram is printed with it.
The last line printed is one JSON object with the summary keys (mixed-set keys start `mixed_`).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import mujoco
import numpy as np

from ragrasp.hand.limits import joint_limits
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.library import build_object_set
from ragrasp.sim.evaluator import evaluate_grasp_set, worker_pool
from ragrasp.sim.grasp_set import GraspSet
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.sim.rollout import _approach
from ragrasp.sim.scene import GraspScene
from ragrasp.synthesis.heuristic import power_grasps


def passing_grasps(n: int, seed: int) -> tuple[GraspSet, object]:
    """Heuristic power grasps on small procedural boxes/cylinders, filtered to those that pass."""
    objects = build_object_set(ObjectSetConfig(n_objects=6, seed=seed, kinds=("box", "cylinder"), scales=(0.06, 0.08)))
    found: list[GraspSet] = []
    total = 0
    for round_ in range(8):
        for asset in objects:
            cand = power_grasps(asset, 6, seed=seed * 100 + round_)
            res = evaluate_grasp_set(cand, objects.get, workers=1)
            ok = np.flatnonzero(res.column("success").to_numpy(zero_copy_only=False))
            if len(ok):
                found.append(cand.subset(ok))
                total += len(ok)
            if total >= n:
                return GraspSet.concatenate(found).subset(np.arange(n)), objects
    if not found:
        raise RuntimeError("no passing grasps found for the benchmark")
    return GraspSet.concatenate(found), objects


def mixed_grasps(n: int, seed: int, objects, pos_noise: float = 0.01, joint_noise: float = 0.2) -> GraspSet:
    """`n` unfiltered heuristic grasps with seeded pose noise: a stand-in for model samples.

    One wrist offset (N(0, u * pos_noise) per axis [m]) moves the pre-grasp, grasp and squeeze
    poses together, as a sampler's translation error would; joint noise (N(0, u * joint_noise)
    [rad], the same on grasp and squeeze, clipped to the limits) spoils the closure. The per-grasp
    error scale u ~ U(0, 1) mixes near-misses with clean samples, so a few grasps still pass.
    """
    rng = np.random.default_rng(seed)
    lo, hi = joint_limits()
    per = -(-n // len(objects.assets))
    sets = [power_grasps(asset, per, seed=seed * 100 + 99) for asset in objects.assets]
    gs = GraspSet.concatenate(sets).subset(np.arange(n))
    u = rng.uniform(size=(n, 1))
    shift = u * rng.normal(scale=pos_noise, size=(n, 3))
    dq = u * rng.normal(scale=joint_noise, size=(n, len(lo)))
    pre, grasp, squeeze = gs.pregrasp.copy(), gs.grasp.copy(), gs.squeeze.copy()
    for pose in (pre, grasp, squeeze):
        pose[:, :3] += shift
    squeeze[:, 7:] = np.clip(squeeze[:, 7:] + dq, lo, hi)
    grasp[:, 7:] = np.clip(grasp[:, 7:] + dq, lo, hi)
    ids = [f"{r}+noise{seed}" for r in gs.record_ids]
    return GraspSet(list(gs.object_ids), list(gs.scales), pre, grasp, squeeze, ids)


def ceiling_steps_per_s(grasps: GraspSet, objects, steps: int = 3200, repeats: int = 3) -> float:
    """Best-of-`repeats` mj_step rate from each grasp's squeezed state (no force, no bookkeeping)."""
    protocol = EvalProtocol()
    best = 0.0
    scenes: dict[str, GraspScene] = {}
    states = []
    for i in range(len(grasps)):
        asset = objects.get(grasps.object_ids[i], grasps.scales[i])
        scene = scenes.setdefault(asset.scene_id, GraspScene.build(asset, protocol))
        scene.set_pose(grasps.pregrasp[i])
        _approach(scene, grasps.pregrasp[i], grasps.grasp[i], grasps.squeeze[i])
        state = np.empty(mujoco.mj_stateSize(scene.model, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(scene.model, scene.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        states.append((scene, state))
    for _ in range(repeats):
        t0 = time.perf_counter()
        for scene, state in states:
            mujoco.mj_setState(scene.model, scene.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
            mujoco.mj_step(scene.model, scene.data, nstep=steps)
        best = max(best, steps * len(states) / (time.perf_counter() - t0))
    return best


def _timed(fn, repeats: int):
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _verdicts_identical(reference, *others) -> bool:
    return all(
        reference.column(c).to_pylist() == other.column(c).to_pylist()
        for other in others for c in ("success", "fail_stage", "delta_pos", "delta_angle")
    )  # fmt: skip


def _measure(grasps: GraspSet, objects, pool, repeats: int) -> dict:
    """Best-of-`repeats` wall time on 1 worker, 2 workers (the warm `pool`) and the naive loop."""
    t1, res1 = _timed(lambda: evaluate_grasp_set(grasps, objects.get, workers=1), repeats)
    t2, res2 = _timed(lambda: evaluate_grasp_set(grasps, objects.get, workers=2, executor=pool), repeats)
    tn, resn = _timed(lambda: evaluate_grasp_set(grasps, objects.get, workers=1, branching=False), repeats)
    steps = int(np.sum(res1.column("steps").to_numpy()))
    return {"t1": t1, "t2": t2, "tn": tn, "res": res1, "steps": steps, "same": _verdicts_identical(res1, res2, resn)}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grasps", type=int, default=24, help="number of passing grasps to time")
    ap.add_argument("--mixed", type=int, default=None, help="size of the mixed (noisy, unfiltered) set; default --grasps")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeats", type=int, default=3, help="best-of-N timing")
    args = ap.parse_args(argv)

    grasps, objects = passing_grasps(args.grasps, args.seed)
    n = len(grasps)
    print(f"benchmark set: {n} passing grasps on {len(set(grasps.scene_ids()))} scenes")
    ceiling = ceiling_steps_per_s(grasps, objects, repeats=args.repeats)
    print(f"(a) mj_step ceiling (grasped scene): {ceiling:,.0f} steps/s")

    mixed = mixed_grasps(args.mixed or args.grasps, args.seed, objects)
    with worker_pool(2) as pool:
        evaluate_grasp_set(grasps.subset(np.arange(min(2, n))), objects.get, workers=2, executor=pool)  # warm-up
        ok = _measure(grasps, objects, pool, args.repeats)
        mix = _measure(mixed, objects, pool, args.repeats)
    t1, t2, tn, same = ok["t1"], ok["t2"], ok["tn"], ok["same"]
    fraction = ok["steps"] / t1 / ceiling
    m = len(mixed)
    stages = Counter(s or "success" for s in mix["res"].column("fail_stage").to_pylist())
    summary = {
        "ceiling_steps_per_s": round(ceiling, 1),
        "tests_per_s_1w": round(n / t1, 3),
        "tests_per_s_2w": round(n / t2, 3),
        "ceiling_fraction": round(fraction, 3),
        "speedup_2w": round(t1 / t2, 3),
        "speedup_vs_naive": round(tn / t1, 3),
        "verdicts_identical": bool(same),
        "mixed_n": m,
        "mixed_success_rate": round(stages["success"] / m, 3),
        "mixed_fail_stages": dict(sorted(stages.items())),
        "mixed_mean_steps": round(mix["steps"] / m, 1),
        "mixed_tests_per_s_1w": round(m / mix["t1"], 3),
        "mixed_tests_per_s_2w": round(m / mix["t2"], 3),
        "mixed_ceiling_fraction": round(mix["steps"] / mix["t1"] / ceiling, 3),
        "mixed_speedup_2w": round(mix["t1"] / mix["t2"], 3),
        "mixed_speedup_vs_naive": round(mix["tn"] / mix["t1"], 3),
        "mixed_verdicts_identical": bool(mix["same"]),
    }
    print(f"(b) tests/s: 1 worker {n / t1:.2f}, 2 workers {n / t2:.2f} (speed-up {t1 / t2:.2f}x)")
    print(f"(c) evaluator steps/s on 1 worker: {ok['steps'] / t1:,.0f} = {fraction:.2f} of the ceiling")
    print(f"(d) naive six-re-run loop: {n / tn:.2f} tests/s -> branching speed-up {tn / t1:.2f}x; "
          f"verdicts identical: {same}")  # fmt: skip
    print(f"(e) mixed set: {m} noisy heuristic grasps, {dict(stages)}, {mix['steps'] / m:.0f} steps/grasp; "
          f"tests/s 1 worker {m / mix['t1']:.2f}, 2 workers {m / mix['t2']:.2f} (speed-up {mix['t1'] / mix['t2']:.2f}x); "
          f"branching vs naive {mix['tn'] / mix['t1']:.2f}x; verdicts identical: {mix['same']}")  # fmt: skip
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
