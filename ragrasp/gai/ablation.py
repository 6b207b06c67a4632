"""The paper's GAI ablation (Table 4) and success-over-training curve (Fig. 5), from per-grasp results.

Rows (same held-out scenes, types and candidate budget for every row):
``Base`` -- the nflow trained and sampled on raw partial views, random latents;
``Base+Comp`` -- the nflow trained and sampled on completed clouds, random latents;
``Base+Comp+Ret`` -- the +Comp model initialised from retrieved Stage 0 dataset grasps;
``Base+Comp+Data+Ret`` -- the +Comp model initialised from retrieved D^succ grasps (RAGrasp's GAI), at
the profile's Stage III setting; its tables name it for what it is, e.g. "GAI (3 retrieved + jittered
fill, σ 0.25)" (`gai_label`), since that setting is ours, not the paper's;
``Base+Comp+Data+Ret (paper)`` -- the paper's reading of GAI, every candidate a retrieved latent
(100 retrieved, random fill; `PAPER_STAGE3`), a row of the test set (`ragrasp.testset.read`);
with the flywheel on (``flywheel.enabled``, Stage I+): ``Base (round 1)`` -- "Base₁", the nflow
retrained from scratch on Stage 0 ∪ D^succ, random latents; ``Base+Comp+Data+Ret (round 1)`` -- "GAI₁",
the +Comp nflow retrained on Stage 0 ∪ D^succ, initialised from its own Stage I successes D^succ₁ at
the same Stage III setting; each with its paired difference to its round-0 row (`ROUND1_PAIRS`).
The row keys (``method``) stay the same whatever the setting, so readers of ``table4.parquet`` keep
working; the ``label`` column and the Markdown carry the names. Intervals are 95 % bootstrap
intervals over held-out objects (`ragrasp.sim.intervals`); the paired per-object GSR difference
GAI - Base (and GAI₁ - GAI, Base₁ - Base) is reported with its own interval.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from ragrasp.atomic import write_parquet, write_text
from ragrasp.plotting import pyplot, save_png
from ragrasp.gai.config import Stage3Config
from ragrasp.models.evaluation import per_type_table, table3
from ragrasp.sim.intervals import metric_intervals, paired_difference

__all__ = ["BASE1", "GAI1", "PAPER_GAI", "PAPER_STAGE3", "ROUND1_PAIRS", "ROWS", "ablation_summary", "ablation_markdown",
           "gai_label", "paired_rows", "row_labels", "write_ablation", "write_fig5"]  # fmt: skip

BASE, BASE_COMP, GT_RET, GAI = "Base", "Base+Comp", "Base+Comp+Ret", "Base+Comp+Data+Ret"
PAPER_GAI = "Base+Comp+Data+Ret (paper)"
#: Stage I+ (the flywheel): the round-1 Base / GAI rows ("Base₁", "GAI₁").
BASE1, GAI1 = "Base (round 1)", "Base+Comp+Data+Ret (round 1)"
#: (name, row a, row b) of the paired differences a − b a flywheel run adds: does a second round help?
ROUND1_PAIRS = (("gai1_vs_gai", GAI1, GAI), ("base1_vs_base", BASE1, BASE))
ROWS = (BASE, BASE_COMP, GT_RET, GAI)
POOLED = ("gsr", "osr", "cdc_mm", "pd_mm", "spd_mm", "d")

#: The paper's reading of Stage III: all 100 candidates start from retrieved latents (random fill
#: only where a type has fewer successes than that).
PAPER_STAGE3 = {"n_retr": 100, "fill": "random"}


def gai_label(cfg: Stage3Config, n_candidates: int | None = None, *, name: str = "GAI", note: str = "") -> str:
    """'GAI (3 retrieved + jittered fill, σ 0.25)' / 'GAI (100 retrieved, random fill)': the setting
    a GAI row was sampled with (``n_retr`` is capped at the candidate budget, as the sampler caps it);
    ``name`` / ``note``: another row name and what else sets the row apart ('GAI₁ (...; note)')."""
    n = cfg.n_retr if n_candidates is None else min(cfg.n_retr, n_candidates)
    fill = f"jittered fill, σ {cfg.jitter:g}" if cfg.fill == "jitter" else "random fill"
    setting = f"{n} retrieved + {fill}" if cfg.fill == "jitter" else f"{n} retrieved, {fill}"
    return f"{name} ({setting}{'; ' + note if note else ''})"


def row_labels(cfg: Stage3Config, n_candidates: int | None = None) -> dict[str, str]:
    """Display names of the rows: the GAI rows named by their setting, the others by their key."""
    paper = cfg.model_copy(update=PAPER_STAGE3)
    gai = gai_label(cfg, n_candidates)
    return {BASE: BASE, BASE_COMP: BASE_COMP, GT_RET: f"{GT_RET} (Stage 0 dataset retrieval)", GAI: gai,
            PAPER_GAI: gai_label(paper, n_candidates) + ", the paper's reading",
            BASE1: "Base₁ (nflow retrained on Stage 0 ∪ D^succ)",
            GAI1: gai_label(cfg, n_candidates, name="GAI₁",
                            note="+Comp retrained on Stage 0 ∪ D^succ, retrieval from its D^succ₁")}  # fmt: skip


def ablation_summary(results: Mapping[str, pa.Table], *, n_boot: int = 1000, seed: int = 0,
                     labels: Mapping[str, str] | None = None) -> pa.Table:  # fmt: skip
    """One row per method: its display ``label``, pooled metrics with intervals, per-type GSRs (%)
    and their mean."""
    wide = {r["method"]: r for r in table3({m: per_type_table(t, m) for m, t in results.items()}).to_pylist()}
    rows = []
    for method, t in results.items():
        row = {"method": method, "label": (labels or {}).get(method, method), "n_grasps": t.num_rows,
               "n_objects": len(set(t.column("object_id").to_pylist()))}  # fmt: skip
        row.update(metric_intervals(t, n_boot=n_boot, seed=seed))
        row.update({k: v for k, v in wide[method].items() if k != "method"})
        rows.append(row)
    return pa.Table.from_pylist(rows)


def _fmt(x, lo=None, hi=None) -> str:
    if x is None or not np.isfinite(x):
        return "–"
    if lo is None or not np.isfinite(lo):
        return f"{x:.1f}"
    return f"{x:.1f} [{lo:.1f}, {hi:.1f}]"


def ablation_markdown(summary: pa.Table, paired: Mapping[str, float] | None, title: str,
                      objects: str = "held-out objects", more: Sequence[Mapping] = ()) -> str:  # fmt: skip
    """Table 4 as Markdown; ``paired``: the headline GAI − Base difference, ``more``: further paired
    differences (e.g. the flywheel's `ROUND1_PAIRS`), one line each."""
    rows = summary.to_pylist()
    for r in rows:
        r["method"] = r.get("label") or r["method"]
    type_cols = [c for c in summary.column_names if c not in ("method", "label", "n_grasps", "n_objects", "avg_success")
                 and not any(c == p or c.startswith(p + "_") for p in POOLED)]  # fmt: skip
    lines = [f"## {title}", "", f"Per-type grasp success rate (%), {objects}", "",
             "| Method | Avg. Success↑ | " + " | ".join(type_cols) + " |", "|" + "---|" * (2 + len(type_cols))]  # fmt: skip
    for r in rows:
        lines.append(f"| {r['method']} | {_fmt(r['avg_success'])} | " + " | ".join(_fmt(r[c]) for c in type_cols) + " |")
    lines += ["", f"Pooled over types, with 95 % bootstrap intervals over {objects}", "",
              "| Method | GSR↑ % | OSR↑ % | CDC↓ mm | PD↓ mm | SPD↓ mm | D↓ % | grasps | objects |",
              "|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        cells = [_fmt(r[p], r[f"{p}_lo"], r[f"{p}_hi"]) for p in POOLED]
        lines.append(f"| {r['method']} | " + " | ".join(cells) + f" | {r['n_grasps']} | {r['n_objects']} |")
    if paired:
        lines += ["", f"Paired per-object GSR difference {paired['label']}: **{paired['mean']:+.1f} points** "
                  f"(95 % interval [{paired['lo']:+.1f}, {paired['hi']:+.1f}], {paired['n_objects']} objects)."]  # fmt: skip
    for p in more:
        lines += ["", f"Paired per-object GSR difference {p['label']}: **{_fmt_signed(p['mean'])} points** "
                  f"(95 % interval [{_fmt_signed(p['lo'])}, {_fmt_signed(p['hi'])}], {p['n_objects']} objects)."]  # fmt: skip
    return "\n".join(lines) + "\n"


def _fmt_signed(x) -> str:
    return f"{x:+.1f}" if x is not None and np.isfinite(x) else "–"


def paired_rows(results: Mapping[str, pa.Table], labels: Mapping[str, str] | None, pairs, *, n_boot: int,
                seed: int) -> dict[str, dict]:  # fmt: skip
    """{name: paired per-object GSR difference a − b (label, mean, lo, hi, n_objects)} for every
    (name, a, b) of ``pairs`` whose two rows are in ``results``."""
    name_of = lambda m: (labels or {}).get(m, m)  # noqa: E731
    return {name: {"label": f"{name_of(a)} − {name_of(b)}",
                   **paired_difference(results[a], results[b], n_boot=max(n_boot, 2000), seed=seed)}
            for name, a, b in pairs if a in results and b in results}  # fmt: skip


def write_ablation(results: Mapping[str, pa.Table], out_dir: str | os.PathLike, *, n_boot: int = 1000, seed: int = 0,
                   title: str = "GAI ablation (paper Table 4)", labels: Mapping[str, str] | None = None) -> dict:  # fmt: skip
    """``table4.parquet`` / ``table4.md`` (+ ``table4_paired.parquet``: GAI − Base first, then the
    flywheel's `ROUND1_PAIRS` present) in ``out_dir``; returns the figures. ``labels``: display names
    of the rows (`row_labels`)."""
    out_dir = Path(out_dir)
    summary = ablation_summary(results, n_boot=n_boot, seed=seed, labels=labels)
    pairs = paired_rows(results, labels, (("gai_vs_base", GAI, BASE), *ROUND1_PAIRS), n_boot=n_boot, seed=seed)
    paired = pairs.pop("gai_vs_base", None)
    if paired is not None:  # the headline difference stays the first row; the flywheel's follow
        rows = [{"pair": "gai_vs_base", **paired}, *({"pair": k, **v} for k, v in pairs.items())]
        write_parquet(pa.Table.from_pylist(rows), out_dir / "table4_paired.parquet")
    write_parquet(summary, out_dir / "table4.parquet")
    md = write_text(ablation_markdown(summary, paired, title, more=list(pairs.values())), out_dir / "table4.md")
    return {"summary": summary, "paired": paired, "round1_paired": pairs, "markdown": md}


def write_fig5(rows: list[dict], out_dir: str | os.PathLike) -> tuple[Path, Path]:
    """Fig. 5: GSR (with intervals) against training iteration, one line per method; PNG + Parquet.
    rows: {step, method, gsr, gsr_lo, gsr_hi, n_grasps}."""
    out_dir = Path(out_dir)
    pq_path = write_parquet(pa.Table.from_pylist(rows), out_dir / "fig5.parquet")
    with pyplot() as plt:
        fig, ax = plt.subplots(figsize=(6, 4))
        for method in dict.fromkeys(r["method"] for r in rows):
            pts = sorted((r for r in rows if r["method"] == method), key=lambda r: r["step"])
            steps = [r["step"] for r in pts]
            ax.plot(steps, [r["gsr"] for r in pts], "o-", label=method)
            ax.fill_between(steps, [r["gsr_lo"] for r in pts], [r["gsr_hi"] for r in pts], alpha=0.2)
        ax.set_xlabel("training iteration")
        ax.set_ylabel("grasp success rate (%)")
        ax.set_title("Success over training, with and without GAI")
        ax.legend()
        fig.tight_layout()
        png = out_dir / "fig5.png"
        save_png(plt, fig, png, dpi=100)
    return png, pq_path
