"""DAS head-1 variants compared on a validation split of training objects, by hand (`ragrasp.das.validate`).

``python -m ragrasp.studies.das_validate --profile demo [--storage-root DIR] [--variants NAME ...] [--set KEY=VALUE ...]``
(or ``--synthetic RATE_SCALE --out DIR`` on a seeded synthetic ledger instead of a run) writes
``<run>/das/head1_variants/validation.{md,parquet}`` and prints JSON (last line): the rows and the variant
the declared rule picks (the issue's τ = 1.0 target read on V: most types per object at τ = 1.0
among variants whose expected success there is within ``--tolerance`` points of single-label).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import yaml

from ragrasp.atomic import write_parquet, write_text
from ragrasp.das.data import SuccessTable
from ragrasp.das.model import SelectorConfig
from ragrasp.das.validate import DEFAULT_VARIANTS, VARIANTS, pick, validate_variants, validation_markdown
from ragrasp.retrieval.index import RetrievalIndex

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    import torch

    from ragrasp.config import load_profile
    from ragrasp.validation import validate_config

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="demo")
    ap.add_argument("--storage-root", default=None, help="the finished run's storage root (default: the profile's)")
    ap.add_argument("--variants", nargs="+", default=list(DEFAULT_VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--val-fraction", type=float, default=0.25)
    ap.add_argument("--tolerance", type=float, default=2.0)
    ap.add_argument("--set", nargs="+", default=[], metavar="KEY=VALUE",
                    help="selector settings on top of the profile's (e.g. max_iter=20000 lr_min=0.001 weight_decay=0)")
    ap.add_argument("--synthetic", type=float, default=None, metavar="RATE_SCALE",
                    help="use a seeded synthetic ledger (`ragrasp.studies.das_synthetic`, 40 training objects) instead of a run")
    ap.add_argument("--out", type=Path, default=None, help="output folder (needed with --synthetic)")
    args = ap.parse_args(argv)
    try:
        overrides = {k: yaml.safe_load(v) for k, v in (item.split("=", 1) for item in args.set)}
    except ValueError:
        ap.error(f"--set takes KEY=VALUE items, got {args.set}")
    if args.synthetic is not None:
        if args.out is None:
            ap.error("--synthetic needs --out DIR")
        from ragrasp.studies.das_synthetic import synthetic_type_data

        data = synthetic_type_data(seed=0, rate_scale=args.synthetic, n_train_objects=40)
        index, table, keep, seed, name = data.index, data.table, 10, 0, f"synthetic (rate scale {args.synthetic:g})"
        base_settings: dict = {}
        out = args.out
    else:
        prof = load_profile(args.profile, {"storage_root": args.storage_root} if args.storage_root else None)
        gai = prof.run_dir / "gai"
        index = RetrievalIndex.load(gai / "index")
        table = SuccessTable.from_ledger(gai / "stage1_ledger.parquet")
        keep, seed, name, base_settings = prof.learning.keep, prof.stage2.seed, prof.name, dict(prof.stage2.selector)
        out = args.out or prof.run_dir / "das" / "head1_variants"  # (Stage II's own τ choice writes das/validate/)
    base = validate_config(SelectorConfig, {**base_settings, **overrides, "seed": seed}, "selector settings")
    result = validate_variants(index, table, base, out, variants={k: VARIANTS[k] for k in args.variants},
                               val_fraction=args.val_fraction, keep=keep, seed=seed)  # fmt: skip
    choice = pick(result, args.tolerance)
    md = validation_markdown(result, choice, f"{name}: DAS settings on a validation split of training objects")
    write_parquet(result, out / "validation.parquet")
    write_text(md, out / "validation.md")
    print(md)
    print(json.dumps({"choice": choice, "rows": result.to_pylist()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
