"""Benchmark of the user-facing inference paths on CPU: `ragrasp --help`, `ragrasp grasp`, `ragrasp serve`.

    python -m ragrasp.bench.grasp [--run storage/runs/tiny] [--k 10] [--repeat 3] [--mesh m.obj]

Prints one JSON line (seconds, wall clock):

- ``help_s``: a fresh ``python -m ragrasp.cli --help`` process, median of ``--repeat``; ``arg_error_s``:
  the slowest of a few argument / profile errors (each a fresh process);
- ``startup_s``: a fresh process that parses `ragrasp grasp` arguments and imports what the command
  imports before its work (interpreter start included);
- ``load_s``: loading the run (model, index, D^succ, DAS) in this process; ``first_object_s``: the
  first object after it (one-off lazy imports included); ``per_object_s``: the median of the next
  ``--repeat`` objects (a warm process); ``output_s``: writing Parquet + DGB + contact sheet + summary;
- ``total_s``: a fresh ``ragrasp grasp MESH -o g.parquet`` process end to end, median of ``--repeat``;
  with ``--baseline DIR`` (a checkout of another revision, e.g. ``git worktree add /tmp/base REV``) the
  same command of that code runs in turn with ours (A B A B ..., same run and mesh), and
  ``baseline_total_s`` / ``total_ratio`` (median of the pairwise ours / baseline) say what changed on
  this machine today, however loaded it is;
- ``serve_start_s``: ``ragrasp serve`` until it listens; ``serve_per_object_s``: median wall of
  ``--repeat`` POST /grasp requests from this process (HTTP and JSON included).

``targets`` holds issue #22's budgets (on a quiet machine) and ``within`` says which are met;
``load_avg`` is the 1-minute load when the run started, as a warning sign for noisy numbers. The
default mesh is a procedural capsule (seeded) from trimesh's primitives.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

TARGETS = {"help_s": 0.5, "arg_error_s": 0.5, "total_s": 4.0, "serve_per_object_s": 1.0}
#: What `ragrasp grasp` imports before its work (see `ragrasp.inference.cli.run`).
_GRASP_IMPORTS = ("torch", "ragrasp.inference.companion", "ragrasp.inference.inputs", "ragrasp.inference.outputs",
                  "ragrasp.inference.request", "ragrasp.inference.pipeline", "ragrasp.inference.runs")  # fmt: skip
_ARG_ERRORS = (["grasp"], ["grasp", "m.obj", "-o", "g.parquet", "--units", "km"], ["objects", "--profile", "nope"],
               ["pipeline", "--profile", "missing.yaml"], ["serve", "--port", "http"])  # fmt: skip


def _wall(argv: list[str], env: dict, cwd: str | None = None) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    proc = subprocess.run(argv, env=env, cwd=cwd, capture_output=True, text=True)
    return time.perf_counter() - t0, proc


def _median_wall(argv: list[str], env: dict, repeat: int, cwd: str | None = None, ok: tuple[int, ...] = (0,)) -> float:
    times = []
    for _ in range(repeat):
        t, proc = _wall(argv, env, cwd)
        if proc.returncode not in ok:
            raise RuntimeError(f"{' '.join(argv)}: exit {proc.returncode}: {proc.stderr.strip()[-1000:]}")
        times.append(t)
    return statistics.median(times)


def _serve_times(run_dir: Path, mesh: Path, k: int, repeat: int, env: dict) -> tuple[float, list[float]]:
    """(seconds until `ragrasp serve` listens, wall per POST /grasp)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "ragrasp.cli", "serve", "--run", str(run_dir), "--port", "0"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)  # fmt: skip
    url, lines = None, []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    try:
        line = proc.stdout.readline()
        if ": models: " in line:  # the server first names the run or bundle it loads
            line = proc.stdout.readline()
        if "listening on " not in line:
            raise RuntimeError(f"ragrasp serve did not start: {line!r}")
        start_s = time.perf_counter() - t0
        reader.start()
        url = line.split("listening on ")[1].split()[0]
        times = []
        body = mesh.read_bytes()
        for r in range(repeat):
            req = urllib.request.Request(f"{url}/grasp?name={mesh.name}&k={k}&seed={r}", data=body, method="POST")
            t1 = time.perf_counter()
            with urllib.request.urlopen(req, timeout=300) as resp:
                json.loads(resp.read())
            times.append(time.perf_counter() - t1)
        return start_s, times
    finally:
        proc.terminate()
        proc.wait(timeout=60)


def _total_times(grasp: list[str], tmp: Path, env: dict, repeat: int, baseline: Path | None
                 ) -> tuple[list[float], list[float]]:  # fmt: skip
    """Walls of ``repeat`` fresh `ragrasp grasp` processes of this code and, in turn, of ``baseline``'s."""
    ours, theirs = [], []
    for r in range(repeat):
        ours.append(_median_wall([*grasp, "-o", str(tmp / f"ours{r}" / "g.parquet")], env, 1))
        if baseline is not None:
            base_env = {**env, "PYTHONPATH": str(baseline.resolve())}
            theirs.append(_median_wall([*grasp, "-o", str(tmp / f"base{r}" / "g.parquet")], base_env, 1,
                                       cwd=str(baseline)))  # fmt: skip
    return ours, theirs


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", default=None, help="run dir (default: most capable in ./storage)")
    ap.add_argument("--storage", default="storage")
    ap.add_argument("--mesh", default=None)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                    help="a checkout of another revision: its `ragrasp grasp` is timed in turn with ours")
    a = ap.parse_args(argv)
    if a.baseline is not None and not (a.baseline / "ragrasp" / "cli.py").is_file():
        ap.error(f"--baseline {a.baseline}: expected a ragrasp checkout (no ragrasp/cli.py under it)")
    load_avg = os.getloadavg()[0]
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    py = sys.executable

    help_s = _median_wall([py, "-m", "ragrasp.cli", "--help"], env, a.repeat)
    with tempfile.TemporaryDirectory() as empty:
        arg_error_s = max(_median_wall([py, "-m", "ragrasp.cli", *args], env, 1, cwd=empty, ok=(2,)) for args in _ARG_ERRORS)
    parse = "from ragrasp.cli import build_parser; build_parser().parse_args(['grasp', 'm.obj', '-o', 'g.parquet'])"
    startup_s = _median_wall([py, "-c", f"{parse}\nimport {', '.join(_GRASP_IMPORTS)}"], env, a.repeat)

    import torch
    import trimesh

    torch.set_num_threads(1)
    from ragrasp.inference.inputs import load_user_object
    from ragrasp.inference.outputs import write_outputs
    from ragrasp.inference.pipeline import grasp_object, load_trained
    from ragrasp.inference.request import GraspRequest
    from ragrasp.inference.runs import resolve_run, stage3_settings

    run = resolve_run(a.run, a.storage)
    loaded = load_trained(run)
    with tempfile.TemporaryDirectory() as tmp:
        mesh = Path(a.mesh or Path(tmp) / "capsule.obj")
        if a.mesh is None:
            trimesh.creation.capsule(height=0.08, radius=0.03).export(mesh)
        times = []
        for r in range(a.repeat + 1):
            t0 = time.perf_counter()
            req = GraspRequest(k=a.k, seed=r).with_settings(stage3_settings(run))  # as `ragrasp grasp` asks
            res = grasp_object(loaded, load_user_object(mesh), req)
            times.append(time.perf_counter() - t0)
        t1 = time.perf_counter()
        write_outputs(res, Path(tmp) / "g.parquet")
        output_s = time.perf_counter() - t1
        grasp = [py, "-m", "ragrasp.cli", "grasp", str(mesh), "--run", str(run.run_dir.resolve()), "-k", str(a.k)]
        ours, theirs = _total_times(grasp, Path(tmp), env, a.repeat, a.baseline)
        serve_start_s, serve_times = _serve_times(run.run_dir, mesh, a.k, a.repeat, env)
    row = {"bench": "grasp", "run": str(run.run_dir), "k": a.k, "n_grasps": len(res), "types": res.type_source,
           "help_s": round(help_s, 3), "arg_error_s": round(arg_error_s, 3), "startup_s": round(startup_s, 3),
           "load_s": round(loaded.seconds, 3), "first_object_s": round(times[0], 3),
           "per_object_s": round(statistics.median(times[1:]), 3), "output_s": round(output_s, 3),
           "total_s": round(statistics.median(ours), 3), "serve_start_s": round(serve_start_s, 3),
           "serve_per_object_s": round(statistics.median(serve_times), 3), "targets": TARGETS}  # fmt: skip
    if theirs:
        row.update({"baseline": str(a.baseline), "baseline_total_s": round(statistics.median(theirs), 3),
                    "total_ratio": round(statistics.median(o / t for o, t in zip(ours, theirs)), 3)})  # fmt: skip
    row["within"] = {k: row[k] <= v for k, v in TARGETS.items()}
    row.update({"cpu": platform.processor() or platform.machine(), "n_cpus": os.cpu_count(), "load_avg": round(load_avg, 2)})
    print(json.dumps(row))
    return row


if __name__ == "__main__":
    main()
