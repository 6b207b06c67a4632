"""DAS benchmark (a command, not a test): `python -m ragrasp.bench.das [--profile gai]`.

The same profile and cache as `ragrasp.bench.gai`: runs `python -m flows.full_pipeline` in a
subprocess (or, with ``--summary-only``, only reads a finished run), then prints, as the last line,
one JSON object from Stage II's own outputs (`<run>/das/table2.parquet`, `fig6.parquet`):
single_gsr / single_d (the single-label classifier), das_gsr / das_d (DAS at tau = 1.0, exact
probabilities: by construction the single-label head, see `ragrasp.das.select`), das_f32_gsr /
das_f32_d (tau = 1.0 with float32 sigmoids, the saturation behaviour), random_gsr / random_d,
oracle_gsr, tau_sweep (list of {tau, gsr, d, types_per_object}), div_tau / div_gsr / div_d and
succ_tau / succ_gsr / succ_d (the paper's "Ours(div)" and "Ours(succ)" rows, τ chosen on a
validation split of training objects: `ragrasp.das.validate`), minutes and first_run_minutes.
"""

from __future__ import annotations

import pyarrow.parquet as pq

from ragrasp.bench.gai import pipeline_bench


def summarize(run_dir) -> dict:
    das = run_dir / "das"
    rows = {r["method"]: r for r in pq.read_table(das / "table2.parquet").to_pylist()}
    get = lambda m, k: rows[m][k] if m in rows else float("nan")  # noqa: E731
    sweep = [{"tau": r["tau"], "gsr": r["gsr"], "d": r["d"], "types_per_object": r["types_per_object"]}
             for r in pq.read_table(das / "fig6.parquet").to_pylist()]  # fmt: skip
    return {"single_gsr": get("single", "gsr"), "single_d": get("single", "d"),
            "das_gsr": get("das_tau1", "gsr"), "das_d": get("das_tau1", "d"),
            "das_f32_gsr": get("das_tau1_float32", "gsr"), "das_f32_d": get("das_tau1_float32", "d"),
            "random_gsr": get("random", "gsr"), "random_d": get("random", "d"), "oracle_gsr": get("oracle", "gsr"),
            "tau_sweep": sweep, **_operating_points(rows)}  # fmt: skip


def _operating_points(rows: dict[str, dict]) -> dict:
    """div_* / succ_*: the Table-2 rows whose τ was chosen on a validation split (``das_div_tau<τ>``)."""
    out = {}
    for point in ("div", "succ"):
        name = next((m for m in rows if m.startswith(f"das_{point}_tau")), None)
        r = rows.get(name, {})
        out.update({f"{point}_tau": float(name.rsplit("tau", 1)[1]) if name else None,
                    f"{point}_gsr": r.get("gsr", float("nan")), f"{point}_d": r.get("d", float("nan"))})  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    return pipeline_bench(__doc__, summarize, argv)


if __name__ == "__main__":
    raise SystemExit(main())
