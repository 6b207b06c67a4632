"""Progress of one long task body (training) that people can see where no terminal shows a tqdm bar:
log lines in the task's Prefect log, a progress artifact updated in the UI, one final summary line.

Why here and not in the library: ``ragrasp/`` never imports Prefect, so the training loop only calls
an ``on_step(row, max_iter)`` hook (`ragrasp.models.fit.fit`) and this object turns it into logs and
artifacts. Outside a Prefect task run (``task.fn(...)``, a test) it logs to ``ragrasp.progress``
and creates no artifact.
"""

from __future__ import annotations

import logging
import math
import time

__all__ = ["TrainingProgress", "artifact_key"]


def artifact_key(text: str) -> str:
    """A Prefect artifact key (lowercase letters, digits and dashes) from free text."""
    return "-".join("".join(c if c.isalnum() else " " for c in text.lower()).split())[:100]


def _logger() -> logging.Logger | logging.LoggerAdapter:
    from prefect.exceptions import MissingContextError
    from prefect.logging import get_run_logger

    try:
        return get_run_logger()
    except MissingContextError:
        return logging.getLogger("ragrasp.progress")


def _in_task_run() -> bool:
    from prefect.context import TaskRunContext

    return TaskRunContext.get() is not None


def _duration(seconds: float) -> str:
    return f"{seconds / 60:.1f} min" if seconds >= 90 else f"{seconds:.0f} s"


class TrainingProgress:
    """``on_step`` hook: a line every ~``1/parts`` of ``max_iter`` (step/max_iter, loss, ETA) and at
    the last step; a progress artifact ``<key>-progress`` with the same text; `summary()` at the end.

    The ETA is measured on this call's own steps (a resumed run does not count the earlier ones)."""

    def __init__(self, title: str, parts: int = 10, artifacts: bool | None = None) -> None:
        self.title, self.parts = title, max(int(parts), 1)
        self.artifacts = _in_task_run() if artifacts is None else artifacts
        self.log = _logger()
        self.first_step: int | None = None
        self.last: dict | None = None
        self.max_iter = 0
        self.artifact_id = None
        self._marks: set[int] = set()
        self._t0 = 0.0

    def _start(self, row: dict, max_iter: int) -> None:
        self.first_step, self.max_iter, self._t0 = int(row["step"]), max_iter, time.perf_counter()
        self._marks = {math.ceil(max_iter * k / self.parts) for k in range(1, self.parts + 1)}
        if self.artifacts:
            from prefect.artifacts import create_progress_artifact

            self.artifact_id = create_progress_artifact(
                progress=100.0 * self.first_step / max(max_iter, 1), key=artifact_key(self.title) + "-progress",
                description=f"{self.title}: step {self.first_step}/{max_iter}")  # fmt: skip

    def __call__(self, row: dict, max_iter: int) -> None:
        if self.first_step is None:
            self._start(row, max_iter)
        self.last = row
        done = int(row["step"]) + 1
        if done not in self._marks:
            return
        elapsed = time.perf_counter() - self._t0
        ran = done - self.first_step
        eta = elapsed / ran * (max_iter - done) if ran else float("nan")
        text = (f"{self.title}: step {done}/{max_iter} ({100 * done / max_iter:.0f} %), loss {row['loss']:.4f}, "
                f"{_duration(elapsed)} elapsed, ETA {_duration(eta) if eta == eta else '?'}")  # fmt: skip
        self.log.info(text)
        if self.artifact_id is not None:
            from prefect.artifacts import update_progress_artifact

            update_progress_artifact(artifact_id=self.artifact_id, progress=100.0 * done / max_iter, description=text)

    def summary(self, extra: str = "") -> str:
        """One line: steps run by this call, wall time, final loss (or 'already trained')."""
        if self.last is None:
            line = f"{self.title}: already trained (nothing to run){extra}"
        else:
            done = int(self.last["step"]) + 1
            line = (f"{self.title}: {done - self.first_step} steps in {_duration(time.perf_counter() - self._t0)} "
                    f"(now {done}/{self.max_iter}, resumed from {self.first_step}), final loss "
                    f"{self.last['loss']:.4f}{extra}")  # fmt: skip
        self.log.info(line)
        return line
