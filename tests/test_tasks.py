"""Tasks through `.fn` (no server) and flows under one Prefect test harness."""

import os
import subprocess
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from prefect.task_runners import ThreadPoolTaskRunner

from ragrasp.config import load_profile
from ragrasp.perception.store import list_scenes
from tasks.evaluation import evaluate_chunk, merge_results
from tasks.grasps import builtin_grasps
from tasks.objects import build_objects
from tasks.perception import render_views

ROOT = Path(__file__).resolve().parents[1]


def test_task_functions_chain(tmp_path, tiny_profile_yaml):
    prof = load_profile(tiny_profile_yaml)
    manifest, scenes = build_objects.fn(prof.objects, tmp_path / "m.parquet")
    assert pq.read_table(manifest).num_rows == 2 and len(scenes) == 2
    done = render_views.fn(prof.objects, scenes, prof.perception, tmp_path / "pc")
    assert len(done) == 2 and sorted(list_scenes(tmp_path / "pc")) == sorted(scenes)
    grasps = builtin_grasps.fn(prof.objects, scenes, prof.builtin_grasps, tmp_path / "g.parquet")
    parts = [evaluate_chunk.fn(grasps, a, a + 2, prof.objects, prof.evaluation.protocol, tmp_path / f"r{a}.parquet")
             for a in (0, 2)]  # fmt: skip
    merged = pq.read_table(merge_results.fn(parts, tmp_path / "all.parquet"))
    assert merged.num_rows == 4 and merged.schema.metadata[b"protocol_hash"]


@pytest.mark.slow
def test_evaluate_flow_runs_and_second_run_is_cached(prefect_harness, tmp_path, tiny_profile_yaml):
    from flows.evaluate import evaluate
    from ragrasp.cli import main

    grasps = tmp_path / "g.parquet"
    main(["heuristic-grasps", "--profile", str(tiny_profile_yaml), "-o", str(grasps)])
    flow = evaluate.with_options(task_runner=ThreadPoolTaskRunner(max_workers=2))
    first = flow(str(grasps), str(tiny_profile_yaml), str(tmp_path / "out"))
    chunks = sorted((tmp_path / "out" / "chunks").glob("*.parquet"))
    assert len(chunks) == 2 and first["n_grasps"] == 4
    stamps = [p.stat().st_mtime_ns for p in chunks]
    second = flow(str(grasps), str(tiny_profile_yaml), str(tmp_path / "out"))
    assert second == first
    assert [p.stat().st_mtime_ns for p in chunks] == stamps  # served from the cache, not re-run


@pytest.mark.server
@pytest.mark.slow
def test_deployment_runs_through_real_server_and_worker(tmp_path, tiny_profile_yaml):
    """scripts/prefect_local.sh: server -> pool -> deploy -> `deployment run evaluate/evaluate` -> worker."""
    from ragrasp.cli import main

    grasps = tmp_path / "g.parquet"
    main(["heuristic-grasps", "--profile", str(tiny_profile_yaml), "-o", str(grasps)])
    env = dict(os.environ, PREFECT_HOME=str(tmp_path / "home"), PREFECT_PORT="4281", RAGRASP_LOGS=str(tmp_path / "logs"))
    env.pop("PREFECT_API_URL", None)
    script = str(ROOT / "scripts" / "prefect_local.sh")
    run = lambda *a, **k: subprocess.run(["bash", script, *a], env=env, capture_output=True, text=True, timeout=300, **k)  # noqa: E731
    try:
        up = run("up")
        assert up.returncode == 0, up.stdout + up.stderr
        assert "evaluate/evaluate" in up.stdout
        out = run("run", "evaluate/evaluate", "-p", f"grasps={grasps}", "-p", f"profile={tiny_profile_yaml}",
                  "-p", f"out_dir={tmp_path / 'dep'}", "--watch", "--watch-timeout", "240")  # fmt: skip
        assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
        assert pq.read_table(tmp_path / "dep" / "results.parquet").num_rows == 4
        again = run("up")  # idempotent: everything already there
        assert again.returncode == 0 and "already" in again.stdout
    finally:
        run("down")
