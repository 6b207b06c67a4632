"""Why DAS's τ trade-off looks the way it does in one run: the report's τ diagnostics.

Table 2 / Fig. 6 show *what* each τ does; this section says *why*, from the same run and without
simulation: (1) how many types head 1 admits per held-out scene at every τ of the sweep, in exact
(float64 logit) and float32 mode, with the largest head-1 logit next to the float32 saturation
logit (above it float32 rounds the sigmoid to 1.0: the only way τ = 1.0 can admit a type), and how
many of the admitted types are feasible on the held-out evaluation (head 1's calibration); (2) how
many types per scene are feasible at all in the data (within half of the scene's best observed type
rate, and at ≥ 50 % success), on the training scenes' D^succ ledger (what head 1 learns from) and on
the held-out scenes' type-unconditioned GAI evaluation (what an ideal selector could exploit); (3) the
issue's τ = 1.0 target (GSR within 2 points of single-label with D ≥ 5 points lower) checked against
Table 2, and the τ values of the sweep that meet it. Every sentence is computed, none is typed.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from ragrasp.atomic import write_parquet, write_text
from ragrasp.das.select import candidate_mask, saturation_logit

__all__ = ["admission_table", "feasible_types", "tau_diagnostics_markdown", "tau_target_rows", "write_tau_diagnostics"]

#: The issue's τ = 1.0 target: GSR within this many points of single-label ...
GSR_BAND = 2.0
#: ... while D is at least this many points lower (more diverse).
D_DROP = 5.0


def _feasible_mask(rates: np.ndarray, relative: float) -> np.ndarray:
    """(n, T) bool: rate ≥ ``relative`` x the scene's best rate (best > 0); NaN (never evaluated) is infeasible."""
    r = np.nan_to_num(np.asarray(rates, dtype=np.float64), nan=0.0)
    best = r.max(axis=1, keepdims=True) if r.size else r
    return (r >= relative * best) & (best > 0)


def admission_table(multi_logits: np.ndarray, taus: Sequence[float], held_rates: np.ndarray | None = None,
                    relative: float = 0.5) -> pa.Table:  # fmt: skip
    """Per τ and mode: mean types admitted per scene, the share of scenes with none (head-2 fallback)
    and, given the held-out rates row-aligned with the logits, the share of admitted types that are
    feasible there (precision) and of feasible types that are admitted (recall)."""
    z = np.asarray(multi_logits, dtype=np.float32)
    feasible = None
    if held_rates is not None:
        if np.shape(held_rates) != z.shape:
            raise ValueError(f"held-out rates have shape {np.shape(held_rates)}, the head-1 logits {z.shape}")
        feasible = _feasible_mask(held_rates, relative)
    rows = []
    for mode in ("exact", "float32"):
        for tau in sorted(float(t) for t in taus):
            m = candidate_mask(z, tau, mode)
            n = m.sum(axis=1)
            row = {"mode": mode, "tau": tau, "mean_types_admitted": float(n.mean()) if len(n) else math.nan,
                   "fallback_share": float((n == 0).mean()) if len(n) else math.nan,
                   "admitted_feasible_share": math.nan, "feasible_admitted_share": math.nan}  # fmt: skip
            if feasible is not None:
                hit = int((m & feasible).sum())
                row["admitted_feasible_share"] = hit / int(m.sum()) if m.any() else math.nan
                row["feasible_admitted_share"] = hit / int(feasible.sum()) if feasible.any() else math.nan
            rows.append(row)
    return pa.Table.from_pylist(rows)


def feasible_types(rates: np.ndarray, relative: float = 0.5, absolute: float = 0.5) -> dict[str, float]:
    """Mean per-scene count of types with rate ≥ ``relative`` x the scene's best rate (best > 0), and
    with rate ≥ ``absolute``; NaN rates (type never evaluated) count as infeasible."""
    r = np.asarray(rates, dtype=np.float64)
    if r.size == 0:
        return {"scenes": 0, "relative": math.nan, "absolute": math.nan}
    rel = _feasible_mask(r, relative).sum(axis=1)
    return {"scenes": int(r.shape[0]), "relative": float(rel.mean()),
            "absolute": float((np.nan_to_num(r, nan=0.0) >= absolute).sum(axis=1).mean())}  # fmt: skip


def tau_target_rows(table2: pa.Table, taus: Sequence[float]) -> list[dict]:
    """Per τ of the sweep: ΔGSR and ΔD against single-label and whether the τ = 1.0 target's rule holds."""
    rows = {r["method"]: r for r in table2.to_pylist()}
    if "single" not in rows:
        raise ValueError(f"Table 2 has no 'single' row (methods: {sorted(rows)})")
    ref = rows["single"]
    out = []
    for tau in sorted(float(t) for t in taus):
        r = rows.get(f"das_tau{tau:g}")
        if r is None:
            continue
        d_gsr, d_d = r["gsr"] - ref["gsr"], r["d"] - ref["d"]
        out.append({"tau": tau, "gsr": r["gsr"], "d": r["d"], "types_per_object": r["types_per_object"],
                    "delta_gsr": d_gsr, "delta_d": d_d, "meets": bool(d_gsr >= -GSR_BAND and d_d <= -D_DROP)})  # fmt: skip
    return out


def _pct(share: float | None) -> str:
    return "–" if share is None or math.isnan(share) else f"{100 * share:.0f} %"


def _fmt_taus(values: Sequence[float]) -> str:
    return ", ".join(f"{v:g}" for v in values) if values else "none"


def tau_diagnostics_markdown(admission: pa.Table, max_logit: float, train_feasible: dict, held_feasible: dict,
                             targets: list[dict]) -> str:  # fmt: skip
    """The report section (a heading, three short tables and the computed conclusions)."""
    sat = saturation_logit()
    adm = admission.to_pylist()
    lines = ["### Why τ behaves as it does here (τ diagnostics)", "",
             f"Head 1 on the held-out scenes (Table 2's inputs): largest logit **{max_logit:.2f}**; float32 rounds the "
             f"sigmoid to 1.0 only above {sat:.2f}, and exact mode never admits a type at τ ≥ 1.", "",
             "Every column but the last is exact mode; *admitted types feasible* and *feasible types admitted* compare "
             "head 1 with the held-out scenes' type-unconditioned GAI evaluation (a type is feasible there at ≥ 0.5 × "
             "the scene's best observed rate).", "",
             "| τ | types admitted / scene | scenes on head 2 | admitted types feasible | feasible types admitted "
             "| types admitted / scene (float32) |", "|---|---|---|---|---|---|"]  # fmt: skip
    by = {(r["mode"], r["tau"]): r for r in adm}
    for tau in sorted({r["tau"] for r in adm}):
        e, f = by[("exact", tau)], by[("float32", tau)]
        lines.append(f"| {tau:g} | {e['mean_types_admitted']:.2f} | {_pct(e['fallback_share'])} | "
                     f"{_pct(e.get('admitted_feasible_share'))} | {_pct(e.get('feasible_admitted_share'))} | "
                     f"{f['mean_types_admitted']:.2f} |")  # fmt: skip
    lines += ["", "Feasible types per scene in the data (rate ≥ 0.5 × the scene's best type / rate ≥ 50 %):", "",
              "| scenes | evidence | ≥ 0.5 × best | ≥ 50 % |", "|---|---|---|---|",
              f"| {train_feasible['scenes']} training | D^succ ledger (Stage I) | {train_feasible['relative']:.2f} | "
              f"{train_feasible['absolute']:.2f} |",
              f"| {held_feasible['scenes']} held-out | type-unconditioned GAI evaluation | {held_feasible['relative']:.2f} | "
              f"{held_feasible['absolute']:.2f} |", ""]  # fmt: skip
    if targets:
        lines += ["| τ | GSR | D | ΔGSR vs single | ΔD vs single | GSR within "
                  f"{GSR_BAND:g} and D ≥ {D_DROP:g} lower |", "|---|---|---|---|---|---|"]  # fmt: skip
        for t in targets:
            lines.append(f"| {t['tau']:g} | {t['gsr']:.1f} | {t['d']:.1f} | {t['delta_gsr']:+.1f} | {t['delta_d']:+.1f} | "
                         f"{'yes' if t['meets'] else 'no'} |")  # fmt: skip
        one = next((t for t in targets if t["tau"] == 1.0), None)
        exact_one = by.get(("exact", 1.0))
        f32_one = by.get(("float32", 1.0))
        lines.append("")
        if one is not None and exact_one is not None:
            admitted = f32_one["mean_types_admitted"] if f32_one else 0.0
            why = ("no head-1 probability reaches 1, not even rounded in float32" if admitted == 0 else
                   f"only float32 rounding would admit a type ({admitted:.2f} per scene)")  # fmt: skip
            lines.append(f"At τ = 1.0 exact mode admits no type, so DAS is its head 2 (the single-label fallback); {why}. "
                         f"ΔGSR {one['delta_gsr']:+.1f}, ΔD {one['delta_d']:+.1f} — the target "
                         f"{'holds' if one['meets'] else 'does not hold'}.")  # fmt: skip
        lines.append(f"τ values of the sweep meeting the target's rule: {_fmt_taus([t['tau'] for t in targets if t['meets']])}.")
    return "\n".join(lines) + "\n"


def write_tau_diagnostics(multi_logits: np.ndarray, taus: Sequence[float], train_rates: np.ndarray,
                          held_rates: np.ndarray, table2: pa.Table, out_dir: str | os.PathLike) -> tuple[Path, Path]:  # fmt: skip
    """``tau_diagnostics.parquet`` (the admission table) and ``tau_diagnostics.md`` in ``out_dir``;
    ``held_rates`` are row-aligned with ``multi_logits`` (the same held-out scenes in the same order)."""
    out_dir = Path(out_dir)
    z = np.asarray(multi_logits, dtype=np.float32)
    adm = admission_table(z, taus, held_rates)
    md = tau_diagnostics_markdown(adm, float(z.max()) if z.size else math.nan, feasible_types(train_rates),
                                  feasible_types(held_rates), tau_target_rows(table2, taus))  # fmt: skip
    return write_parquet(adm, out_dir / "tau_diagnostics.parquet"), write_text(md, out_dir / "tau_diagnostics.md")
