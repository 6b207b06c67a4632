"""Loss curves of a training run: ``losses.parquet`` (one row per history row) and ``losses.png``.

Must not import the training loop or the models.
"""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa

from ragrasp.atomic import write_parquet
from ragrasp.plotting import pyplot, save_png

__all__ = ["LOSSES_NAME", "PLOT_NAME", "write_curves"]

LOSSES_NAME = "losses.parquet"
PLOT_NAME = "losses.png"


def _history_table(history: list[dict]) -> pa.Table:
    keys = ["step", "split", "loss", "nll", "diffusion", "trans", "rot", "joint", "lr", "grad_norm", "time_s"]
    cols: dict[str, list] = {k: [] for k in keys}
    for row in history:
        for k in keys:
            v = row.get(k)
            cols[k].append(v if v is not None else (None if k == "split" else float("nan")))
    types = {"step": pa.int64(), "split": pa.string()}
    return pa.table({k: pa.array(v, type=types.get(k, pa.float64())) for k, v in cols.items()})


def write_curves(history: list[dict], out_dir: Path, title: str = "") -> tuple[Path, Path]:
    """``losses.parquet`` and ``losses.png`` (matplotlib Agg) of a loss history."""
    pq_path = write_parquet(_history_table(history), out_dir / LOSSES_NAME)
    with pyplot() as plt:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        train = [r for r in history if r["split"] == "train"]
        val = [r for r in history if r["split"] == "val"]
        gen_key = "nll" if any(r.get("nll") is not None for r in history) else "diffusion"
        for rows, style, label in ((train, "-", "train"), (val, "o-", "val")):
            if rows:
                axes[0].plot([r["step"] for r in rows], [r["loss"] for r in rows], style, label=f"{label} total", ms=3)
                axes[0].plot([r["step"] for r in rows], [r.get(gen_key) for r in rows], style, label=f"{label} {gen_key}", ms=3, alpha=0.6)
        axes[0].set_xlabel("iteration")
        axes[0].set_ylabel("loss")
        axes[0].legend()
        for key in ("trans", "rot", "joint"):
            if train:
                axes[1].semilogy([r["step"] for r in train], [max(r[key], 1e-12) for r in train], label=f"train {key}")
            if val:
                axes[1].semilogy([r["step"] for r in val], [max(r[key], 1e-12) for r in val], "o--", ms=3, label=f"val {key}")
        axes[1].set_xlabel("iteration")
        axes[1].set_ylabel("head SmoothL1")
        axes[1].legend(fontsize=7)
        fig.suptitle(title)
        fig.tight_layout()
        png_path = out_dir / PLOT_NAME
        save_png(plt, fig, png_path, dpi=90)
    return pq_path, png_path
