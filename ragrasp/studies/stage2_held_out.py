"""One measurement on held-out objects of a head-1 variant chosen on the validation split.

`ragrasp.das.validate` picks a variant and τ reading on training objects only (its declared rule:
most types per object at τ = 1.0 within the tolerance of single-label). This module measures that
pick once on the finished run's held-out scenes, the way Stage II measures its own DAS:

1. the variant is trained on *all* training scenes (the run's Stage II selector settings plus the
   variant's overrides, the same seed), like Stage II's DAS;
2. its type plan for the held-out scenes (``--tau`` in ``--mode``) is GAI-sampled with the run's
   +Comp model, D^succ, Stage III settings and 100-candidate budget, and simulated;
3. Table 2's metrics (95 % bootstrap intervals over objects) are written next to the run's own
   single-label and DAS τ = 1.0 rows, read from Stage II's results (found by plan hash, so they are
   the very grasps Stage II simulated; a missing one means the run's Stage II is not finished).

``python -m ragrasp.studies.stage2_held_out --profile demo --variant relative_threshold0.5_saturating``
writes ``<run>/das/head1_variants/held_out_<variant>_tau<τ>_<mode>/table2.{md,parquet}`` and prints
the rows as JSON (last line). Per-grasp results are kept; a rerun with the same inputs reuses them.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ragrasp.atomic import write_text
from ragrasp.das.data import SuccessTable
from ragrasp.das.model import SelectorConfig
from ragrasp.das.select import DasSelector, SingleLabelSelector, retrieved_inputs
from ragrasp.das.tables import write_table2
from ragrasp.das.train import load_selector, train_selector
from ragrasp.das.validate import VARIANTS, variant_config
from ragrasp.models.sampling import parse_scene_id
from ragrasp.stage2.plans import Plan, plan_hash, plan_of

__all__ = ["measure_variant"]


def _stage2_results(das_dir: Path, plan: Plan, row: str) -> pa.Table:
    path = das_dir / "results" / f"{plan_hash(plan)}.parquet"
    if not path.exists():
        raise FileNotFoundError(f"{path}: Stage II's results for the {row} row are missing; finish the run's "
                                "Stage II first (python -m flows.das --profile <profile>)")  # fmt: skip
    return pq.read_table(path)


def measure_variant(prof, variant: str, tau: float = 1.0, mode: str = "float32", workers: int = 2) -> tuple[pa.Table, Path]:
    """Train ``variant`` on the run's training scenes, GAI-sample and simulate its held-out plan; the
    Table 2 rows (run's single-label, run's DAS τ = 1.0, the variant) and the output folder."""
    import torch

    from ragrasp.gai.conditioning import scene_features
    from ragrasp.studies.gai_tune import RetrievalSetting, TunedRun
    from ragrasp.validation import validate_config

    if variant not in VARIANTS:
        raise ValueError(f"variant {variant!r}: expected one of {sorted(VARIANTS)}")
    torch.set_num_threads(1)
    run = TunedRun(prof, workers=workers)
    das_dir = prof.run_dir / "das"
    out = das_dir / "head1_variants" / f"held_out_{variant}_tau{tau:g}_{mode}"
    table = SuccessTable.from_ledger(run.gai / "stage1_ledger.parquet")
    base = validate_config(SelectorConfig, {**prof.stage2.selector, "kind": "das", "seed": prof.stage2.seed},
                           "stage2.selector")  # fmt: skip
    net = load_selector(train_selector(variant_config(base, VARIANTS[variant]), run.index, table, out / "selector"))
    scenes = run.held_out_scenes()
    feats = scene_features(run.net, run.clouds, scenes)
    exclude = [(parse_scene_id(s)[0],) for s in scenes]
    keep, seed = prof.learning.keep, prof.stage2.seed
    plan = plan_of(DasSelector(net, float(tau), mode), feats, retrieved_inputs(net, run.index, table, feats, exclude),
                   scenes, keep, seed)  # fmt: skip
    # the run's own rows: Stage II's selectors re-planned exactly as Stage II planned them
    run_das = load_selector(das_dir / "das" / "checkpoint.pt")
    run_single = load_selector(das_dir / "single" / "checkpoint.pt")
    run_s = retrieved_inputs(run_das, run.index, table, feats, exclude)
    rows = {"single (run)": _stage2_results(das_dir, plan_of(SingleLabelSelector(run_single), feats, None, scenes,
                                                             keep, seed), "single"),
            "das_tau1 (run)": _stage2_results(das_dir, plan_of(DasSelector(run_das, 1.0), feats, run_s, scenes, keep,
                                                               seed), "das_tau1")}  # fmt: skip
    s3 = prof.stage3  # Stage III's retrieval settings and seed, as Stage II samples its plans
    rows[f"das_{variant}_tau{tau:g}_{mode}"] = run.gai_results(RetrievalSetting(s3.n_retr, s3.fill, s3.jitter), scenes,
                                                               (), out, plan=plan)  # fmt: skip
    pq_path, md_path = write_table2(rows, out, n_boot=prof.stage3.bootstrap, seed=seed)
    note = (f"\n{len(scenes)} held-out scenes. The variant and its τ reading were chosen on the validation split of "
            "training objects (`python -m ragrasp.studies.das_validate`: the run's das/head1_variants/validation.md); this is its "
            "one measurement on held-out objects. The (run) rows are Stage II's own grasps.\n")  # fmt: skip
    write_text(md_path.read_text() + note, md_path)
    return pq.read_table(pq_path), out


def main(argv: Sequence[str] | None = None) -> int:
    from ragrasp.config import load_profile

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--storage-root", default=None, help="the finished run's storage root (default: the profile's)")
    ap.add_argument("--variant", required=True, choices=sorted(VARIANTS))
    ap.add_argument("--tau", type=float, default=1.0)
    ap.add_argument("--mode", default="float32", choices=["exact", "float32"])
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    prof = load_profile(a.profile, {"storage_root": a.storage_root} if a.storage_root else None)
    table, out = measure_variant(prof, a.variant, a.tau, a.mode, a.workers)
    print((out / "table2.md").read_text())
    print(json.dumps(table.to_pylist(), default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
