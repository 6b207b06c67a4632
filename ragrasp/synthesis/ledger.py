"""The attempt ledger: one object owning a run's counts, wall times and rejected attempts.

Why one object: the synthesizer's stages (and Stage I's generate -> evaluate loop) all need to
answer the same three questions -- how many attempts per grasp type, how many passed each stage,
why each failure failed -- and before the ledger existed every stage kept its own counters and
wrote its own timing line. A stage now only returns a candidate or a `Rejection`; the runner hands
that verdict to the ledger (`record`), so counts, rejections and timings cannot drift apart.

Rows are kept in the order they are recorded, so a ledger is deterministic whenever the run is.
Imports only numpy/pyarrow: stages and Stage I may depend on it, never the other way round.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

import pyarrow as pa

__all__ = ["REJECTION_COLUMNS", "Ledger", "Rejection"]

REJECTION_COLUMNS = ("scene_id", "type_id", "attempt", "stage", "reason")
_INT_COLUMNS = ("type_id", "attempt")


@dataclass(frozen=True)
class Rejection:
    """A stage's verdict that an attempt stops here; `stage` is filled in by the runner."""

    reason: str
    stage: str = ""


class Ledger:
    """Per grasp type: attempts and passes per stage; per stage (and per type and stage): wall time;
    per failure: one row.

    Per-type times say where a type's attempts spend the scene's time (the benchmark's funnel); a
    stage that serves every type at once (the batched evaluator) is shared out with `share`.

    `stages` fixes the stage names (and their order in `passed` / `seconds`); recording an
    unknown stage or type is a programming error and raises `KeyError` naming the known ones.
    """

    def __init__(self, scene_id: str, stages: Sequence[str]):
        self.scene_id = scene_id
        self.stages = tuple(stages)
        self.attempts: dict[int, int] = {}
        self.passed: dict[int, dict[str, int]] = {}
        self.seconds: dict[str, float] = dict.fromkeys(self.stages, 0.0)
        self.type_seconds: dict[int, dict[str, float]] = {}
        self.rows: list[tuple] = []

    def open_type(self, type_id: int, attempts: int) -> None:
        """Start counting `attempts` attempts of one grasp type (every stage at 0 passes)."""
        self.attempts[type_id] = attempts
        self.passed[type_id] = dict.fromkeys(self.stages, 0)
        self.type_seconds[type_id] = dict.fromkeys(self.stages, 0.0)

    def _check(self, type_id: int, stage: str) -> None:
        if stage not in self.seconds:
            raise KeyError(f"ledger {self.scene_id}: unknown stage {stage!r}; stages: {list(self.stages)}")
        if type_id not in self.passed:
            raise KeyError(f"ledger {self.scene_id}: type {type_id} was not opened; opened: {list(self.passed)}")

    def passes(self, type_id: int, stage: str, n: int = 1) -> None:
        """`n` attempts of `type_id` passed `stage`."""
        self._check(type_id, stage)
        self.passed[type_id][stage] += n

    def reject(self, type_id: int, attempt: int, stage: str, reason: str) -> None:
        """Attempt `attempt` of `type_id` stopped at `stage` for `reason` (one row)."""
        self._check(type_id, stage)
        self.rows.append((self.scene_id, int(type_id), int(attempt), stage, reason))

    def record(self, type_id: int, attempt: int, stage: str, verdict: object) -> bool:
        """Count a stage's verdict: a `Rejection` becomes a row, anything else a pass. True if it passed."""
        if isinstance(verdict, Rejection):
            self.reject(type_id, attempt, verdict.stage or stage, verdict.reason)
            return False
        self.passes(type_id, stage)
        return True

    @contextmanager
    def timed(self, stage: str, type_id: int | None = None) -> Iterator[None]:
        """Add the wall time of the `with` body to `stage` (and to `type_id`'s share of it)."""
        if type_id is not None:
            self._check(type_id, stage)
        elif stage not in self.seconds:
            raise KeyError(f"ledger {self.scene_id}: unknown stage {stage!r}; stages: {list(self.stages)}")
        t0 = time.perf_counter()
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            self.seconds[stage] += dt
            if type_id is not None:
                self.type_seconds[type_id][stage] += dt

    def share(self, stage: str, weights: Mapping[int, float]) -> None:
        """Split `stage`'s not yet attributed wall time over types in proportion to `weights` (e.g.
        the evaluator's simulation steps per type); zero weights attribute nothing."""
        total = sum(weights.values())
        if total <= 0:
            return
        for t in weights:
            self._check(t, stage)
        open_s = self.seconds[stage] - sum(ts[stage] for ts in self.type_seconds.values())
        for t, w in weights.items():
            self.type_seconds[t][stage] += open_s * w / total

    def rejection_table(self) -> pa.Table:
        """Every rejected attempt as a table with `REJECTION_COLUMNS`, in recording order."""
        return pa.table({name: pa.array([r[i] for r in self.rows],
                                        pa.int64() if name in _INT_COLUMNS else pa.string())
                         for i, name in enumerate(REJECTION_COLUMNS)})  # fmt: skip
