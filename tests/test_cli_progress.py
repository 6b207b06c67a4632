"""`ragrasp evaluate` progress (tqdm on a terminal's stderr, off with --quiet or when piped) and its
summary line; the evaluator's progress hook; `ragrasp pipeline` runner flags reaching the flow."""

from __future__ import annotations

import argparse
import io
import re
import sys
from concurrent.futures import ThreadPoolExecutor

import pyarrow.parquet as pq
import pytest

from ragrasp import cli
from ragrasp.cli import main

SUMMARY = re.compile(r"^evaluated 4 grasps: GSR \d+\.\d% \([0-4]/4\), wall \d+\.\d s; per-grasp results -> (\S+)$")


class _Terminal(io.StringIO):
    """A stderr that says it is a terminal (tqdm then draws its bar into it)."""

    def isatty(self) -> bool:
        return True


def test_evaluate_progress_and_summary_leave_the_results_unchanged(tmp_path, tiny_profile_yaml, capsys, monkeypatch):
    grasps = tmp_path / "g.parquet"
    assert main(["heuristic-grasps", "--profile", str(tiny_profile_yaml), "-o", str(grasps)]) == 0
    capsys.readouterr()

    piped = tmp_path / "piped.parquet"  # stderr is captured, not a terminal: no bar
    main(["evaluate", str(grasps), "--profile", str(tiny_profile_yaml), "-o", str(piped), "--workers", "1"])
    cap = capsys.readouterr()
    last = cap.out.strip().splitlines()[-1]
    assert SUMMARY.match(last) and SUMMARY.match(last).group(1) == str(piped), last
    assert "grasp/s" not in cap.err and "4/4" not in cap.err

    term = _Terminal()
    monkeypatch.setattr(sys, "stderr", term)
    shown = tmp_path / "shown.parquet"
    assert main(["evaluate", str(grasps), "--profile", str(tiny_profile_yaml), "-o", str(shown), "--workers", "1"]) == 0
    bar = term.getvalue()
    assert "evaluate" in bar and "4/4" in bar and "<" in bar  # description, counts, elapsed<ETA
    assert SUMMARY.match(capsys.readouterr().out.strip().splitlines()[-1])

    quiet_term = _Terminal()
    monkeypatch.setattr(sys, "stderr", quiet_term)
    quiet = tmp_path / "quiet.parquet"
    assert main(["evaluate", str(grasps), "--profile", str(tiny_profile_yaml), "-o", str(quiet), "--workers", "1",
                 "--quiet"]) == 0
    assert quiet_term.getvalue() == ""
    assert SUMMARY.match(capsys.readouterr().out.strip().splitlines()[-1])

    a, b, c = (pq.read_table(p) for p in (piped, shown, quiet))
    assert a.num_rows == 4 and a.equals(b) and a.equals(c)
    assert a.schema.metadata[b"protocol_hash"] == b.schema.metadata[b"protocol_hash"]


def test_evaluator_progress_counts_every_grasp_once(tiny_profile_yaml):
    from ragrasp.config import load_profile
    from ragrasp.objects.library import build_object_set
    from ragrasp.sim.evaluator import evaluate_grasp_set
    from ragrasp.sim.grasp_set import GraspSet
    from ragrasp.synthesis.heuristic import power_grasps

    prof = load_profile(tiny_profile_yaml)
    objects = build_object_set(prof.objects)
    grasps = GraspSet.concatenate([power_grasps(a, 2, seed=k) for k, a in enumerate(objects)])
    serial_counts: list[int] = []
    serial = evaluate_grasp_set(grasps, objects.get, workers=1, progress=serial_counts.append)
    assert serial_counts == [1] * len(grasps)  # in-process: one call per grasp
    pooled_counts: list[int] = []
    with ThreadPoolExecutor(2) as pool:  # a real Executor: the path worker processes take, chunk by chunk
        pooled = evaluate_grasp_set(grasps, objects.get, workers=2, chunks_per_worker=1, executor=pool,
                                    progress=pooled_counts.append)  # fmt: skip
    assert sorted(pooled_counts) == [2, 2] and sum(pooled_counts) == len(grasps)
    assert pooled.equals(serial) and evaluate_grasp_set(grasps, objects.get, workers=1).equals(serial)


def test_pipeline_help_lists_the_runner_flags(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["pipeline", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--runner {process,dask}" in out and "--dask-address ADDR" in out and "--profile" in out


def test_pipeline_passes_runner_flags_the_flow_accepts(monkeypatch):
    from flows.runners import add_runner_args

    calls: list[list[str]] = []

    def fake_call(argv):
        calls.append(list(argv))
        return 3

    monkeypatch.setattr(cli.subprocess, "call", fake_call)
    assert main(["pipeline", "--profile", "demo", "--runner", "dask", "--dask-address", "tcp://10.0.0.2:8786"]) == 3
    assert main(["pipeline", "--profile", "tiny"]) == 3
    (with_flags, plain) = calls
    assert with_flags[:3] == [sys.executable, "-m", "flows.full_pipeline"]
    assert with_flags[3:] == ["--profile", "demo", "--runner", "dask", "--dask-address", "tcp://10.0.0.2:8786"]
    assert plain[3:] == ["--profile", "tiny"]  # unset flags are left to the profile's execution section
    # the flow's own parser (as flows/full_pipeline.py builds it) takes exactly these arguments
    flow_ap = argparse.ArgumentParser()
    flow_ap.add_argument("--profile", default="tiny")
    add_runner_args(flow_ap)
    parsed = flow_ap.parse_args(with_flags[3:])
    assert (parsed.profile, parsed.runner, parsed.dask_address) == ("demo", "dask", "tcp://10.0.0.2:8786")
    assert flow_ap.parse_args(plain[3:]).runner is None
