"""`python -m flows.full_pipeline` starts reliably without a running server, also on a busy machine.

The bug: Prefect's temporary server gets 20 s to answer; under load a fresh one needs longer and the
entry point died before its first stage. Here the user-visible default is made hopeless on purpose
(``PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS=1``: no server starts in 1 s) and CPU burners
load every core: `flows.api.ensure_api` must still bring the API up and a flow must run on it (one
temporary server per process). The control, a flow call without `ensure_api` under the same setting,
times out, which is what the entry point did before. The temporary servers use the session test
harness's database (already migrated), so the test pays a server start, not the migrations.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

WITH_HELPER = """
from flows.api import ensure_api
print("API:", ensure_api(timeout_s=240), flush=True)
from prefect import flow
@flow
def hello() -> int:
    return 42
print("FLOW:", hello(), flush=True)
"""

WITHOUT_HELPER = """
from prefect import flow
@flow
def hello() -> int:
    return 42
print("FLOW:", hello(), flush=True)
"""


def _env(home: Path, db_url: str | None = None) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_API_")}
    env.update(PREFECT_HOME=str(home), PREFECT_SERVER_EPHEMERAL_ENABLED="true",
               PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="1", PREFECT_SERVER_ANALYTICS_ENABLED="false",
               DO_NOT_TRACK="1", PYTHONPATH=str(ROOT) + os.pathsep + env.get("PYTHONPATH", ""))  # fmt: skip
    if db_url:
        env["PREFECT_SERVER_DATABASE_CONNECTION_URL"] = db_url
    return env


def _run(argv: list[str], env: dict, timeout: float) -> subprocess.CompletedProcess:
    """Run in its own process group and kill the whole group on a timeout (a temporary server is a
    child process that would otherwise outlive its parent)."""
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)  # fmt: skip
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, err = proc.communicate()
        raise AssertionError(f"timed out after {timeout} s: {err[-2000:]}") from None
    return subprocess.CompletedProcess(argv, proc.returncode, out, err)


def _burners(n: int, seconds: float) -> list[subprocess.Popen]:
    """``n`` busy-looping processes that stop by themselves after ``seconds`` (bounded even if we die)."""
    code = f"import time\nend = time.time() + {seconds}\nwhile time.time() < end: pass\n"
    return [subprocess.Popen([sys.executable, "-c", code]) for _ in range(n)]


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.kill()
        p.wait()


def test_entry_point_api_starts_under_load(tmp_path, prefect_harness):
    from prefect.settings import PREFECT_SERVER_DATABASE_CONNECTION_URL

    env = _env(tmp_path / "prefect-home", PREFECT_SERVER_DATABASE_CONNECTION_URL.value())
    burn = _burners(max(2, os.cpu_count() or 2), seconds=240)
    try:
        t0 = time.perf_counter()
        ok = _run([sys.executable, "-c", WITH_HELPER], env, timeout=240)
        started_s = time.perf_counter() - t0
        bad = _run([sys.executable, "-c", WITHOUT_HELPER], env, timeout=120)
    finally:
        _stop(burn)
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert "API: temporary server http://127.0.0.1:" in ok.stdout and "FLOW: 42" in ok.stdout, (ok.stdout, started_s)
    assert ok.stderr.count("Starting temporary server") == 1  # the flow reused the server ensure_api started
    assert bad.returncode != 0 and "Timed out while attempting to connect to ephemeral Prefect API server" in bad.stderr


@pytest.mark.parametrize("entry", [
    ["flows.full_pipeline"], ["flows.stage0"], ["flows.learning"], ["flows.gai", "stage1"], ["flows.das"],
    ["flows.evaluate", "--grasps", "g.parquet"], ["flows.testset", "--out", "summary.json"],
])  # fmt: skip
def test_every_flow_entry_point_refuses_a_bad_profile_in_one_line_before_prefect(tmp_path, entry):
    env = _env(tmp_path / "prefect-home")
    # every profile case is in tests/test_profiles.py; here: each entry point's own handling of one
    proc = _run([sys.executable, "-m", *entry, "--profile", "../../prefect"], env, timeout=180)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"{entry[0]}: error: ") and "not a built-in profile name" in lines[0]
    assert "temporary server" not in proc.stdout + proc.stderr
    assert not (tmp_path / "prefect-home" / "prefect.db").exists()
