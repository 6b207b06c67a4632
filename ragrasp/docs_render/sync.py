"""The numbers in README.md, docs/results/history.md and docs/performance.md, rendered from committed files.

Why: figures typed by hand into prose drift from the reports they quote. Here the README's results
table is rendered from the committed demo report (``docs/results/demo/table4.parquet``,
``table4_paired.parquet``, ``table2.parquet``) and the results history from
``docs/results/history.jsonl`` (one line per committed report: date, run commit, setting, headline
figures, each read from a report file in git history when the line was written). The rendered text
sits between ``<!-- docs_sync:NAME -->`` and ``<!-- /docs_sync:NAME -->`` markers; everything else in
those files is prose and is left alone. The benchmark figures of docs/performance.md come from
``docs/results/benchmarks.jsonl`` (one line per recorded measurement; ``ragrasp.docs_render.benchmark_records``, rendered by ``ragrasp.docs_render.benchmarks``).

    python -m ragrasp.docs_render.sync            # rewrite the marked blocks from the committed files
    python -m ragrasp.docs_render.sync --check    # exit 1 naming every file whose blocks are out of date
    python -m ragrasp.docs_render.sync --record stage1 --command "python -m ragrasp.bench.stage1 ..." \
        --conditions "quiet machine" --target "speedup>=1.7" < bench_output.txt
                                                   # append the benchmark's last JSON line, re-render

``tests/test_docs.py`` runs the check, so a committed report and the docs that quote it cannot part.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from pathlib import Path

import pyarrow.parquet as pq

from ragrasp.atomic import write_text
from ragrasp.docs_render import benchmark_records, benchmarks
from ragrasp.gai.ablation import BASE1, GAI1

__all__ = ["BLOCKS", "check", "main", "readme_results", "readme_testset", "history_table", "record", "sync"]

ROOT = Path(__file__).resolve().parents[2]
DEMO = Path("docs/results/demo")
HISTORY = Path("docs/results/history.jsonl")
TEST_LEDGER = DEMO / "test_ledger.jsonl"
#: The ledger of the demo's earlier test set (reads 1-3, before issue #32 left its shape twins out): history.
TEST_HISTORY = DEMO / "test_ledger_history_twins.jsonl"
#: The test reader's JSON keys of the README's test-set rows (label None: the row names its setting).
TEST_ROWS = (("base", "Base"), ("base_comp", "+Comp"), ("gt_ret", "+Comp+Ret (Stage 0 grasps)"), ("gai", None),
             ("paper_gai", None))  # fmt: skip
#: Paired differences shown (JSON prefix, label).
TEST_PAIRS = (("paired", "GAI − Base"), ("gai_vs_comp", "GAI − +Comp"), ("gai_vs_gt_ret", "GAI − dataset retrieval"),
              ("gai_vs_paper", "GAI − paper GAI"))  # fmt: skip
#: The flywheel's rows and pairs, shown for a read that has them (a run with ``flywheel.enabled``).
TEST_ROUND1_ROWS = (("base1", "Base₁ (flywheel: retrained on Stage 0 ∪ D^succ)"),
                    ("gai1", "GAI₁ (flywheel: round-1 +Comp, retrieving from D^succ₁)"))  # fmt: skip
TEST_ROUND1_PAIRS = (("gai1_vs_gai", "GAI₁ − GAI"), ("base1_vs_base", "Base₁ − Base"))

#: Table 4 rows shown in the README, in the paper's order, with the labels used there.
TABLE4_ROWS = (("Base", "Base"), ("Base+Comp", "+Comp"), ("Base+Comp+Ret", "+Comp+Ret (Stage 0 grasps)"),
               ("Base+Comp+Data+Ret", None),  # None: the GAI row, named by its setting
               (BASE1, "Base₁ (flywheel: retrained on Stage 0 ∪ D^succ)"),
               (GAI1, "GAI₁ (flywheel: round-1 +Comp, retrieving from D^succ₁)"))  # fmt: skip
#: Table 2 rows shown in the README (the validation-chosen operating points are found by prefix).
TABLE2_ROWS = (("single", "single-label classifier"), ("random", "random type"), ("oracle", "oracle (upper bound)"))


def _interval(r: dict, key: str = "gsr") -> str:
    return f"{r[key]:.1f} [{r[f'{key}_lo']:.1f}, {r[f'{key}_hi']:.1f}]"


def _gai_label(row: dict) -> str:
    """The GAI row named for its setting (issue #20): the report's own ``label`` column; a report from
    before that column was written at the demo profile's current Stage III setting (n_retr 3, jittered
    fill, σ 0.25; docs/results/history.md), so the profile names it."""
    if row.get("label"):
        return f"**{row['label']}**, +Comp+Ret from D^succ"
    from ragrasp.config import load_profile
    from ragrasp.gai.ablation import gai_label

    prof = load_profile("demo")
    return f"**{gai_label(prof.stage3, prof.learning.n_candidates)}**, +Comp+Ret from D^succ"


def readme_results(root: Path = ROOT) -> str:
    """Table 4 and Table 2 headline rows of the committed demo report, with 95 % object-bootstrap intervals."""
    t4 = {r["method"]: r for r in pq.read_table(root / DEMO / "table4.parquet").to_pylist()}
    pairs = {r["pair"]: r for r in pq.read_table(root / DEMO / "table4_paired.parquet").to_pylist()}
    paired = pairs["gai_vs_base"]
    t2 = {r["method"]: r for r in pq.read_table(root / DEMO / "table2.parquet").to_pylist()}
    n_obj = t4["Base"]["n_objects"]
    lines = [f"Table 4 (GAI ablation), {n_obj} held-out objects, {t4['Base']['n_grasps']} grasps per row:", "",
             "| method | GSR % [95 % CI] | D % (↓ more diverse) |", "|---|---|---|"]  # fmt: skip
    lines += [f"| {label or _gai_label(t4[m])} | {_interval(t4[m])} | {t4[m]['d']:.1f} |"
              for m, label in TABLE4_ROWS if m in t4]  # fmt: skip
    lines += ["", f"Paired per-object difference GAI − Base: **{paired['mean']:+.1f} points** "
                  f"[{paired['lo']:+.1f}, {paired['hi']:+.1f}]; GAI / Base = "
                  f"{t4['Base+Comp+Data+Ret']['gsr'] / t4['Base']['gsr']:.2f}×.", ""]  # fmt: skip
    round1 = [f"{name} **{pairs[k]['mean']:+.1f} points** [{pairs[k]['lo']:+.1f}, {pairs[k]['hi']:+.1f}]"
              for k, name in (("gai1_vs_gai", "GAI₁ − GAI"), ("base1_vs_base", "Base₁ − Base")) if k in pairs]
    if round1:
        lines += ["Flywheel (a second round on Stage 0 ∪ D^succ), paired per object: " + "; ".join(round1) + ".", ""]
    lines += [f"Table 2 (type-conditioned, DAS), {t2['single']['n_objects']} held-out objects:", "",
              "| selector | GSR % [95 % CI] | D % | types / object |", "|---|---|---|---|"]  # fmt: skip
    picked = [(m, _selector_label(m)) for m in t2 if m.startswith(("das_div_tau", "das_succ_tau"))]
    for m, label in (*TABLE2_ROWS, *picked):
        r = t2[m]
        lines.append(f"| {label} | {_interval(r)} | {r['d']:.1f} | {r['types_per_object']:.2f} |")
    return "\n".join(lines)


def _selector_label(method: str) -> str:
    """Table 2's row names as the README prints them: a validation-chosen DAS point by its objective, with
    its τ when the method names one (``das_div_tau0.7``; ``das_div`` is the objective alone)."""
    kind = _selector_kind(method)
    if kind in ("das_div", "das_succ"):
        tau = f", τ = {method.rsplit('tau', 1)[1]}" if method != kind else ""
        return f"DAS, τ chosen on validation ({kind.split('_')[1]}{tau})"
    return dict(TABLE2_ROWS).get(method, method)


def _gsr_cell(f: dict, key: str) -> str:
    if f"{key}_gsr" not in f:
        return "–"
    lo, hi = f[f"{key}_gsr_ci"]
    return f"{f[f'{key}_gsr']:.1f} [{lo:.1f}, {hi:.1f}]"


def _pair_cell(f: dict, key: str) -> str:
    if f"{key}_diff" not in f:
        return "–"
    return f"**{f[f'{key}_diff']:+.1f}** [{f[f'{key}_ci_low']:+.1f}, {f[f'{key}_ci_high']:+.1f}]"


def _gain_cell(f: dict) -> str:
    met = f["gain_rel"] is not None and f["gain_rel"] >= 1.3 and f["paired_ci_low"] > 0
    return f"{f['gain_rel']:.2f}×, {'met' if met else 'not met'}"


def _selector_kind(method: str) -> str:
    """A validation-chosen DAS point by its objective only: each read's τ differs, so τ goes in the cell."""
    return method.rsplit("_tau", 1)[0] if method.startswith(("das_div_tau", "das_succ_tau")) else method


def _selector_cell(sel: dict, kind: str) -> str:
    hit = [(m, r) for m, r in sel.items() if _selector_kind(m) == kind]
    if not hit:
        return "–"
    m, r = hit[0]
    tau = f", τ = {m.rsplit('tau', 1)[1]}" if m != kind else ""
    return f"{_interval(r)} (D {r['d']:.1f}, {r['types_per_object']:.2f} types/object{tau})"


def _test_rows(reads: list[tuple[int, dict]]) -> list[tuple[str, list[str]]]:
    """The first read of each setting as columns of one table, so settings compare side by side: Table 4
    rows, paired differences, the 1.3× target as the data says, Table 2 on the test set. A row only some
    reads have (the flywheel's) shows "–" in the others."""
    figs = [e["figures"] for _, e in reads]

    def label(key: str, fixed: str | None) -> str:
        return fixed or " / ".join(dict.fromkeys(f[f"{key}_label"] for f in figs if f"{key}_label" in f))

    rows = [("setting, commit, date", [f"`{e['profile_hash'][:10]}`, `{(e['commit'] or '?')[:7]}`, {e['date'][:10]}"
                                       for _, e in reads]),
            ("test objects / scenes", [f"{f['n_test_objects']} / {f['n_test_scenes']}" for f in figs])]  # fmt: skip
    rows += [(label(k, fixed), [_gsr_cell(f, k) for f in figs]) for k, fixed in TEST_ROWS + TEST_ROUND1_ROWS
             if any(f"{k}_gsr" in f for f in figs)]  # fmt: skip
    rows += [(f"{name} (paired, points)", [_pair_cell(f, k) for f in figs]) for k, name in TEST_PAIRS + TEST_ROUND1_PAIRS
             if any(f"{k}_diff" in f for f in figs)]  # fmt: skip
    rows.append(("GAI / Base (target ≥ 1.3×, paired interval above 0)", [_gain_cell(f) for f in figs]))
    kinds = dict.fromkeys(_selector_kind(m) for f in figs for m in (f.get("selectors") or {}))
    rows += [(f"Table 2: {_selector_label(kind)}", [_selector_cell(f.get("selectors") or {}, kind) for f in figs])
             for kind in kinds]  # fmt: skip
    return rows


def _ledger_entries(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


def _reads_table(entries: list[dict], what: str, ledger: Path) -> list[str]:
    """"<what> has been read N time(s)" and each setting's first read as a column of one table."""
    first: dict[str, tuple[int, dict]] = {}
    for k, e in enumerate(entries, 1):
        first.setdefault(e["profile_hash"], (k, e))
    reads = list(first.values())
    lines = [f"**{what} has been read {len(entries)} time(s)** ({len(first)} setting(s); "
             f"ledger [{ledger}]({ledger})). The first read of each setting, GSR % [95 % CI over objects]:", "",
             "| | " + " | ".join(f"read {k}" for k, _ in reads) + " |", "|---" * (len(reads) + 1) + "|"]  # fmt: skip
    lines += [f"| {name} | " + " | ".join(cells) + " |" for name, cells in _test_rows(reads)]
    return lines


def readme_testset(root: Path = ROOT) -> str:
    """The demo test set's reads: how many, and each setting's *first* read side by side (a later read of
    the same setting is on record in the ledger but never replaces the first in the README); then the
    earlier test set's reads (`TEST_HISTORY`, the set with shape twins of training objects), which a
    changed test set never continues: its ledger starts at read 1."""
    entries = _ledger_entries(root / TEST_LEDGER)
    if entries:
        lines = _reads_table(entries, "The demo test set", TEST_LEDGER)
    else:
        lines = [f"**The demo test set has been read 0 times** (ledger `{TEST_LEDGER}`): there are no figures of "
                 "the current test set yet."]  # fmt: skip
    history = _ledger_entries(root / TEST_HISTORY)
    if history:
        lines += ["", *_reads_table(history, "The earlier demo test set (23 objects, 7 of them shape twins of "
                                             "training objects)", TEST_HISTORY)]  # fmt: skip
    return "\n".join(lines)


def _fmt(v: list | None) -> str:
    if not v:
        return "–"
    return f"{v[0]:.1f}" if len(v) == 1 else f"{v[0]:.1f} [{v[1]:.1f}, {v[2]:.1f}]"


def history_table(root: Path = ROOT) -> str:
    """One row per line of ``docs/results/history.jsonl`` (file order)."""
    rows = [json.loads(line) for line in (root / HISTORY).read_text().splitlines() if line.strip()]
    lines = ["| date | run commit | profile | setting | held-out objects | Base GSR % | GAI GSR % | GAI − Base (paired) "
             "| single-label GSR % / D % | report |", "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        single = r.get("single_gsr_d")
        lines.append(" | ".join([
            f"| {r['date']}", f"`{r['run_commit']}`", r["profile"], r["setting"], str(r.get("held_out_objects", "–")),
            _fmt(r.get("base_gsr")), _fmt(r.get("gai_gsr")),
            (lambda p: f"{p[0]:+.1f} [{p[1]:+.1f}, {p[2]:+.1f}]")(r["paired_gai_minus_base"]),
            f"{single[0]:.1f} / {single[1]:.1f}" if single else "–", f"{r['report']}" + (f" ({r['note']})" if r.get("note") else ""),
        ]) + " |")  # fmt: skip
    return "\n".join(lines)


def _bench_block(render: Callable[[list[dict]], str]) -> Callable[[Path], str]:
    return lambda root: render(benchmark_records.load(root))


#: block name -> (file, renderer)
BLOCKS: dict[str, tuple[Path, Callable[[Path], str]]] = {
    "results": (Path("README.md"), readme_results),
    "testset": (Path("README.md"), readme_testset),
    "performance": (Path("README.md"), _bench_block(benchmarks.funnel_summary)),
    "history": (Path("docs/results/history.md"), history_table),
    **{name: (Path("docs/performance.md"), _bench_block(r)) for name, r in benchmarks.RENDERERS.items()},
}


def _pattern(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- docs_sync:{name} -->)(.*?)(<!-- /docs_sync:{name} -->)", re.S)


def _render(root: Path) -> dict[Path, tuple[str, str]]:
    """{file: (current text, text with every block re-rendered)}; a missing marker is an error."""
    out: dict[Path, tuple[str, str]] = {}
    for name, (rel, render) in BLOCKS.items():
        path = root / rel
        if not path.exists():
            raise ValueError(f"{rel}: missing (it holds the <!-- docs_sync:{name} --> block)")
        old, new = out.get(path, (path.read_text(), path.read_text()))
        if len(_pattern(name).findall(new)) > 1:
            raise ValueError(f"{rel}: more than one <!-- docs_sync:{name} --> block")
        if not _pattern(name).search(new):
            raise ValueError(f"{rel}: no <!-- docs_sync:{name} --> ... <!-- /docs_sync:{name} --> block")
        body = render(root)
        new = _pattern(name).sub(lambda m: f"{m.group(1)}\n{body}\n{m.group(3)}", new)
        out[path] = (old, new)
    return out


def check(root: Path = ROOT) -> list[str]:
    """The files whose marked blocks differ from what the report files render (empty = in sync)."""
    return [str(p.relative_to(root)) for p, (old, new) in _render(root).items() if old != new]


def sync(root: Path = ROOT) -> list[str]:
    """Rewrite the marked blocks; returns the files that changed."""
    changed = []
    for path, (old, new) in _render(root).items():
        if old != new:
            write_text(new, path)
            changed.append(str(path.relative_to(root)))
    return changed


def _target(text: str) -> tuple[str, str]:
    """'speedup>=1.7' -> ('speedup', '>= 1.7')."""
    m = re.fullmatch(r"\s*([A-Za-z_][\w]*)\s*(>=|<=|>|<)\s*(\S+)\s*", text)
    if not m:
        raise argparse.ArgumentTypeError(f"expected FIGURE<op>NUMBER (op one of >= <= > <), got {text!r}")
    return m.group(1), f"{m.group(2)} {m.group(3)}"


def record(bench_id: str, command: str, conditions: str, output: str, root: Path = ROOT,
           targets: dict[str, str] | None = None) -> list[str]:  # fmt: skip
    """Append a benchmark's JSON output line to benchmarks.jsonl as a dated record at HEAD, then re-render.

    The id, the targets, the output and the committed docs are checked before anything is written; if
    the docs then cannot render with the new record, benchmarks.jsonl is put back as it was (the docs
    are written only after every block rendered), so a failure records nothing."""
    rec = benchmark_records.new_record(bench_id, command, conditions, output, root, targets)
    _render(root)  # the committed docs render before the record goes in (markers present, file readable)
    path = root / benchmark_records.BENCHMARKS
    old = path.read_text()
    benchmark_records.append(rec, root)
    try:
        return [str(benchmark_records.BENCHMARKS), *sync(root)]
    except KeyError as exc:  # a record the page cannot show (a figure it needs is missing) is not kept
        write_text(old, path)
        raise ValueError(f"--record {bench_id}: the benchmark output has no figure {exc} (docs/performance.md "
                         "shows it); nothing recorded") from None
    except Exception:
        write_text(old, path)
        raise


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="change nothing; exit 1 if a block is out of date")
    ap.add_argument("--record", metavar="ID", help="append the last JSON line on stdin (a benchmark's output) to "
                    f"{benchmark_records.BENCHMARKS} as benchmark ID, dated, at the current commit; then re-render. "
                    f"IDs: {', '.join(benchmark_records.IDS)}")  # fmt: skip
    ap.add_argument("--command", help="with --record: the benchmark command that was run, as typed")
    ap.add_argument("--conditions", help="with --record: the machine's state, e.g. 'quiet machine, load 0.4'")
    ap.add_argument("--target", type=_target, action="append", default=[], metavar="FIGURE<op>NUMBER",
                    help="with --record: a target to judge, e.g. 'speedup>=1.7' (repeatable)")
    ap.add_argument("--root", type=Path, default=ROOT, help="the checkout whose docs to render (default: this one)")
    a = ap.parse_args(argv)
    if a.record is None and (a.command or a.conditions or a.target):
        ap.error("--command, --conditions and --target go with --record")
    if a.record is not None and (a.check or not a.command or not a.conditions):
        ap.error("--record needs --command and --conditions (and not --check)")
    try:
        if a.record is not None:
            changed = record(a.record, a.command, a.conditions, sys.stdin.read(), a.root, dict(a.target))
            print("recorded; rewrote: " + ", ".join(changed))
            return 0
        stale = check(a.root) if a.check else sync(a.root)
    except (OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if a.check and stale:
        print("out of date (run python -m ragrasp.docs_render.sync): " + ", ".join(stale), file=sys.stderr)
        return 1
    print(("up to date" if a.check else "rewrote: " + (", ".join(stale) or "nothing")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
