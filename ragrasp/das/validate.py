"""DAS settings chosen on a validation split of the *training* objects, never on held-out ones.

Table 2 measures selectors on held-out objects once; which head-1 targets, schedule and τ reading
(exact logits or float32 sigmoids, `ragrasp.das.select`) to report is decided here, on a finished run:

1. a seeded ``val_fraction`` of the run's training objects becomes the validation split V;
2. every variant (and the single-label baseline) is trained on the other training objects only
   (their own index rows and Stage I ledger rows; leave-self-out retrieval among them);
3. V's scenes get their s^retr from those objects alone, as held-out scenes would, and each
   selector's type plan (``keep`` grasps per scene) is scored with V's own Stage I ledger rates
   as the truth: the expected success of the chosen types and the distinct types per object.

Nothing is simulated, so this is cheap (seconds per variant) and it never reads a held-out verdict;
the caveat is that Stage I rates come from +Comp random latents, not from GAI sampling, so the
numbers rank variants rather than predict Table 2.

Stage II's τ operating points (``das/validate/``, `tasks.das`) come from `validate_variants`; the
study `ragrasp.studies.das_validate` runs it by hand over head-1 variants on a finished run or a
synthetic ledger.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pyarrow as pa

from ragrasp.das.data import SuccessTable, retrieved_rates
from ragrasp.das.model import SelectorConfig
from ragrasp.das.select import (TABLE2_TAUS, DasSelector, OracleSelector, RandomSelector, SingleLabelSelector,
                                TypeSelector)
from ragrasp.das.train import load_selector, split_objects, train_selector
from ragrasp.retrieval.index import RetrievalIndex

__all__ = ["VARIANTS", "can_validate", "operating_points", "pick", "plan_scores", "subset_index", "validate_variants",
           "validation_markdown"]

#: Named head-1 variants (overrides of the run's Stage II selector settings). "saturating" schedules
#: drop weight decay and train 4x longer so that confident head-1 logits can pass float32 saturation.
VARIANTS: dict[str, dict] = {
    "relative": {},
    "relative_saturating": {"weight_decay": 0.0, "max_iter_factor": 4},
    "relative_threshold0.5_saturating": {"head1_targets": "relative_threshold", "head1_bar": 0.5,
                                         "weight_decay": 0.0, "max_iter_factor": 4},  # fmt: skip
    "relative_threshold0.8_saturating": {"head1_targets": "relative_threshold", "head1_bar": 0.8,
                                         "weight_decay": 0.0, "max_iter_factor": 4},  # fmt: skip
    # binary targets on the base schedule (with --set, e.g. a long constant-lr schedule without weight decay)
    "relative_threshold0.5": {"head1_targets": "relative_threshold", "head1_bar": 0.5},
    "relative_threshold0.8": {"head1_targets": "relative_threshold", "head1_bar": 0.8},
}

#: what ``--variants`` runs by default (the binary-target variants without a schedule change are opt-in)
DEFAULT_VARIANTS = ("relative", "relative_saturating", "relative_threshold0.5_saturating",
                    "relative_threshold0.8_saturating")


def can_validate(object_ids: Sequence[str], val_fraction: float, split_seed: int = 0) -> bool:
    """Whether a validation split leaves >= 2 training objects (leave-self-out retrieval needs them)."""
    return len(set(object_ids)) - len(split_objects(tuple(object_ids), val_fraction, split_seed)) >= 2


def subset_index(index: RetrievalIndex, keep_objects: set[str]) -> RetrievalIndex:
    """The index rows of ``keep_objects`` only (order kept)."""
    rows = [i for i, o in enumerate(index.object_ids) if o in keep_objects]
    return RetrievalIndex(tuple(index.scene_ids[i] for i in rows), tuple(index.object_ids[i] for i in rows),
                          index.features[rows])  # fmt: skip


def variant_config(base: SelectorConfig, overrides: Mapping) -> SelectorConfig:
    """``base`` with a variant's overrides (``max_iter_factor`` scales the base schedule)."""
    over = dict(overrides)
    factor = int(over.pop("max_iter_factor", 1))
    return base.model_copy(update={**over, "max_iter": base.max_iter * factor})


def chosen_rates(picks: np.ndarray, truth: np.ndarray, type_ids: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """(column of each pick on ``type_ids``' axis, the rate ``truth`` (m, T) gives it) for a type plan
    ``picks`` (m, n_grasps) of taxonomy ids."""
    col = {int(t): j for j, t in enumerate(type_ids)}
    cols = np.vectorize(col.__getitem__)(picks)
    return cols, np.take_along_axis(truth, cols, axis=1)


def plan_types_per_object(picks: np.ndarray, objects: Sequence[str]) -> float:
    """Mean number of distinct types a plan gives each object (all its scenes pooled)."""
    per_object: dict[str, set[int]] = {}
    for o, row in zip(objects, picks):
        per_object.setdefault(o, set()).update(int(x) for x in row)
    return float(np.mean([len(v) for v in per_object.values()]))


def plan_scores(picks: np.ndarray, truth: np.ndarray, type_ids: Sequence[int], objects: Sequence[str]) -> dict[str, float]:
    """Expected success % of the chosen types (``truth``: (m, T) rates, NaN counts as 0) and distinct
    types per object, for a type plan ``picks`` (m, n_grasps)."""
    _, chosen = chosen_rates(picks, np.nan_to_num(truth, nan=0.0), type_ids)
    return {"expected_success": 100.0 * float(chosen.mean()), "types_per_object": plan_types_per_object(picks, objects)}


def validate_variants(
    index: RetrievalIndex,
    table: SuccessTable,
    base: SelectorConfig,
    out_dir: str | Path,
    *,
    variants: Mapping[str, Mapping] = VARIANTS,
    val_fraction: float = 0.25,
    split_seed: int = 0,
    keep: int = 10,
    taus: Sequence[float] = TABLE2_TAUS,
    seed: int = 0,
) -> pa.Table:
    """One row per (selector, τ mode, τ) on V; selectors are cached (resumed) under ``out_dir``."""
    out_dir = Path(out_dir)
    val = split_objects(index.object_ids, val_fraction, split_seed)
    if not can_validate(index.object_ids, val_fraction, split_seed):
        raise ValueError(f"a validation split of {len(set(index.object_ids))} training objects leaves fewer than 2 "
                         "to train on (DAS validation needs >= 3 training objects)")  # fmt: skip
    train_index = subset_index(index, set(index.object_ids) - val)
    vrows = [i for i, o in enumerate(index.object_ids) if o in val]
    v_scenes = [index.scene_ids[i] for i in vrows]
    v_objects = [index.object_ids[i] for i in vrows]
    v_feats = index.features[vrows]
    truth = table.rates[table.rows(v_scenes, where="validation ledger")]
    fixed = {"val_fraction": 0.0, "seed": int(seed)}
    rows: list[dict] = []

    def add(selector: TypeSelector, name: str, mode: str, tau: float, s: np.ndarray | None) -> None:
        picks = selector.select(v_feats, s, keep, seed, scene_ids=v_scenes)
        rows.append({"selector": name, "mode": mode, "tau": float(tau), "n_val_objects": len(val),
                     "n_val_scenes": len(v_scenes), **plan_scores(picks, truth, selector.type_ids, v_objects)})  # fmt: skip

    single_cfg = base.model_copy(update={**fixed, "kind": "single"})
    single = load_selector(train_selector(single_cfg, train_index, table, out_dir / "single"))
    add(SingleLabelSelector(single), "single", "-", float("nan"), None)
    add(RandomSelector(single.type_ids), "random", "-", float("nan"), None)
    add(OracleSelector(table), "oracle", "-", float("nan"), None)  # V's own best type: the upper bound
    for name, over in variants.items():
        cfg = variant_config(base, {**over, **fixed, "kind": "das"})
        net = load_selector(train_selector(cfg, train_index, table, out_dir / name))
        s = retrieved_rates(train_index, table, v_feats, k=cfg.k_retrieved, weighting=cfg.weighting)[0]
        for mode in ("exact", "float32"):
            for tau in taus:
                add(DasSelector(net, float(tau), mode), name, mode, float(tau), s)
    return pa.Table.from_pylist(rows)


def pick(table: pa.Table, tolerance: float = 2.0) -> dict:
    """The declared rule: among (variant, mode) readings of τ = 1.0 whose expected success is within
    ``tolerance`` points of single-label, the most types per object (ties: table order, so the
    default variant wins a tie)."""
    rows = table.to_pylist()
    single = next(r for r in rows if r["selector"] == "single")
    ok = [r for r in rows if r["tau"] == 1.0 and r["expected_success"] >= single["expected_success"] - tolerance]
    if not ok:
        return {"selector": None, "reason": f"no τ = 1.0 reading within {tolerance} points of single-label"}
    best = max(ok, key=lambda r: r["types_per_object"])  # max keeps the first of equals
    return {"selector": best["selector"], "mode": best["mode"], "expected_success": best["expected_success"],
            "types_per_object": best["types_per_object"], "single_expected_success": single["expected_success"],
            "single_types_per_object": single["types_per_object"]}  # fmt: skip


def operating_points(table: pa.Table, selector: str = "relative", mode: str = "exact",
                     tolerance: float = 2.0) -> dict[str, float | None]:  # fmt: skip
    """The paper's two Table-2 points, read off V for one selector's τ sweep (never off held-out data):

    * ``succ``: the τ with the highest expected success (ties: the higher τ);
    * ``div``: the τ with the most types per object among those whose expected success is within
      ``tolerance`` points of single-label (ties: the higher success, then the higher τ); None if none.
    """
    rows = [r for r in table.to_pylist() if r["selector"] == selector and r["mode"] == mode]
    if not rows:
        raise ValueError(f"no rows of selector {selector!r} in mode {mode!r} in the validation table")
    single = next(r for r in table.to_pylist() if r["selector"] == "single")["expected_success"]
    succ = max(rows, key=lambda r: (r["expected_success"], r["tau"]))
    ok = [r for r in rows if r["expected_success"] >= single - tolerance]
    div = max(ok, key=lambda r: (r["types_per_object"], r["expected_success"], r["tau"])) if ok else None
    return {"succ": succ["tau"], "div": None if div is None else div["tau"]}


def validation_markdown(table: pa.Table, choice: dict, title: str,
                        rule: str = "most types / object at τ = 1.0 within 2 points of single-label") -> str:  # fmt: skip
    rows = table.to_pylist()
    n_obj, n_sc = rows[0]["n_val_objects"], rows[0]["n_val_scenes"]
    lines = [f"# {title}", "",
             f"Validation split: {n_obj} training objects ({n_sc} scenes), excluded from every selector's training",
             "and from retrieval; truth = their own Stage I per-type rates (+Comp random latents), so the",
             "numbers rank settings, they do not predict Table 2. No held-out object is read.", "",
             "| selector | τ mode | τ | expected success % | types / object |", "|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        tau = "–" if not np.isfinite(r["tau"]) else f"{r['tau']:g}"
        lines.append(f"| {r['selector']} | {r['mode']} | {tau} | {r['expected_success']:.1f} | {r['types_per_object']:.2f} |")
    lines += ["", f"Rule ({rule}): `{json.dumps(choice)}`", ""]
    return "\n".join(lines)
