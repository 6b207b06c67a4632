"""Bootstrap intervals over *objects* for the aggregate metrics (paper tables with 95 % CIs).

Why objects and not grasps: the grasps of one object are strongly correlated (same geometry, same
conditioning), so resampling grasps would give intervals far too narrow. Each bootstrap replicate
draws held-out objects with replacement and recomputes the metric on all grasps of the drawn objects
(a cluster bootstrap); the percentile interval is reported. Seeded, so a table is reproducible.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyarrow as pa

from ragrasp.sim.metrics import diversity

__all__ = ["METRICS", "metric_intervals", "object_bootstrap", "paired_difference"]

MetricFn = Callable[[pa.Table], float]


def _object_rows(results: pa.Table) -> tuple[list[str], list[np.ndarray]]:
    objects = np.asarray(results.column("object_id").to_pylist())
    names = sorted(set(objects.tolist()))
    return names, [np.flatnonzero(objects == o) for o in names]


def object_bootstrap(results: pa.Table, metric: MetricFn, *, n_boot: int = 1000, seed: int = 0,
                     level: float = 0.95) -> tuple[float, float, float]:  # fmt: skip
    """(point estimate, low, high) of ``metric`` with a percentile interval over resampled objects.

    NaN replicates (e.g. D on a replicate with < 2 grasps) are dropped; all-NaN gives NaN bounds."""
    point = float(metric(results))
    names, rows = _object_rows(results)
    if len(names) < 2:
        return point, float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    reps = np.empty(n_boot)
    for b in range(n_boot):
        pick = rng.integers(len(names), size=len(names))
        reps[b] = metric(results.take(np.concatenate([rows[k] for k in pick])))
    reps = reps[np.isfinite(reps)]
    if len(reps) == 0:
        return point, float("nan"), float("nan")
    alpha = (1.0 - level) / 2.0
    return point, float(np.quantile(reps, alpha)), float(np.quantile(reps, 1.0 - alpha))


def _gsr(t: pa.Table) -> float:
    return 100.0 * float(np.mean(t.column("success").to_numpy(zero_copy_only=False))) if t.num_rows else float("nan")


def _osr(t: pa.Table) -> float:
    scenes = np.asarray(t.column("scene_id").to_pylist())
    ok = t.column("success").to_numpy(zero_copy_only=False).astype(bool)
    return 100.0 * len(np.unique(scenes[ok])) / len(np.unique(scenes)) if t.num_rows else float("nan")


def _mean_mm(column: str) -> MetricFn:
    return lambda t: 1000.0 * float(np.mean(t.column(column).to_numpy(zero_copy_only=False))) if t.num_rows else float("nan")


def _d(t: pa.Table) -> float:
    return 100.0 * float(diversity(np.asarray(t.column("grasp").to_pylist()))[0])


#: The paper's pooled metrics (the definitions of `ragrasp.sim.metrics.aggregate`, computed one at a
#: time so a bootstrap replicate pays only for its metric): rates in %, distances in mm, D in %.
METRICS: dict[str, MetricFn] = {"gsr": _gsr, "osr": _osr, "cdc_mm": _mean_mm("cdc"), "pd_mm": _mean_mm("pd"),
                                "spd_mm": _mean_mm("spd"), "d": _d}  # fmt: skip


def metric_intervals(results: pa.Table, *, n_boot: int = 1000, seed: int = 0,
                     metrics: dict[str, MetricFn] | None = None) -> dict[str, float]:  # fmt: skip
    """{name, name_lo, name_hi} for every metric (GSR, OSR, CDC, PD, SPD, D by default)."""
    out: dict[str, float] = {}
    for name, fn in (metrics or METRICS).items():
        out[name], out[f"{name}_lo"], out[f"{name}_hi"] = object_bootstrap(results, fn, n_boot=n_boot, seed=seed)
    return out


def paired_difference(a: pa.Table, b: pa.Table, *, n_boot: int = 2000, seed: int = 0,
                      level: float = 0.95) -> dict[str, float]:  # fmt: skip
    """Per-object GSR difference a - b (percentage points) over the objects both tables share:
    mean difference and its bootstrap interval (objects resampled, pairs kept together)."""

    def per_object(t: pa.Table) -> dict[str, float]:
        names, rows = _object_rows(t)
        ok = t.column("success").to_numpy(zero_copy_only=False).astype(float)
        return {o: 100.0 * ok[r].mean() for o, r in zip(names, rows)}

    pa_, pb = per_object(a), per_object(b)
    common = sorted(set(pa_) & set(pb))
    if not common:
        raise ValueError("paired_difference: the two result tables share no object")
    diff = np.array([pa_[o] - pb[o] for o in common])
    rng = np.random.default_rng(seed)
    reps = np.array([diff[rng.integers(len(diff), size=len(diff))].mean() for _ in range(n_boot)])
    alpha = (1.0 - level) / 2.0
    return {"mean": float(diff.mean()), "lo": float(np.quantile(reps, alpha)), "hi": float(np.quantile(reps, 1 - alpha)),
            "n_objects": len(common)}  # fmt: skip
