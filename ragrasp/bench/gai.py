"""GAI benchmark (a command, not a test): `python -m ragrasp.bench.gai [--profile gai]`.

Runs the whole chain for the profile -- objects, views, Stage 0, completion, Base and +Comp nflow,
Stage I, Stage III and the four Table-4 rows -- as `python -m flows.full_pipeline` in a subprocess
(ragrasp itself never imports Prefect), or reuses its cache, then reads the ablation's own outputs
and prints, as the last line, one JSON object: base_gsr, base_comp_gsr, gt_ret_gsr, gai_gsr (GSR %
on held-out objects), gain_rel (= gai / base), paired_ci_low / paired_ci_high (95 % interval of the
per-object GSR difference GAI - Base, points), n_heldout_scenes, retrieved_fraction (share of GAI
candidates that are retrieved latents), retrieval_derived_fraction (retrieved or jittered copies of
them, `stage3.fill: jitter`), minutes (this call's wall time; a cached rerun is fast) and
first_run_minutes (the pipeline's wall time from empty storage to its first complete run, interrupted
attempts before it included, `timings.json`).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq

from ragrasp import PROJECT_ROOT
from ragrasp.config import load_profile
from ragrasp.dataset.store import list_shards, read_shard
from ragrasp.gai.ablation import BASE, BASE_COMP, GAI, GT_RET
from ragrasp.reports.timings import from_empty_minutes, read_timings


def _retrieved_fractions(samples_root: Path) -> tuple[float, float]:
    """(share of GAI candidates that are retrieved latents, share that are retrieved or jittered copies)."""
    got = jit = total = 0
    for sid in list_shards(samples_root):
        attrs = read_shard(samples_root, sid).attrs
        counts = attrs.get("n_from_retrieval", {})
        got += sum(counts.values())
        jit += sum(attrs.get("n_jittered", {}).values())
        total += attrs["n_candidates"] * len(counts)
    return (got / total, (got + jit) / total) if total else (float("nan"), float("nan"))


def run_pipeline(profile: str) -> int:
    """`python -m flows.full_pipeline --profile <profile>` in a subprocess (cached stages are reused)."""
    env = dict(os.environ)
    env.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    proc = subprocess.run([sys.executable, "-m", "flows.full_pipeline", "--profile", profile], cwd=PROJECT_ROOT, env=env)
    if proc.returncode != 0:
        print(f"bench: the pipeline failed (exit {proc.returncode})", file=sys.stderr)
    return proc.returncode


def summarize(run_dir: Path) -> dict:
    """The benchmark's figures from a finished run directory."""
    gai = run_dir / "gai"
    rows = {r["method"]: r for r in pq.read_table(gai / "table4.parquet").to_pylist()}
    paired = pq.read_table(gai / "table4_paired.parquet").to_pylist()[0]
    res = pq.read_table(gai / "results_base_comp_data_ret.parquet")
    gsr = {m: rows[m]["gsr"] if m in rows else float("nan") for m in (BASE, BASE_COMP, GT_RET, GAI)}
    return {"base_gsr": gsr[BASE], "base_comp_gsr": gsr[BASE_COMP], "gt_ret_gsr": gsr[GT_RET], "gai_gsr": gsr[GAI],
            "gain_rel": gsr[GAI] / gsr[BASE] if gsr[BASE] > 0 else float("nan"),
            "paired_diff": paired["mean"], "paired_ci_low": paired["lo"], "paired_ci_high": paired["hi"],
            "n_heldout_objects": int(paired["n_objects"]),
            "n_heldout_scenes": len(set(res.column("scene_id").to_pylist())),
            **dict(zip(("retrieved_fraction", "retrieval_derived_fraction"), _retrieved_fractions(gai / "samples_gai")))}  # fmt: skip


def pipeline_bench(doc: str, summarize_run, argv: list[str] | None = None) -> int:
    """The shared command line of the pipeline benchmarks: run (or reuse) the profile's pipeline, read
    the figures with ``summarize_run(run_dir)``, print them and, as the last line, their JSON."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--profile", default="gai")
    ap.add_argument("--summary-only", action="store_true", help="only read an existing run's outputs")
    a = ap.parse_args(argv)
    prof = load_profile(a.profile)
    t0 = time.perf_counter()
    if not a.summary_only and (rc := run_pipeline(a.profile)) != 0:
        return rc
    out = summarize_run(prof.run_dir)
    out["minutes"] = round((time.perf_counter() - t0) / 60.0, 2)
    runs = read_timings(prof.run_dir)
    out["first_run_minutes"] = from_empty_minutes(runs)
    for k, v in out.items():
        print(f"{k:>20}: {v}")
    print(json.dumps(out))
    return 0


def main(argv: list[str] | None = None) -> int:
    return pipeline_bench(__doc__, summarize, argv)


if __name__ == "__main__":
    raise SystemExit(main())
