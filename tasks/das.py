"""Stage II tasks: the two selectors (DAS and the single-label baseline), every selector's type plans
for the test scenes, and the Table 2 / Fig. 6 report. Sampling and evaluation reuse `tasks.gai`."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import torch
from prefect import task
from prefect.artifacts import create_markdown_artifact

from ragrasp.atomic import write_parquet, write_text
from ragrasp.das import DasSelector, SelectorConfig, SuccessTable, load_selector, retrieved_inputs, standard_selectors
from ragrasp.das import train_selector, write_fig6, write_table2
from ragrasp.das.validate import operating_points, validate_variants, validation_markdown
from ragrasp.gai.config import Stage2Config
from ragrasp.gai.conditioning import model_and_clouds, scene_features
from ragrasp.models.sampling import parse_scene_id
from ragrasp.reports.das_tau import write_tau_diagnostics
from ragrasp.retrieval.index import RetrievalIndex
from ragrasp.stage2.plans import Plan, oracle_table, plan_of
from tasks.common import cached_options
from tasks.gai import GAI_CODE

#: Stage II tasks depend on the GAI stack plus the selector library and its glue.
DAS_CODE = (*GAI_CODE, "das", "stage2")


@task(name="train-selector", **cached_options(code=DAS_CODE))
def train_selector_task(cfg: SelectorConfig, index_dir: Path, ledger_path: Path, out_dir: Path) -> Path:
    """Train (or resume) one selector on the training scenes' features and their D^succ statistics."""
    torch.set_num_threads(1)
    return train_selector(cfg, RetrievalIndex.load(index_dir), SuccessTable.from_ledger(ledger_path), out_dir)


@task(name="choose-operating-points", **cached_options(code=DAS_CODE))
def operating_points_task(cfg: SelectorConfig, index_dir: Path, ledger_path: Path, out_dir: Path, stage2: Stage2Config,
                          keep: int) -> dict[str, float | None]:  # fmt: skip
    """τ of "Ours(div)" / "Ours(succ)" from a validation split of the training objects (no held-out data):
    the configured selector and the single-label baseline retrained without V, scored on V's ledger."""
    torch.set_num_threads(1)
    table = validate_variants(RetrievalIndex.load(index_dir), SuccessTable.from_ledger(ledger_path), cfg, out_dir,
                              variants={"das": {}}, val_fraction=stage2.val_fraction, keep=keep, taus=stage2.taus,
                              seed=stage2.seed)  # fmt: skip
    points = operating_points(table, "das", "exact", stage2.tolerance)
    write_parquet(table, out_dir / "validation.parquet")
    rule = (f"succ = highest expected success; div = most types / object within {stage2.tolerance:g} points of "
            "single-label; exact τ of the DAS sweep")  # fmt: skip
    write_text(validation_markdown(table, {"operating_points": points}, "DAS τ on a validation split of training objects",
                                   rule), out_dir / "validation.md")  # fmt: skip
    return points


def _selector_inputs(das, comp_ckpt: Path, index_dir: Path, ledger_path: Path, test_scenes: list[str],
                     pointcloud_root: Path):  # fmt: skip
    """(test features, s^retr, the training ledger's success table) of the held-out scenes, exactly as
    every selector sees them."""
    net, _, clouds = model_and_clouds(comp_ckpt, pointcloud_root)
    feats = scene_features(net, clouds, test_scenes)
    table = SuccessTable.from_ledger(ledger_path, das.type_ids)
    s_retr = retrieved_inputs(das, RetrievalIndex.load(index_dir), table, feats,
                              exclude_objects=[(parse_scene_id(s)[0],) for s in test_scenes])  # fmt: skip
    return feats, s_retr, table


@task(name="type-plans", **cached_options(code=DAS_CODE))
def type_plans_task(das_ckpt: Path, single_ckpt: Path, *, comp_ckpt: Path, index_dir: Path, ledger_path: Path,
                    oracle_results: Path, test_scenes: list[str], pointcloud_root: Path, cfg: Stage2Config,
                    keep: int, points: dict[str, float | None] | None = None) -> dict[str, Plan]:  # fmt: skip
    """{selector name: {test scene: {type: kept grasps}}} for single-label, random, oracle and DAS at
    every tau of ``cfg`` (the whole Stage II section is keyed: a changed selector setting retrains into
    the same checkpoint path, so the path alone would serve stale plans)."""
    torch.set_num_threads(1)
    das, single = load_selector(das_ckpt), load_selector(single_ckpt)
    feats, s_retr, _ = _selector_inputs(das, comp_ckpt, index_dir, ledger_path, test_scenes, pointcloud_root)
    selectors = standard_selectors(das, single, oracle_table(pq.read_table(oracle_results), das.type_ids),
                                   taus=cfg.taus)  # fmt: skip
    if cfg.float32_tau_one:
        sel = DasSelector(das, 1.0, "float32", name="das_tau1_float32")
        selectors[sel.name] = sel
    for point, tau in (points or {}).items():  # same plans as the sweep's τ: sampled once (plan hash)
        if tau is not None:
            sel = DasSelector(das, float(tau), name=f"das_{point}_tau{float(tau):g}")
            selectors[sel.name] = sel
    return {name: plan_of(sel, feats, s_retr, test_scenes, keep, cfg.seed) for name, sel in selectors.items()}


@task(name="report-table2")
def table2_task(result_paths: dict[str, Path], taus: dict[str, float], out_dir: Path, n_boot: int, seed: int,
                title: str) -> dict:  # fmt: skip
    """Table 2 (every selector) and Fig. 6 (the exact-mode DAS sweep, single / random as references)."""
    results = {m: pq.read_table(p) for m, p in result_paths.items()}
    t2_pq, t2_md = write_table2(results, out_dir, n_boot=n_boot, seed=seed)
    refs = {k: results[k] for k in ("single", "random") if k in results}
    f6_pq, f6_png = write_fig6({taus[m]: results[m] for m in taus}, out_dir, references=refs, n_boot=n_boot, seed=seed)
    create_markdown_artifact(key="".join(c if c.isalnum() else "-" for c in title.lower()).strip("-") + "-table2",
                             markdown=t2_md.read_text(), description=title)  # fmt: skip
    return {"table2": t2_pq, "table2_md": t2_md, "fig6": f6_pq, "fig6_png": f6_png}


@task(name="tau-diagnostics")
def tau_diagnostics_task(das_ckpt: Path, *, comp_ckpt: Path, index_dir: Path, ledger_path: Path, oracle_results: Path,
                         test_scenes: list[str], pointcloud_root: Path, taus: list[float], table2_path: Path,
                         out_dir: Path) -> Path:  # fmt: skip
    """Why Table 2's τ rows look as they do (`ragrasp.reports.das_tau`): head-1 admission per τ on the
    held-out scenes, feasible types per scene, the τ = 1.0 target. Not cached: seconds, no simulation."""
    torch.set_num_threads(1)
    das = load_selector(das_ckpt)
    feats, s_retr, train = _selector_inputs(das, comp_ckpt, index_dir, ledger_path, test_scenes, pointcloud_root)
    multi, _ = das.logits(feats, s_retr)
    held = oracle_table(pq.read_table(oracle_results), das.type_ids)
    held_rates = held.rates[held.rows(test_scenes, where="type-unconditioned GAI evaluation")]  # the logits' row order
    _, md = write_tau_diagnostics(multi, taus, train.rates, held_rates, pq.read_table(table2_path), out_dir)
    return md
