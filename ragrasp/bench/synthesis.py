"""Stage-0 synthesizer benchmark (a command, not a test): `python -m ragrasp.bench.synthesis`.

Runs `synthesize_scene` on the demo object set (54 procedural objects x 4 scales = 216 scenes
by default) over 2 spawn worker processes, one scene per task, and prints
- a per-type yield table: attempts, attempts that passed each stage, validated;
- the most common rejection reasons per stage;
- the funnel (`ragrasp.synthesis.funnel`): per type and stage, the share of wall time and of the
  type's attempts rejected there, as a Markdown table;
- the label-overlap table (validated grasps of type t whose loaded contacts satisfy type u's rule);
- throughput (validated grasps per wall-clock second, scenes per minute).

Paired baseline (``--baseline DIR``, a checkout of another revision, e.g. ``git worktree add
/tmp/base REV``): the same scenes are first run by DIR's own bench in a subprocess (its code on
``PYTHONPATH``, same arguments, a fresh pool of the same size), then by this code, so shared-machine
noise hits both sides alike; ``baseline_validated_per_s`` and ``validated_per_s_ratio`` (ours /
baseline) come from that one run, and ``identical_to_baseline`` where the baseline printed an
``outputs_digest`` (every scene's validated poses, types, variants and rejection rows, hashed).
The last line printed is one JSON object with the keys scenes, scenes_with_grasp_fraction,
types_with_100, validated, validated_per_s, per_type (type id -> validated count),
stage_seconds_share, stage_rejection_share, funnel (per type), wall_s, cpu_s (process CPU time summed
over scenes: every thread, so BLAS spin-waiting counts), outputs_digest, and with a baseline
baseline_validated, baseline_validated_per_s, baseline_wall_s, baseline_cpu_s, baseline_per_type,
validated_per_s_ratio, speedup (wall of the baseline / ours on the same scenes); with
``--runner dask`` and no address, dask_wall_s per worker count, dask_scaling and dask_identical.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import os
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from ragrasp.dataset.schema import TYPE_NAMES
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.library import build_object_set
from ragrasp.synthesis.config import SynthesisConfig
from ragrasp.synthesis.funnel import funnel, funnel_markdown
from ragrasp.synthesis.synthesizer import STAGES, synthesize_scene
from ragrasp.synthesis.templates import DEFAULT_TYPES
from ragrasp.synthesis.yield_report import SceneYield, overlap_counts, overlap_markdown

_OBJECTS = None


def _init_worker(n_objects: int, seed: int, scales: tuple[float, ...]) -> None:
    # (no thread settings here: numpy, and with it OpenBLAS, is loaded before an initializer runs;
    # `SynthesisConfig.blas_threads` is what limits BLAS, per scene)
    global _OBJECTS
    _OBJECTS = build_object_set(ObjectSetConfig(n_objects=n_objects, seed=seed, scales=scales))


def _digest(res) -> str:
    """Hash of a scene's outcome: validated poses, types, variants and every rejection row."""
    h = hashlib.sha1()
    for a in (res.grasps.pregrasp, res.grasps.grasp, res.grasps.squeeze, res.type_ids):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(json.dumps([res.variants.tolist(), res.rejections.to_pylist()]).encode())
    return h.hexdigest()


def _run_scene(args: tuple) -> dict:
    sid, types, n_inits, seed = args
    asset = _OBJECTS.by_scene_id(sid)
    t0, c0 = time.perf_counter(), time.process_time()
    res = synthesize_scene(asset, types=types, n_inits=n_inits, seed=seed, config=SynthesisConfig())
    return {
        "cpu_s": time.process_time() - c0,  # every thread of the worker: BLAS spin-waits show here
        "digest": _digest(res),
        "type_seconds": {int(t): v for t, v in res.type_seconds.items()},
        "scene_id": sid,
        "seconds": time.perf_counter() - t0,
        "validated": [int(t) for t in res.type_ids],
        "also_satisfies": [list(map(int, sat)) for sat in res.also_satisfies],
        "attempts": {int(k): v for k, v in res.attempts.items()},
        "passed": {int(k): v for k, v in res.passed.items()},
        "rejections": [(r["type_id"], r["stage"], r["reason"]) for r in res.rejections.to_pylist()],
        "stage_seconds": res.seconds,
    }


def _run_scene_on_worker(task: tuple, init: tuple) -> dict:
    """A Dask task: `_run_scene` with the object set built once per worker process."""
    global _OBJECTS, _OBJECTS_INIT
    if _OBJECTS is None or _OBJECTS_INIT != init:
        _init_worker(*init)
        _OBJECTS_INIT = init
    return _run_scene(task)


_OBJECTS_INIT = None


def _dask_phase(address: str, sids: list[str], args, init: tuple) -> tuple[list[dict], float]:
    from distributed import Client

    tasks = [(sid, tuple(args.types), args.n_inits, args.seed) for sid in sids]
    with Client(address) as client:
        n = len(client.scheduler_info(n_workers=-1)["workers"])
        print(f"dask {address}: {n} worker processes", flush=True)
        t0 = time.perf_counter()
        futures = client.map(_run_scene_on_worker, tasks, init=init, pure=False)
        results = client.gather(futures)
        return results, time.perf_counter() - t0


def _dask(sids: list[str], args, init: tuple) -> dict:
    """Scenes on a distributed cluster: the given one, or loopback clusters of each --dask-workers
    size started here (scheduler + workers as processes); outputs compared bit for bit across sizes."""
    if args.dask_address:
        results, wall = _dask_phase(args.dask_address, sids, args, init)
        return _report(results, args.types, wall)
    from ragrasp.bench.dask_cluster import loopback_cluster

    runs = {}
    for n in args.dask_workers:
        with loopback_cluster(n) as address:
            runs[n] = _dask_phase(address, sids, args, init)
        print(f"  {n} workers: {runs[n][1]:.1f} s", flush=True)
    first, last = args.dask_workers[0], args.dask_workers[-1]
    results, wall = runs[last]
    summary = _report(results, args.types, wall)
    summary["dask_wall_s"] = {str(n): round(w, 2) for n, (_, w) in runs.items()}
    summary["dask_scaling"] = round(runs[first][1] / wall, 3) if wall > 0 else 0.0
    digests = {n: [r["digest"] for r in res] for n, (res, _) in runs.items()}
    summary["dask_identical"] = all(d == digests[first] for d in digests.values())
    print(f"dask scaling {first} -> {last} workers: {summary['dask_scaling']}x; identical outputs: "
          f"{summary['dask_identical']}")  # fmt: skip
    print(json.dumps(summary), flush=True)  # the report's line again, now with the Dask figures: the last line
    return summary


def _short(reason: str) -> str:
    """Group reasons with numbers in them (keep the words)."""
    words = [w for w in reason.replace("(", " ").replace(")", " ").replace(",", " ").split()
             if not any(ch.isdigit() for ch in w)]  # fmt: skip
    return " ".join(words)[:96]


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-objects", type=int, default=54)
    ap.add_argument("--object-seed", type=int, default=0)
    ap.add_argument("--scales", type=float, nargs="+", default=[0.06, 0.08, 0.10, 0.12])
    ap.add_argument("--types", type=int, nargs="+", default=list(DEFAULT_TYPES))
    ap.add_argument("--n-inits", type=int, default=8, help="attempts per scene and type")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit", type=int, default=None, help="only the first N scenes (spread over kinds)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                    help="first run the same scenes on the ragrasp checkout DIR (another revision) and print the ratio")
    ap.add_argument("--runner", choices=("process", "dask"), default="process",
                    help="dask: run the scenes on a distributed cluster (see --dask-address / --dask-workers)")
    ap.add_argument("--dask-address", default=None, help="an existing scheduler (tcp://host:8786); without it the "
                    "bench starts a loopback scheduler + worker processes for each --dask-workers count")
    ap.add_argument("--dask-workers", type=int, nargs="+", default=[1, 2],
                    help="worker-process counts of the loopback clusters (scaling = wall of the first / the last)")
    args = ap.parse_args(argv)
    if args.baseline is not None and not (args.baseline / "ragrasp" / "bench" / "synthesis.py").is_file():
        ap.error(f"--baseline {args.baseline}: expected a ragrasp checkout (no ragrasp/bench/synthesis.py under it)")

    scales = tuple(args.scales)
    objects = build_object_set(ObjectSetConfig(n_objects=args.n_objects, seed=args.object_seed, scales=scales))
    sids = objects.scene_ids
    if args.limit is not None and args.limit < len(sids):
        sids = spread_subset(sids, args.limit)
    print(f"synthesis bench: {len(sids)} scenes, types {args.types}, {args.n_inits} attempts per type, "
          f"{args.workers} workers", flush=True)  # fmt: skip
    init = (args.n_objects, args.object_seed, scales)
    if args.runner == "dask" or args.dask_address:
        return _dask(sids, args, init)
    base = _run_baseline(args) if args.baseline else None
    results, wall = _run_phase("current path", sids, args, init)
    return _report(results, args.types, wall, base)


def _run_baseline(args) -> dict:
    """The checkout ``args.baseline``'s own bench on the same scenes in a subprocess; its final JSON
    line (+ its commit)."""
    checkout = args.baseline
    rest = ["--n-objects", str(args.n_objects), "--object-seed", str(args.object_seed),
            "--scales", *map(str, args.scales), "--types", *map(str, args.types), "--n-inits", str(args.n_inits),
            "--seed", str(args.seed), "--workers", str(args.workers)]  # fmt: skip
    if args.limit is not None:
        rest += ["--limit", str(args.limit)]
    env = {**os.environ, "PYTHONPATH": str(checkout.resolve())}
    bench = [sys.executable, "-m", "ragrasp.bench.synthesis"]
    usage = subprocess.run([*bench, "--help"], cwd=str(checkout), env=env, capture_output=True, text=True).stdout
    if "--no-baseline" in usage:  # revisions before Dec 23 ran an in-process baseline of their own by default
        rest.append("--no-baseline")
    print(f"baseline ({checkout}):", flush=True)
    proc = subprocess.Popen([*bench, *rest], cwd=str(checkout), env=env, stdout=subprocess.PIPE, text=True)
    last = ""
    for line in proc.stdout:
        if line.lstrip().startswith("[") or line.startswith("throughput"):
            print("  baseline " + line.strip(), flush=True)
        if line.startswith("{"):
            last = line
    if proc.wait() != 0 or not last:
        raise SystemExit(f"error: the baseline bench in {checkout} failed (exit {proc.returncode})")
    out = json.loads(last)
    head = subprocess.run(["git", "-C", str(checkout), "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True)
    out["commit"] = head.stdout.strip() or None
    return out


def spread_subset(scene_ids: list[str], n: int) -> list[str]:
    """`n` scenes taken round-robin over object kinds (the object id without its number), each kind's
    scenes in order, so every kind (and, over rounds, every scale) is represented. Why not every k-th
    scene: the library deals kinds cyclically, so a stride that is a multiple of the kind count picks
    one kind only (every 18th of 54 objects x 2 scales is a box)."""
    kinds: dict[str, list[str]] = {}
    for sid in scene_ids:
        kinds.setdefault(sid.split("/")[0].rsplit("_", 1)[0], []).append(sid)
    out: list[str] = []
    for j in range(max(map(len, kinds.values()), default=0)):
        out += [v[j] for v in kinds.values() if j < len(v)]
    return out[:n]


def _run_phase(label: str, sids: list[str], args, init: tuple) -> tuple[list[dict], float]:
    """Every scene on a fresh pool of `args.workers` processes; (per-scene results in order, wall s)."""
    tasks = [(sid, tuple(args.types), args.n_inits, args.seed) for sid in sids]
    print(f"{label}:", flush=True)
    t0 = time.perf_counter()
    results = []
    if args.workers <= 1:
        _init_worker(*init)
        it = map(_run_scene, tasks)
        pool = None
    else:
        pool = ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                   initargs=init)  # fmt: skip
        it = pool.map(_run_scene, tasks)
    for k, r in enumerate(it, 1):
        results.append(r)
        if k % max(1, len(tasks) // 20) == 0 or k == len(tasks):
            n_val = sum(len(x["validated"]) for x in results)
            print(f"  [{k}/{len(tasks)}] {time.perf_counter() - t0:.0f} s, {n_val} validated", flush=True)
    if pool is not None:
        pool.shutdown()
    return results, time.perf_counter() - t0


def _report(results: list[dict], types: list[int], wall: float, base: dict | None = None) -> dict:
    per_type = Counter(t for r in results for t in r["validated"])
    attempts = Counter()
    passed = {t: Counter() for t in types}
    for r in results:
        for t, n in r["attempts"].items():
            attempts[t] += n
        for t, c in r["passed"].items():
            passed[t].update(c)
    cols = list(STAGES)
    head = f"{'type':<24}{'attempts':>9}" + "".join(f"{s[:10]:>11}" for s in cols) + f"{'valid %':>9}"
    print("\nper-type yield (attempts that passed each stage; evaluator = validated)")
    print(head)
    for t in types:
        row = f"{t:>2} {TYPE_NAMES[t]:<21}{attempts[t]:>9}" + "".join(f"{passed[t][s]:>11}" for s in cols)
        row += f"{100 * passed[t]['evaluator'] / max(1, attempts[t]):>8.1f}%"
        print(row)
    tot_att = sum(attempts.values())
    tot = {s: sum(passed[t][s] for t in types) for s in cols}
    print(f"{'all':<24}{tot_att:>9}" + "".join(f"{tot[s]:>11}" for s in cols)
          + f"{100 * tot['evaluator'] / max(1, tot_att):>8.1f}%")  # fmt: skip
    reasons = Counter((stage, _short(reason)) for r in results for (_, stage, reason) in r["rejections"])
    print("\nmost common rejection reasons")
    for stage in cols:
        top = [(why, n) for (st, why), n in reasons.most_common() if st == stage][:4]
        for why, n in top:
            print(f"  {stage:<15}{n:>7}  {why}")
    stage_s = Counter()
    for r in results:
        stage_s.update(r["stage_seconds"])
    cpu = sum(r["seconds"] for r in results)
    print("\nCPU seconds per stage: " + ", ".join(f"{s} {stage_s[s]:.0f}" for s in cols) + f" (total {cpu:.0f})")
    fun = funnel(results, types, cols)
    print("\nfunnel (time % / rejected %)\n" + "\n".join(funnel_markdown(fun, cols, TYPE_NAMES)))
    yields = [SceneYield(r["scene_id"], r["attempts"], r["passed"], dict(Counter(r["validated"])), {},
                         overlap_counts(r["validated"], r.get("also_satisfies", [])))  # fmt: skip
              for r in results]
    print("\n" + "\n".join(overlap_markdown(yields)))
    n_val = sum(per_type.values())
    with_grasp = sum(1 for r in results if r["validated"])
    empty = [r["scene_id"] for r in results if not r["validated"]]
    if empty:
        print(f"scenes without a validated grasp ({len(empty)}): " + ", ".join(empty[:12]) + (" ..." if len(empty) > 12 else ""))
    summary = {
        "scenes": len(results),
        "scenes_with_grasp_fraction": round(with_grasp / max(1, len(results)), 4),
        "types_with_100": sum(1 for t in types if per_type[t] >= 100),
        "validated": n_val,
        "validated_per_s": round(n_val / wall, 3) if wall > 0 else 0.0,
        "per_type": {str(t): per_type[t] for t in types},
        "stage_seconds_share": fun["stage_seconds_share"],
        "stage_rejection_share": fun["stage_rejection_share"],
        "funnel": {str(t): row for t, row in fun["per_type"].items()},
        "wall_s": round(wall, 2),
        "cpu_s": round(sum(r["cpu_s"] for r in results), 2),
        "outputs_digest": hashlib.sha1("".join(r["digest"] for r in results).encode()).hexdigest(),
    }
    if base is not None:
        summary.update({"baseline_commit": base["commit"], "baseline_validated": base["validated"],
                        "baseline_validated_per_s": base["validated_per_s"], "baseline_wall_s": base["wall_s"],
                        "baseline_cpu_s": base["cpu_s"], "baseline_per_type": base["per_type"]})  # fmt: skip
        summary["validated_per_s_ratio"] = round(summary["validated_per_s"] / base["validated_per_s"], 3) if base["validated_per_s"] else None
        summary["speedup"] = round(base["wall_s"] / wall, 3) if wall > 0 else 0.0
        if "outputs_digest" in base:
            summary["identical_to_baseline"] = base["outputs_digest"] == summary["outputs_digest"]
        print(f"baseline ({base['commit']}): {base['validated']} validated in {base['wall_s']:.0f} s = "
              f"{base['validated_per_s']} /s, {base['cpu_s']:.0f} CPU s; current {n_val} in {wall:.0f} s = "
              f"{summary['validated_per_s']} /s, {summary['cpu_s']:.0f} CPU s: {summary['validated_per_s_ratio']}x "
              "validated/s")  # fmt: skip
    print(f"throughput: {n_val} validated in {wall:.0f} s wall = {summary['validated_per_s']} /s; "
          f"{60 * len(results) / wall:.1f} scenes/min")  # fmt: skip
    print(json.dumps(summary), flush=True)
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
