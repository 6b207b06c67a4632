"""Wall time per stage of every pipeline run, kept in ``<run_dir>/timings.json`` (a list of runs).

Why a history and not one record: a resumed or fully cached run takes seconds per stage; keeping
each run's record (with its start time and code commit) lets the report show the from-empty run next
to later cached ones instead of overwriting it. A run's record is written after *every* stage
(``complete: false`` until `StageClock.save`), so a run that dies keeps the stages it finished and
the cost of an interrupted from-empty run is not lost when its resumed rerun is the one that ends.

Core utilisation (issue #23): each stage also records the CPU seconds its run's process tree spent
(`tree_cpu_seconds`: this process, its live descendants -- the task runner's pool workers and their
evaluation pools -- and every descendant already reaped), and the record keeps the usable core
count, so `utilisation` = CPU seconds / (wall seconds x cores) says how much of the machine a stage
kept busy (1.0: every core all the time; 0.5 on 2 cores: one core idle on average). Work on a remote
Dask cluster is not in this process tree, so there the figure covers the local side only.

Machine (issue #34, item 5): each record also keeps `ragrasp.provenance.machine_provenance` (CPU model
and vector flags, BLAS library / kernel / threads, torch's CPU capability and threads), so a figure
that differs on another machine can be traced to the machine it came from.
"""

from __future__ import annotations

import json
import os
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

from ragrasp.atomic import write_text

__all__ = ["StageClock", "from_empty_minutes", "git_commit", "read_timings", "tree_cpu_seconds", "usable_cores",
           "utilisation"]

FILE = "timings.json"


def git_commit(path: str | os.PathLike | None = None) -> str:
    """The checkout's HEAD commit (+ '-dirty' with uncommitted changes), or 'unknown'."""
    from ragrasp.provenance import git_head

    head = git_head(Path(path or Path(__file__).resolve().parents[2]), short=12)
    return "unknown" if head is None else head[0] + ("-dirty" if head[1] else "")


def read_timings(run_dir: str | os.PathLike) -> list[dict]:
    path = Path(run_dir) / FILE
    return json.loads(path.read_text()) if path.exists() else []


def from_empty_minutes(runs: list[dict]) -> float:
    """Wall time from empty storage to the first completed run: the first complete record plus every
    interrupted record before it (each resumed where the last stopped). NaN with no complete run."""
    total = 0.0
    for r in runs:
        total += r["total_s"]
        if r.get("complete", True):  # records written before this field existed were complete
            return round(total / 60.0, 2)
    return float("nan")


def usable_cores() -> int:
    """Cores this process may run on (its affinity mask where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - macOS / Windows
        return os.cpu_count() or 1


def tree_cpu_seconds() -> float:
    """User + system CPU seconds of this process and all its descendants so far.

    Live processes count their own times; a reaped descendant's times are in its parent's
    ``children_*`` fields (the kernel adds them when it is waited for), so nothing counts twice.
    A process that ends between listing and reading is skipped (its time reappears, reaped, later)."""
    import psutil

    me = psutil.Process()
    total = 0.0
    for proc in [me, *me.children(recursive=True)]:
        try:
            t = proc.cpu_times()
        except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess):
            continue
        total += t.user + t.system + t.children_user + t.children_system
    return total


def utilisation(record: dict) -> dict[str, float]:
    """Per stage of one timings record: CPU seconds / (wall seconds x cores); {} for old records."""
    cpu, cores = record.get("stages_cpu_s", {}), record.get("cores")
    if not cores:
        return {}
    return {s: round(cpu[s] / (w * cores), 3) for s, w in record["stages_s"].items() if s in cpu and w > 0}


def _machine() -> dict:
    """`ragrasp.provenance.machine_provenance`, or the reason it could not be read (a report must not fail on it)."""
    from ragrasp.provenance import machine_provenance

    try:
        return machine_provenance()
    except Exception as exc:  # noqa: BLE001 - provenance is best effort, the run is not
        return {"error": f"{type(exc).__name__}: {exc}"}


class StageClock:
    """Times named stages of one run; `save` appends this run to the run directory's history."""

    def __init__(self, run_dir: str | os.PathLike, profile: str):
        self.run_dir, self.profile = Path(run_dir), profile
        self.started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        self.commit = git_commit()
        self.stages: dict[str, float] = {}
        self.cpu: dict[str, float] = {}  # CPU seconds of the process tree per stage
        self.cores = usable_cores()
        self.run_id = uuid.uuid4().hex[:12]  # this run's record, rewritten after each stage
        self.machine = _machine()
        self._t0 = time.perf_counter()

    @contextmanager
    def stage(self, name: str):
        t0, c0 = time.perf_counter(), tree_cpu_seconds()
        try:
            yield
        finally:
            self.stages[name] = round(time.perf_counter() - t0, 2)
            self.cpu[name] = round(tree_cpu_seconds() - c0, 2)
            self._write(complete=False)

    def record(self, complete: bool = True) -> dict:
        return {"profile": self.profile, "started": self.started, "commit": self.commit, "stages_s": dict(self.stages),
                "stages_cpu_s": dict(self.cpu), "cores": self.cores,
                "total_s": round(time.perf_counter() - self._t0, 2), "complete": complete, "run_id": self.run_id,
                "machine": self.machine}  # fmt: skip

    def save(self) -> Path:
        """This run's final record (``complete: true``)."""
        return self._write(complete=True)

    def _write(self, complete: bool) -> Path:
        """Append this run's record, or replace the one it wrote after its previous stage."""
        history = [r for r in read_timings(self.run_dir) if r.get("run_id") != self.run_id]
        self.run_dir.mkdir(parents=True, exist_ok=True)
        return write_text(json.dumps(history + [self.record(complete)], indent=1), self.run_dir / FILE)
