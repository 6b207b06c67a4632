"""A real `distributed` cluster on this machine for benchmarks: scheduler and workers as processes.

Why not `distributed.LocalCluster`: issue #23 asks for the multi-machine path measured as it runs
there -- a scheduler and worker processes started from the command line (``dask scheduler``,
``dask worker``), talking TCP -- only on loopback. The processes are this process's children,
ended (by their own pids) when the `with` block exits; the scheduler writes its address to a
scheduler file, which is also how workers on other machines would find it (a shared path).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["loopback_cluster"]


@contextmanager
def loopback_cluster(n_workers: int, timeout_s: float = 180.0) -> Iterator[str]:
    """Start ``dask scheduler`` + ``dask worker --nworkers n --nthreads 1`` on 127.0.0.1; yield the
    scheduler address once `n_workers` workers have registered."""
    from distributed import Client

    with tempfile.TemporaryDirectory(prefix="ragrasp-dask-") as tmp:
        sched_file = Path(tmp) / "scheduler.json"
        logs = [open(Path(tmp) / name, "w") for name in ("scheduler.log", "workers.log")]  # noqa: SIM115
        procs: list[subprocess.Popen] = []
        try:
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
                                           "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                                          stdout=logs[0], stderr=subprocess.STDOUT))  # fmt: skip
            address = _wait_for_address(sched_file, procs[0], timeout_s, Path(tmp) / "scheduler.log")
            procs.append(subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--nworkers", str(n_workers),
                                           "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                                           "--local-directory", tmp],
                                          stdout=logs[1], stderr=subprocess.STDOUT))  # fmt: skip
            with Client(address, timeout=timeout_s) as client:
                client.wait_for_workers(n_workers, timeout=timeout_s)
            yield address
        finally:
            for p in reversed(procs):
                p.terminate()
            for p in reversed(procs):
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
            for f in logs:
                f.close()


def _wait_for_address(sched_file: Path, proc: subprocess.Popen, timeout_s: float, log: Path) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if proc.poll() is not None:
            raise RuntimeError(f"dask scheduler exited ({proc.returncode}): {log.read_text()[-2000:]}")
        if sched_file.exists():
            try:
                return json.loads(sched_file.read_text())["address"]
            except (json.JSONDecodeError, KeyError):
                pass  # being written
        time.sleep(0.2)
    raise RuntimeError(f"dask scheduler did not write {sched_file} within {timeout_s:.0f} s")
