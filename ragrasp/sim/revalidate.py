"""Re-validation of peer grasps in our evaluator: a seeded sample, and agreement with the source.

Beside the simulator because it is a use of it (`evaluate_grasp_set`) that knows nothing about
file formats or the store: it takes a GraspSet and the source's own success flags (1 / 0, -1 =
none, e.g. grasps clipped on import). `ragrasp.dataset.importers.revalidate` reads imported shards
and calls it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from ragrasp.errors import GraspRecordError
from ragrasp.sim.grasp_set import GraspSet


@dataclass(frozen=True)
class Revalidation:
    """Our evaluator's verdict on a seeded sample, and its agreement with the source's own flags."""

    n_total: int
    n_sampled: int
    n_success: int
    n_flagged: int  # sampled grasps that carry a source success flag
    n_agree: int
    results: pa.Table  # evaluate_grasp_set output of the sample

    @property
    def agreement(self) -> float:
        return self.n_agree / self.n_flagged if self.n_flagged else float("nan")

    def line(self) -> str:
        agree = (f"agreement with the source's success flags {self.agreement:.1%} ({self.n_agree}/{self.n_flagged})"
                 if self.n_flagged else "no source success flags to compare")  # fmt: skip
        return (f"re-validated {self.n_sampled} of {self.n_total} grasps: {self.n_success} succeed in our "
                f"evaluator; {agree}")  # fmt: skip


def revalidate_grasps(grasps: GraspSet, lookup, source_success: np.ndarray, n: int = 20, seed: int = 0, *,
                      protocol=None, workers: int = 1, verbose: bool = True) -> Revalidation:  # fmt: skip
    """Evaluate a seeded sample of `n` grasps and compare with `source_success` (prints a line)."""
    from ragrasp.sim.evaluator import evaluate_grasp_set  # MuJoCo: only when a sample is run

    flags = np.asarray(source_success, np.int8).reshape(-1)
    if len(flags) != len(grasps):
        raise GraspRecordError(f"revalidate: {len(flags)} source flags for {len(grasps)} grasps")
    if not len(grasps):
        raise GraspRecordError("revalidate: no grasps to evaluate")
    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(grasps), size=min(n, len(grasps)), replace=False))
    table = evaluate_grasp_set(grasps.subset(idx), lookup, protocol, workers=workers)
    ours = np.asarray(table.column("success").to_pylist(), dtype=bool)
    flagged = flags[idx] >= 0
    agree = int((ours[flagged] == (flags[idx][flagged] == 1)).sum())
    out = Revalidation(len(grasps), len(idx), int(ours.sum()), int(flagged.sum()), agree, table)
    if verbose:
        print(out.line())
    return out
