"""Head-1 targets (relative, soft or thresholded rates), measured on synthetic ledgers with known truth.

``python -m ragrasp.studies.das_experiment [--seeds 0 1 2] [--out DIR]`` trains, per seed, a DAS selector
with soft head-1 targets, one with targets 1[rate >= 0.5], a soft one retrieving k = 3 objects,
and the single-label baseline on the
same synthetic Stage I ledger (`ragrasp.studies.das_synthetic`), then on held-out objects sweeps τ and
reports, per selector and τ: top-type accuracy (share of grasps given the truly best type), mean
true success of the chosen types (the expected GSR), distinct types per object, and head-1
calibration (mean |sigmoid - true rate|). The last line is JSON. Honest numbers: nothing here is
simulated grasping; it checks which target makes τ behave as the paper describes (a threshold on
the success probability that trades success for diversity smoothly).

Measured (``python -m ragrasp.studies.das_experiment --seeds 0 1 2``, 1500 iterations, 60 training / 30
held-out objects x 3 scales, 8 types, 10 grasps per scene; means over the 3 seeds; "success" is
the mean true success probability of the chosen types, "types" distinct types per object):

| τ (exact) | soft: success % / types | threshold 0.5: success % / types | soft, k = 3 |
|---|---|---|---|
| 0.3 | 70.9 / 3.44 | 73.9 / 3.16 | 70.8 / 3.47 |
| 0.5 | 74.7 / 3.10 | 74.4 / 3.10 | 75.0 / 3.11 |
| 0.7 | 78.1 / 2.70 | 75.0 / 3.03 | 78.6 / 2.62 |
| 0.9 | 81.6 / 2.00 | 75.7 / 3.01 | 81.4 / 2.02 |
| 1.0, 1.1 | 81.6 / 1.36 | 81.9 / 1.42 | 81.6 / 1.41 |

Single-label CE classifier on f alone: 80.5 / 1.42; uniform random: 32.6 / 7.84. Thresholded
targets push every feasible type's logit far past any τ < 1, so τ in [0.3, 0.9] barely moves
anything (3.16 -> 3.01 types) and the only lever left is float32 saturation: with
``mode="float32"`` τ = 1.0 gives 81.3 / 2.07 (vs 81.9 / 1.42 exact), i.e. the paper's "τ = 1.0
keeps success and adds diversity" appears only as a rounding artefact that depends on training
length. Soft targets give a smooth monotone trade-off (head-1 mean |p - true rate| 0.056 vs 0.113)
and τ = 0.9 matches the single-label success with 2.0 instead of 1.4 types per object, so soft
beat thresholded targets; k = 3 neighbours is within noise of k = 1, so k = 1 (the paper) stays.

Low success rates (our real Stage I: 7-33 % per type) break soft targets: head 1 then estimates rates
below 0.5 everywhere, no τ in the paper's sweep admits a type and DAS is its head 2. ``relative``
targets (each rate over the object's best, `ragrasp.das.train`) keep the sweep working. Measured
(``python -m ragrasp.studies.das_experiment --seeds 0 --max-iter 800 --rate-scale R --selectors das_soft
das_relative single``; success % / types per object, exact τ):

| τ | R = 0.35: soft | R = 0.35: relative | R = 1.0: soft | R = 1.0: relative |
|---|---|---|---|---|
| 0.3 | 29.4 / 2.30 | 24.7 / 4.27 | 72.1 / 4.30 | 69.7 / 4.53 |
| 0.5 | 29.2 / 1.87 | 26.0 / 3.80 | 78.3 / 3.80 | 76.3 / 4.03 |
| 0.7 | 29.2 / 1.87 | 28.1 / 3.03 | 82.9 / 3.17 | 81.7 / 3.43 |
| 0.8 | 29.2 / 1.87 | 29.5 / 2.63 | 84.7 / 2.83 | 84.2 / 3.03 |
| 0.9 | 29.2 / 1.87 | 29.4 / 2.00 | 87.0 / 2.27 | 86.5 / 2.47 |
| 1.0, 1.1 | 29.2 / 1.87 | 29.3 / 1.73 | 86.4 / 1.60 | 86.6 / 1.57 |

Single-label: 29.8 / 1.73 (R = 0.35), 85.4 / 1.57 (R = 1.0). With soft targets at R = 0.35 every τ
from 0.5 to 1.1 gives the same plan (the symptom of our real runs); relative targets trade success
for diversity monotonically in both regimes and match soft targets at R = 1.0. Hence relative targets
are the default.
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
from ragrasp.studies.das_synthetic import SyntheticTypeData, synthetic_type_data
from ragrasp.das.train import load_selector, train_selector
from ragrasp.das.validate import chosen_rates, plan_types_per_object

__all__ = ["TAUS", "compare_head1_targets", "held_out_metrics", "main"]

TAUS = (0.3, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1)


def held_out_metrics(selector: TypeSelector, data: SyntheticTypeData, s_test: np.ndarray, *, n_grasps: int = 10,
                     seed: int = 0) -> dict[str, float]:  # fmt: skip
    """Top-type accuracy, mean true success of the chosen types, distinct types per object."""
    picks = selector.select(data.test_features, s_test, n_grasps, seed, scene_ids=list(data.test_scene_ids))
    truth = np.stack([data.true_rates[s] for s in data.test_scene_ids])
    cols, chosen = chosen_rates(picks, truth, data.type_ids)
    best = truth.argmax(axis=1)
    return {"top_type_acc": float((cols == best[:, None]).mean()), "mean_success": float(chosen.mean()),
            "types_per_object": plan_types_per_object(picks, data.test_object_ids)}  # fmt: skip


def _calibration(net, data: SyntheticTypeData, s_test: np.ndarray, relative: bool = False) -> float:
    """Mean |sigmoid(head 1) - truth|; the truth is the true rate, or the rate over the scene's best for
    relative targets."""
    multi, _ = net.logits(data.test_features, s_test)
    truth = np.stack([data.true_rates[s] for s in data.test_scene_ids])
    if relative:
        truth = truth / np.maximum(truth.max(axis=1, keepdims=True), 1e-12)
    return float(np.abs(1.0 / (1.0 + np.exp(-multi.astype(np.float64))) - truth).mean())


def compare_head1_targets(
    seeds: Sequence[int] = (0,),
    *,
    taus: Sequence[float] = TAUS,
    base: SelectorConfig | None = None,
    out_dir: str | Path | None = None,
    n_grasps: int = 10,
    data_kwargs: dict | None = None,
    selectors: Sequence[str] = ("das_soft", "das_threshold0.5", "das_relative", "das_soft_k3", "single"),
) -> pa.Table:
    """One row per (seed, selector, τ-mode, τ): the metrics of `held_out_metrics` (+ head-1 calibration)."""
    base = base or SelectorConfig(hidden=128, head_hidden=64, max_iter=1500, val_fraction=0.0, ckpt_every=10_000)
    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(out_dir) if out_dir is not None else Path(tmp)
        for seed in seeds:
            data = synthetic_type_data(seed=int(seed), **(data_kwargs or {}))
            table = data.table
            variants = {"das_soft": {"head1_targets": "soft"}, "das_threshold0.5": {"head1_targets": "threshold"},
                        "das_relative": {"head1_targets": "relative"},
                        "das_soft_k3": {"head1_targets": "soft", "k_retrieved": 3}, "single": {"kind": "single"}}  # fmt: skip
            variants = {k: v for k, v in variants.items() if k in selectors}
            nets, s_test = {}, {}
            for name, over in variants.items():
                cfg = base.model_copy(update={**over, "seed": int(seed)})
                nets[name] = load_selector(train_selector(cfg, data.index, table, root / f"seed{seed}" / name))
                s_test[name] = retrieved_rates(data.index, table, data.test_features, k=cfg.k_retrieved,
                                               weighting=cfg.weighting)[0]  # fmt: skip

            def add(selector: TypeSelector, name: str, mode: str, tau: float, calib: float = float("nan")) -> None:
                s = s_test.get(name, s_test["das_soft"])
                rows.append({"seed": int(seed), "selector": name, "mode": mode, "tau": float(tau), "calibration_mae": calib,
                             **held_out_metrics(selector, data, s, n_grasps=n_grasps, seed=int(seed))})  # fmt: skip

            if "single" in nets:
                add(SingleLabelSelector(nets["single"]), "single", "-", float("nan"))
            add(RandomSelector(data.type_ids), "random", "-", float("nan"))
            for name in [n for n in nets if n.startswith("das_")]:
                calib = _calibration(nets[name], data, s_test[name], relative=name == "das_relative")
                for mode in ("exact", "float32") if name != "das_soft_k3" else ("exact",):
                    for tau in taus:
                        add(DasSelector(nets[name], tau, mode), name, mode, tau, calib)
    return pa.Table.from_pylist(rows)


def summary_markdown(table: pa.Table) -> str:
    """Seed-averaged metrics per (selector, mode, τ) as a Markdown table."""
    groups: dict[tuple, list[dict]] = {}
    for r in table.to_pylist():
        tau = r["tau"] if np.isfinite(r["tau"]) else None  # NaN != NaN would split the baselines per seed
        groups.setdefault((r["selector"], r["mode"], tau), []).append(r)
    lines = ["| selector | τ mode | τ | top-type acc % | mean success of chosen % | types / object | head-1 MAE |",
             "|---|---|---|---|---|---|---|"]  # fmt: skip
    for (sel, mode, tau), rs in groups.items():
        m = lambda k: float(np.mean([r[k] for r in rs]))  # noqa: E731
        tau_s = "–" if tau is None else f"{tau:g}"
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
    ap.add_argument("--rate-scale", type=float, default=1.0,
                    help="multiply every true success probability (0.35: the low-success regime of our Stage I)")
    ap.add_argument("--selectors", nargs="+", default=None, help="subset of das_soft das_threshold0.5 das_relative "
                    "das_soft_k3 single (default: all)")  # fmt: skip
    ap.add_argument("--out", type=Path, default=None, help="write head1_targets.parquet / .md here")
    args = ap.parse_args(argv)
    base = SelectorConfig(hidden=128, head_hidden=64, max_iter=args.max_iter, val_fraction=0.0, ckpt_every=10_000)
    extra = {"selectors": args.selectors} if args.selectors else {}
    table = compare_head1_targets(args.seeds, base=base, data_kwargs={"rate_scale": args.rate_scale}, **extra)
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
