"""Table 2 (type-conditioned results per selector) and Fig. 6 (GSR and D against τ).

Inputs are per-grasp evaluation tables as produced by ``ragrasp.models.evaluation.evaluate_store``
(columns ``scene_id, object_id, success, grasp, type_id, pd, spd, cdc, ...``), one per selector or
per τ. Intervals are 95 % percentile bootstraps over *objects* (`ragrasp.sim.intervals`); rates and
D are in %, distances in mm, as in the paper. "Types / object" is the mean number of distinct
``type_id`` values among an object's grasps (all its scales pooled), with the same bootstrap.
Every file is written atomically. Each metric is `ragrasp.sim.intervals.object_bootstrap` with
the same seed, so all metrics of a row see the same object resamples.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyarrow as pa

from ragrasp.atomic import write_parquet, write_text
from ragrasp.plotting import pyplot, save_png
from ragrasp.sim.intervals import METRICS, object_bootstrap

__all__ = [
    "TABLE2_METRICS",
    "fig6_table",
    "table2",
    "table2_markdown",
    "types_per_object",
    "write_fig6",
    "write_table2",
]

REQUIRED = ("scene_id", "object_id", "success", "grasp", "type_id", "pd", "spd", "cdc")

#: (key, header, higher is better) in the paper's column order, then our extra column.
TABLE2_METRICS: tuple[tuple[str, str, bool], ...] = (
    ("gsr", "GSR ↑", True), ("osr", "OSR ↑", True), ("cdc_mm", "CDC ↓", False), ("pd_mm", "PD ↓", False),
    ("spd_mm", "SPD ↓", False), ("d", "D ↓", False), ("types_per_object", "types / object ↑", True),
)  # fmt: skip


def types_per_object(results: pa.Table) -> float:
    """Mean number of distinct grasp types per object (NaN for an empty table)."""
    if results.num_rows == 0:
        return float("nan")
    objs = np.asarray(results.column("object_id").to_pylist())
    tids = results.column("type_id").to_numpy(zero_copy_only=False)
    pairs = {(o, int(t)) for o, t in zip(objs, tids)}
    return len(pairs) / len(set(objs.tolist()))


def _check(results: pa.Table, name: str) -> None:
    missing = [c for c in REQUIRED if c not in results.column_names]
    if missing:
        raise ValueError(f"results of {name!r}: missing column(s) {missing}; expected evaluate_store's columns "
                         f"({', '.join(REQUIRED)})")  # fmt: skip
    if results.num_rows == 0:
        raise ValueError(f"results of {name!r}: no grasps")


def _row(results: pa.Table, n_boot: int, seed: int) -> dict[str, float]:
    out: dict[str, float] = {"n_objects": len(set(results.column("object_id").to_pylist())),
                             "n_scenes": len(set(results.column("scene_id").to_pylist())), "n_grasps": results.num_rows}  # fmt: skip
    for key, fn in {**METRICS, "types_per_object": types_per_object}.items():
        out[key], out[f"{key}_lo"], out[f"{key}_hi"] = object_bootstrap(results, fn, n_boot=n_boot, seed=seed)
    return out


def table2(results: Mapping[str, pa.Table], *, n_boot: int = 1000, seed: int = 0) -> pa.Table:
    """One row per selector (insertion order): counts, every metric with ``_lo`` / ``_hi`` bounds."""
    if not results:
        raise ValueError("table2: no selector results given")
    rows = []
    for name, res in results.items():
        _check(res, name)
        rows.append({"method": str(name), **_row(res, n_boot, seed)})
    return pa.Table.from_pylist(rows)


def _cell(r: dict, key: str) -> str:
    v, lo, hi = r[key], r[f"{key}_lo"], r[f"{key}_hi"]
    if v is None or not np.isfinite(v):
        return "–"
    digits = 2 if key in ("spd_mm", "types_per_object") else 1
    if lo is None or not np.isfinite(lo):
        return f"{v:.{digits}f}"
    return f"{v:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def table2_markdown(table: pa.Table, title: str = "Type-conditioned results (Table 2)") -> str:
    """The paper's Table 2 shape (Method, GSR, OSR, CDC, PD, SPD, D) plus types / object; 95 % CIs."""
    head = ["Method", *[h for _, h, _ in TABLE2_METRICS], "objects", "grasps"]
    lines = [f"### {title}", "", "GSR, OSR, D in %; CDC, PD, SPD in mm; [95 % bootstrap interval over objects].", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]  # fmt: skip
    for r in table.to_pylist():
        cells = [r["method"], *[_cell(r, k) for k, _, _ in TABLE2_METRICS], str(r["n_objects"]), str(r["n_grasps"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_table2(results: Mapping[str, pa.Table], out_dir: str | os.PathLike, *, name: str = "table2",
                 n_boot: int = 1000, seed: int = 0) -> tuple[Path, Path]:  # fmt: skip
    """``<name>.parquet`` and ``<name>.md`` in ``out_dir``."""
    out_dir = Path(out_dir)
    table = table2(results, n_boot=n_boot, seed=seed)
    return write_parquet(table, out_dir / f"{name}.parquet"), write_text(table2_markdown(table), out_dir / f"{name}.md")


def fig6_table(results_by_tau: Mapping[float, pa.Table], *, n_boot: int = 1000, seed: int = 0) -> pa.Table:
    """One row per τ (ascending): GSR, D, types / object with bounds, and the other Table-2 metrics."""
    if not results_by_tau:
        raise ValueError("fig6_table: no τ results given")
    rows = []
    for tau in sorted(results_by_tau, key=float):
        res = results_by_tau[tau]
        _check(res, f"tau={tau}")
        rows.append({"tau": float(tau), **_row(res, n_boot, seed)})
    return pa.Table.from_pylist(rows)


def write_fig6(results_by_tau: Mapping[float, pa.Table], out_dir: str | os.PathLike, *, name: str = "fig6",
               references: Mapping[str, pa.Table] | None = None, n_boot: int = 1000, seed: int = 0,
               ) -> tuple[Path, Path]:  # fmt: skip
    """``<name>.parquet`` (the `fig6_table`) and ``<name>.png``: GSR (left axis) and D (right axis)
    against τ with 95 % intervals; ``references`` (e.g. {"single": ..., "random": ...}) add
    horizontal GSR / D lines."""
    out_dir = Path(out_dir)
    table = fig6_table(results_by_tau, n_boot=n_boot, seed=seed)
    pq_path = write_parquet(table, out_dir / f"{name}.parquet")
    with pyplot() as plt:
        t = table.to_pydict()
        tau = np.asarray(t["tau"])
        fig, ax1 = plt.subplots(figsize=(6.5, 4))
        ax2 = ax1.twinx()
        for ax, key, color, label in ((ax1, "gsr", "tab:blue", "GSR % ↑"), (ax2, "d", "tab:red", "D % ↓")):
            v, lo, hi = (np.asarray(t[k], dtype=float) for k in (key, f"{key}_lo", f"{key}_hi"))
            ax.errorbar(tau, v, yerr=[np.nan_to_num(v - lo), np.nan_to_num(hi - v)], color=color, marker="o", capsize=3,
                        label=label)  # fmt: skip
            ax.set_ylabel(label, color=color)
        styles = iter(("--", ":", "-."))
        for ref_name, res in (references or {}).items():
            _check(res, ref_name)
            style = next(styles, "--")
            ax1.axhline(METRICS["gsr"](res), color="tab:blue", ls=style, lw=1, label=f"{ref_name} GSR")
            ax2.axhline(METRICS["d"](res), color="tab:red", ls=style, lw=1, label=f"{ref_name} D")
        ax1.set_xlabel("threshold τ")
        ax1.set_title("DAS threshold ablation (Fig. 6)")
        h1, l1 = ax1.get_legend_handles_labels()
        h2, l2 = ax2.get_legend_handles_labels()
        ax1.legend(h1 + h2, l1 + l2, fontsize=7, loc="best")
        fig.tight_layout()
        png = out_dir / f"{name}.png"
        save_png(plt, fig, png, dpi=100)
    return pq_path, png
