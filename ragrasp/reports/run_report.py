"""The run report: one Markdown page (+ its PNGs and Parquet tables) from a run directory's artifacts.

Sections appear when their artifacts exist (a tiny run without Fig. 5 snapshots still gets a report):
Table 4 (GAI ablation), Fig. 5, Table 2, Fig. 6 and the τ diagnostics (type-conditioned, DAS), Table 3 (per-type,
type-unconditioned, with the GAI row), the Stage I yield per type,
wall time per stage and the commit of every run. `write_run_report(run_dir, out_dir)` copies the
referenced files next to the page, so ``out_dir`` (e.g. ``docs/results/<profile>``) is self-contained.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ragrasp.atomic import atomic_path, write_parquet, write_text
from ragrasp.dataset.schema import type_name
from ragrasp.gai.origin import RETRIEVAL_ROWS, origin_markdown, origin_table
from ragrasp.reports.timings import from_empty_minutes, read_timings, utilisation

__all__ = ["write_run_report"]


def _copy(src: Path, out_dir: Path, name: str | None = None) -> str:
    name = name or src.name
    with atomic_path(out_dir / name) as tmp:
        shutil.copyfile(src, tmp)
    return name


def _stage1_section(ledger: Path) -> list[str]:
    t = pq.read_table(ledger)
    per = t.group_by("type_id").aggregate([("n_evaluated", "sum"), ("n_success", "sum"), ("scene_id", "count")])
    lines = ["## Stage I yield per type (D^succ)", "", f"{t.num_rows} (training scene, type) rows from `{ledger.name}`.", "",
             "| type | scenes | evaluated | successes | success rate % |", "|---|---|---|---|---|"]  # fmt: skip
    tot_e = tot_s = 0
    for r in per.sort_by("type_id").to_pylist():
        e, s = r["n_evaluated_sum"], r["n_success_sum"]
        tot_e, tot_s = tot_e + e, tot_s + s
        lines.append(f"| {r['type_id']} {type_name(r['type_id'])} | {r['scene_id_count']} | {e} | {s} | {100 * s / max(e, 1):.1f} |")
    lines.append(f"| **all** | | {tot_e} | {tot_s} | {100 * tot_s / max(tot_e, 1):.1f} |")
    return lines + [""]


def _origin_section(gai: Path, out_dir: Path) -> list[str]:
    """Kept grasps of the retrieval rows by origin (retrieved vs random fill), when the shards record it."""
    tables = []
    for samples, results, method in RETRIEVAL_ROWS:
        if (gai / samples).is_dir() and (gai / results).exists():
            t = origin_table(gai / samples, pq.read_table(gai / results), method)
            if t is not None:
                tables.append(t)
    if not tables:
        return []
    write_parquet(pa.concat_tables(tables), out_dir / "table4_origin.parquet")
    return ["### Where the retrieval rows' kept grasps came from", "",
            "Each (scene, type) ranks the same candidate budget; retrieval supplies what it can, random latents "
            "fill the rest, and the likelihood ranking keeps the top ones. Per origin: kept grasps and their "
            "success (data: `table4_origin.parquet`, per type).", "", origin_markdown(tables), ""]


def _timing_section(run_dir: Path) -> list[str]:
    runs = read_timings(run_dir)
    if not runs:
        return []
    stages = list(dict.fromkeys(k for r in runs for k in r["stages_s"]))
    lines = ["## Wall time per stage (minutes)", "", "Every run of this profile's pipeline in this storage root; "
             "later runs are served from the cache; *interrupted* runs stopped after the stages shown "
             f"(from empty storage to the first complete run: {from_empty_minutes(runs):.1f} min).", "",
             "| started (UTC) | commit | " + " | ".join(stages) + " | total |", "|" + "---|" * (len(stages) + 3)]  # fmt: skip
    for r in runs:
        cells = [f"{r['stages_s'][s] / 60:.1f}" if s in r["stages_s"] else "–" for s in stages]
        mark = "" if r.get("complete", True) else " *interrupted*"
        lines.append(f"| {r['started']}{mark} | `{r['commit']}` | " + " | ".join(cells) + f" | {r['total_s'] / 60:.1f} |")
    return lines + [""] + _utilisation_lines(runs, stages) + _machine_lines(runs)


def _machine_lines(runs: list[dict]) -> list[str]:
    """The machine of every run that recorded one (CPU, BLAS kernel, torch kernel and threads): the
    same code and seeds gave different figures on different CPUs (issue #34), so a figure names its machine."""
    rows = [r for r in runs if isinstance(r.get("machine"), dict) and "cpu_model" in r["machine"]]
    if not rows:
        return []
    lines = ["Machine of each run (what the floats may depend on besides code and seeds):", "",
             "| started (UTC) | CPU | vector flags | BLAS (kernel, threads) | torch (CPU kernel, threads) |", "|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        m, t = r["machine"], r["machine"].get("torch") or {}
        torch_cell = (f"{t.get('version', '?')} ({t.get('cpu_capability', '?')}, BLAS {t.get('blas') or '?'}, "
                      f"{t.get('num_threads', '?')} threads)") if t else "–"  # fmt: skip
        lines.append(f"| {r['started']} | {m['cpu_model']} ({m.get('cores', '?')} cores) | {' '.join(m.get('cpu_flags', []))} "
                     f"| {m.get('blas', '?')} | {torch_cell} |")  # fmt: skip
    return lines + [""]


def _utilisation_lines(runs: list[dict], stages: list[str]) -> list[str]:
    """Core utilisation per stage (CPU seconds of the run's process tree / (wall x cores)); runs
    recorded before it was measured are left out."""
    rows = [(r, utilisation(r)) for r in runs]
    rows = [(r, u) for r, u in rows if u]
    if not rows:
        return []
    lines = ["Core utilisation per stage: CPU seconds of the run's process tree / (wall seconds x cores); "
             "1.00 = every core busy the whole stage.", "",
             "| started (UTC) | cores | " + " | ".join(stages) + " |", "|" + "---|" * (len(stages) + 2)]  # fmt: skip
    for r, u in rows:
        cells = [f"{u[s]:.2f}" if s in u else "–" for s in stages]
        lines.append(f"| {r['started']} | {r['cores']} | " + " | ".join(cells) + " |")
    return lines + [""]


def write_run_report(run_dir: str | os.PathLike, out_dir: str | os.PathLike, title: str | None = None) -> Path:
    """Write ``README.md`` and the files it shows into ``out_dir``; returns the page's path."""
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    gai, models = run_dir / "gai", run_dir / "models"
    lines = [f"# {title or 'Run report: ' + run_dir.name}", "",
             "Generated by the pipeline's report step (`ragrasp.reports.run_report`) from this run's artifacts.", ""]  # fmt: skip
    if (gai / "table4.md").exists():
        lines += [(gai / "table4.md").read_text(), ""]
        for f in ("table4.parquet", "table4_paired.parquet"):
            if (gai / f).exists():
                _copy(gai / f, out_dir)
        lines += _origin_section(gai, out_dir)
    if (gai / "round1" / "flywheel.md").exists():  # Stage I+: what round 1 trained on, Stage I's yield per round
        lines += [(gai / "round1" / "flywheel.md").read_text(), ""]
    if (gai / "fig5" / "fig5.png").exists():
        lines += ["## Fig. 5: success over training iterations, with and without GAI", "",
                  f"![Fig. 5]({_copy(gai / 'fig5' / 'fig5.png', out_dir)})", "",
                  f"Data: `{_copy(gai / 'fig5' / 'fig5.parquet', out_dir)}`.", ""]  # fmt: skip
    das = run_dir / "das"
    if (das / "table2.md").exists():
        lines += [(das / "table2.md").read_text().replace("\n# ", "\n## "), ""]
        _copy(das / "table2.parquet", out_dir)
    if (das / "validate" / "validation.md").exists():  # how the div / succ rows got their τ
        text = (das / "validate" / "validation.md").read_text().split("\n", 1)[1]
        lines += ["### How Table 2's div / succ τ were chosen (validation split of training objects)", text, ""]
        _copy(das / "validate" / "validation.parquet", out_dir, "das_validation.parquet")
    if (das / "fig6.png").exists():
        lines += ["## Fig. 6: GSR and diversity D against the DAS threshold τ", "",
                  f"![Fig. 6]({_copy(das / 'fig6.png', out_dir)})", "", f"Data: `{_copy(das / 'fig6.parquet', out_dir)}`.", ""]  # fmt: skip
    if (das / "tau_diagnostics.md").exists():  # why the τ rows look as they do (`ragrasp.reports.das_tau`)
        lines += [(das / "tau_diagnostics.md").read_text(), ""]
        _copy(das / "tau_diagnostics.parquet", out_dir)
    if (models / "table3.md").exists():
        lines += ["## Type-unconditioned per-type success (Table 3 shape)", "",
                  (models / "table3.md").read_text().replace("## ", "### "), ""]  # fmt: skip
        _copy(models / "table3.parquet", out_dir)
    if (gai / "stage1_ledger.parquet").exists():
        lines += _stage1_section(gai / "stage1_ledger.parquet")
        _copy(gai / "stage1_ledger.parquet", out_dir)
    lines += _timing_section(run_dir)
    return write_text("\n".join(lines) + "\n", out_dir / "README.md")
