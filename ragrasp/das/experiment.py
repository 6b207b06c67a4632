"""Head-1 targets, soft rates vs thresholded rates, measured on synthetic ledgers with known truth.

``python -m ragrasp.das.experiment [--seeds 0 1 2] [--out DIR]`` trains, per seed, a DAS selector
with soft head-1 targets, one with targets 1[rate >= 0.5], and the single-label baseline on the
same synthetic Stage I ledger (`ragrasp.das.synthetic`), then on held-out objects sweeps τ and
reports, per selector and τ: top-type accuracy (share of grasps given the truly best type), mean
true success of the chosen types (the expected GSR), distinct types per object, and head-1
calibration (mean |sigmoid - true rate|). The last line is JSON. Honest numbers: nothing here is
simulated grasping; it checks which target makes τ behave as the paper describes (a threshold on
the success probability that trades success for diversity smoothly).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from ragrasp.das.data import retrieved_rates
from ragrasp.das.model import SelectorConfig
from ragrasp.das.select import DasSelector, RandomSelector, SingleLabelSelector, TypeSelector
from ragrasp.das.synthetic import SyntheticTypeData, synthetic_type_data
from ragrasp.das.train import load_selector, train_selector

__all__ = ["TAUS", "compare_head1_targets", "held_out_metrics", "main"]

TAUS = (0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1)


def held_out_metrics(selector: TypeSelector, data: SyntheticTypeData, s_test: np.ndarray, *, n_grasps: int = 10,
                     seed: int = 0) -> dict[str, float]:  # fmt: skip
    """Top-type accuracy, mean true success of the chosen types, distinct types per object."""
    picks = selector.select(data.test_features, s_test, n_grasps, seed, scene_ids=list(data.test_scene_ids))
    col = {t: j for j, t in enumerate(data.type_ids)}
    truth = np.stack([data.true_rates[s] for s in data.test_scene_ids])
    cols = np.vectorize(col.__getitem__)(picks)
    chosen = np.take_along_axis(truth, cols, axis=1)
    best = truth.argmax(axis=1)
    per_object: dict[str, set[int]] = {}
    for o, row in zip(data.test_object_ids, picks):
        per_object.setdefault(o, set()).update(int(x) for x in row)
    return {"top_type_acc": float((cols == best[:, None]).mean()), "mean_success": float(chosen.mean()),
            "types_per_object": float(np.mean([len(v) for v in per_object.values()]))}  # fmt: skip


def _calibration(net, data: SyntheticTypeData, s_test: np.ndarray) -> float:
    multi, _ = net.logits(data.test_features, s_test)
    truth = np.stack([data.true_rates[s] for s in data.test_scene_ids])
    return float(np.abs(1.0 / (1.0 + np.exp(-multi.astype(np.float64))) - truth).mean())


def compare_head1_targets(
    seeds: Sequence[int] = (0,),
    *,
    taus: Sequence[float] = TAUS,
    base: SelectorConfig | None = None,
    out_dir: str | Path | None = None,
    n_grasps: int = 10,
    data_kwargs: dict | None = None,
) -> pa.Table:
    """One row per (seed, selector, τ-mode, τ): the metrics of `held_out_metrics` (+ head-1 calibration)."""
    base = base or SelectorConfig(hidden=128, head_hidden=64, max_iter=1500, val_fraction=0.0, ckpt_every=10_000)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(out_dir) if out_dir is not None else Path(tmp)
        for seed in seeds:
            data = synthetic_type_data(seed=int(seed), **(data_kwargs or {}))
            table = data.table
            s_test, _, _ = retrieved_rates(data.index, table, data.test_features, k=base.k_retrieved,
                                           weighting=base.weighting)  # fmt: skip
            variants = {"das_soft": {"head1_targets": "soft"}, "das_threshold0.5": {"head1_targets": "threshold"},
                        "single": {"kind": "single"}}  # fmt: skip
            nets = {}
            for name, over in variants.items():
                cfg = base.model_copy(update={**over, "seed": int(seed)})
                nets[name] = load_selector(train_selector(cfg, data.index, table, root / f"seed{seed}" / name))

            def add(selector: TypeSelector, name: str, mode: str, tau: float, calib: float = float("nan")) -> None:
                rows.append({"seed": int(seed), "selector": name, "mode": mode, "tau": float(tau), "calibration_mae": calib,
                             **held_out_metrics(selector, data, s_test, n_grasps=n_grasps, seed=int(seed))})  # fmt: skip

            add(SingleLabelSelector(nets["single"]), "single", "-", float("nan"))
            add(RandomSelector(data.type_ids), "random", "-", float("nan"))
            for name in ("das_soft", "das_threshold0.5"):
                calib = _calibration(nets[name], data, s_test)
                for mode in ("exact", "float32"):
                    for tau in taus:
                        add(DasSelector(nets[name], tau, mode), name, mode, tau, calib)
    return pa.Table.from_pylist(rows)


def summary_markdown(table: pa.Table) -> str:
    """Seed-averaged metrics per (selector, mode, τ) as a Markdown table."""
    groups: dict[tuple, list[dict]] = {}
    for r in table.to_pylist():
        groups.setdefault((r["selector"], r["mode"], r["tau"]), []).append(r)
    lines = ["| selector | τ mode | τ | top-type acc % | mean success of chosen % | types / object | head-1 MAE |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (sel, mode, tau), rs in groups.items():
        m = lambda k: float(np.mean([r[k] for r in rs]))  # noqa: E731
        tau_s = "–" if not np.isfinite(tau) else f"{tau:g}"
        cal = "–" if not np.isfinite(m("calibration_mae")) else f"{m('calibration_mae'):.3f}"
        lines.append(f"| {sel} | {mode} | {tau_s} | {100 * m('top_type_acc'):.1f} | {100 * m('mean_success'):.1f} | "
                     f"{m('types_per_object'):.2f} | {cal} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    import torch

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--max-iter", type=int, default=1500)
    ap.add_argument("--out", type=Path, default=None, help="write head1_targets.parquet / .md here")
    args = ap.parse_args(argv)
    base = SelectorConfig(hidden=128, head_hidden=64, max_iter=args.max_iter, val_fraction=0.0, ckpt_every=10_000)
    table = compare_head1_targets(args.seeds, base=base)
    md = summary_markdown(table)
    print(md)
    if args.out is not None:
        from ragrasp.atomic import write_parquet, write_text

        write_parquet(table, args.out / "head1_targets.parquet")
        write_text(md, args.out / "head1_targets.md")
    keyed = {}
    for r in table.to_pylist():
        if r["mode"] in ("exact", "-"):
            keyed.setdefault(f"{r['selector']}@{r['tau']:g}" if np.isfinite(r["tau"]) else r["selector"], []).append(r["mean_success"])
    print(json.dumps({k: round(float(np.mean(v)), 4) for k, v in keyed.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
