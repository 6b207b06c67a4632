"""Progress people can see for a fan-out: a tqdm bar on the terminal, a Prefect progress artifact
(counts, rate and ETA in its description) in the UI, and one final summary line.

Why one helper: every long stage resolves a list of futures; doing it through `gather` gives them all
the same progress display without touching the library (``ragrasp/`` never imports Prefect).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

from prefect.artifacts import create_progress_artifact, update_progress_artifact
from prefect.futures import PrefectFuture, as_completed

__all__ = ["gather"]


def _key(text: str) -> str:
    return "-".join("".join(c if c.isalnum() else " " for c in text.lower()).split())[:100]


def _eta(done: int, total: int, elapsed: float) -> str:
    if not done:
        return "ETA ?"
    left = elapsed / done * (total - done)
    return f"ETA {left / 60:.1f} min" if left >= 90 else f"ETA {left:.0f} s"


def gather(futures: Sequence[PrefectFuture], title: str, unit: str = "tasks") -> list:
    """Results of ``futures`` in submission order, showing progress while they complete."""
    from tqdm.auto import tqdm

    futures = list(futures)
    n, t0 = len(futures), time.perf_counter()
    artifact = create_progress_artifact(progress=0.0 if n else 100.0, key=_key(title) + "-progress",
                                        description=f"{title}: 0/{n} {unit}")  # fmt: skip
    bar = tqdm(total=n, desc=title, unit=unit.rstrip("s") or "task", file=sys.stderr, dynamic_ncols=True)
    done = 0
    try:
        for _ in as_completed(futures):
            done += 1
            bar.update(1)
            elapsed = time.perf_counter() - t0
            update_progress_artifact(artifact_id=artifact, progress=100.0 * done / n,
                                     description=f"{title}: {done}/{n} {unit}, {elapsed:.0f} s elapsed, "
                                                 f"{_eta(done, n, elapsed)}")  # fmt: skip
    finally:
        bar.close()
    results = [f.result() for f in futures]
    elapsed = time.perf_counter() - t0
    print(f"{title}: {n} {unit} done in {elapsed:.1f} s ({elapsed / max(n, 1):.2f} s each)")
    return results
