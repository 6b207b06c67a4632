"""Flow `evaluate`: a grasp file or folder against a profile's object set, chunked over 2 processes.

    ragrasp heuristic-grasps --profile tiny -o g.parquet && python -m flows.evaluate --grasps g.parquet --profile tiny
    python -m flows.evaluate --grasps storage/runs/tiny/builtin_grasps/<digest> --profile tiny   # a folder of parts
    prefect deployment run evaluate/evaluate -p grasps=... -p profile=tiny
"""

from __future__ import annotations

from pathlib import Path

from prefect import flow

from flows.entry import entry_flow, run_cli
from flows.progress import gather
from ragrasp.config import Profile, load_profile
from tasks.bound import stage_tasks
from tasks.evaluation import count_grasps, report_metrics


def evaluate_stage(profile: Profile, grasp_path: Path, out_dir: Path, title: str) -> tuple[Path, dict]:
    """Fan out evaluate-chunk over the flow's task runner, merge, and report (shared by flows)."""
    n = count_grasps(grasp_path)
    step = profile.evaluation.grasps_per_task
    t = stage_tasks(profile.root)
    futures = [
        t.evaluate_chunk.submit(grasp_path, start, min(n, start + step), profile.objects, profile.evaluation.protocol,
                        out_dir / "chunks" / f"results_{start:07d}.parquet")  # fmt: skip
        for start in range(0, n, step)
    ]
    chunks = gather(futures, f"{title}: evaluation", unit="chunks")
    merged = t.merge_results(chunks, out_dir / "results.parquet")
    return merged, report_metrics(merged, title)


@flow(name="evaluate-run", log_prints=True)
def evaluate_run(grasps: str, profile: str = "tiny", out_dir: str | None = None) -> dict:
    """Evaluate `grasps` (a .parquet/.npz file or a folder of them); returns the aggregate metrics."""
    prof = load_profile(profile)
    grasp_path = Path(grasps).resolve()
    out = Path(out_dir) if out_dir else prof.run_dir / "evaluate" / grasp_path.stem
    results, agg = evaluate_stage(prof, grasp_path, out, f"evaluate {grasp_path.name}")
    print(f"results: {results}\n" + "\n".join(f"{k}: {v}" for k, v in agg.items()))
    return agg


evaluate = entry_flow(evaluate_run, "evaluate")


if __name__ == "__main__":
    run_cli("Evaluate a grasp file against a profile's object set", evaluate, prog="flows.evaluate")
