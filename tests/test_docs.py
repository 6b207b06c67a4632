"""The README and docs say what the code does: figures rendered from the committed reports, a short
README, and every command in its Quick-start and Commands sections as printed.

What runs and what is only checked (the README's commands):

* ``bash scripts/*.sh`` (Quick start): the script exists and parses (``bash -n``); not run, since
  ``.ci/run`` runs exactly these two before the suite (the pipeline, then this suite itself).
* ``ragrasp pipeline --profile tiny``: ``--help`` must list every flag shown; not run here (it is the
  Quick start's pipeline again).
* every other command: its ``--help`` lists every flag shown, then it runs as printed (``.venv/bin/``
  read as the running interpreter's folder) in a scratch folder whose ``storage`` is the checkout's,
  against the tiny run ``.ci/run`` made (``mug.obj`` is written there first, as a user would bring one).
"""

import datetime as dt
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ragrasp.docs_render import benchmark_records, benchmarks
from ragrasp.docs_render import sync as docs_sync

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BIN = Path(sys.executable).parent
NOT_RUN = {("ragrasp", "pipeline")}  # the Quick start's pipeline itself (see the module docstring)


def _section(text: str, title: str) -> str:
    m = re.search(rf"(?m)^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S)
    assert m, f"README has no '## {title}' section"
    return m.group(1)


def _commands(title: str, doc: Path = README) -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", _section(doc.read_text(), title), re.S)
    assert blocks, f"{doc.name} '{title}' has no bash block"
    return [line.split("  #")[0].strip() for b in blocks for line in b.splitlines() if line.strip()]


def _argv(cmd: str) -> list[str]:
    """A README command with ``.venv/bin/`` pointing at this interpreter's venv."""
    argv = shlex.split(cmd)
    if argv[0].startswith(".venv/bin/"):
        argv[0] = str(BIN / argv[0].removeprefix(".venv/bin/"))
    return argv


def _help_argv(argv: list[str]) -> list[str]:
    """The same command's ``--help``: after ``-m MODULE`` or the ragrasp sub-command."""
    if "-m" in argv:
        i = argv.index("-m")
        return argv[: i + 2] + ["--help"]
    return argv[:2] + ["--help"]


def test_committed_docs_are_in_sync_with_the_committed_reports():
    assert docs_sync.check() == [], "run python -m ragrasp.docs_render.sync"


def test_docs_sync_notices_a_changed_report(tmp_path):
    """The check has power: a report whose GSR moved makes the README's block stale, and sync repairs it."""
    _copy_docs(tmp_path)
    path = tmp_path / "docs/results/demo/table4.parquet"
    t = pq.read_table(path)
    gsr = t.column("gsr").to_pylist()
    pq.write_table(t.set_column(t.column_names.index("gsr"), "gsr", pa.array([g + 1.0 for g in gsr])), path)
    assert docs_sync.check(tmp_path) == ["README.md"]
    assert docs_sync.sync(tmp_path) == ["README.md"] and docs_sync.check(tmp_path) == []
    assert f"| Base | {gsr[0] + 1.0:.1f} [" in (tmp_path / "README.md").read_text()


def _test_figures(gai: float) -> dict:
    """A test reader's figures line (the keys `ragrasp.testset.read.figures` writes)."""
    f = {"gai_label": "GAI (3 retrieved + jittered fill, σ 0.25)", "paper_gai_label": "paper GAI (100 retrieved)",
         "n_test_objects": 23, "n_test_scenes": 46, "gain_rel": gai / 20.0, "selectors": {}}
    for k, g in (("base", 20.0), ("base_comp", 22.0), ("gt_ret", 24.0), ("gai", gai), ("paper_gai", 21.0)):
        f[f"{k}_gsr"], f[f"{k}_gsr_ci"] = g, [g - 5.0, g + 5.0]
    for k in ("paired", "gai_vs_comp", "gai_vs_gt_ret", "gai_vs_paper"):
        f[f"{k}_diff"], f[f"{k}_ci_low"], f[f"{k}_ci_high"] = gai - 20.0, gai - 25.0, gai - 15.0
    return f


def test_readme_test_set_block_shows_the_read_count_and_each_settings_first_read(tmp_path):
    """Three reads, two settings: the README counts 3 and shows reads 1 and 3, never read 2 (a re-read
    of setting A that came out better must not replace A's first figures)."""
    _copy_docs(tmp_path)
    ledger = tmp_path / docs_sync.TEST_LEDGER
    reads = [("A" * 12, 31.0, "0.5"), ("A" * 12, 47.0, "0.5"), ("B" * 12, 24.0, "0.9")]
    das = {"gsr": 50.0, "gsr_lo": 40.0, "gsr_hi": 60.0, "d": 40.0, "types_per_object": 3.5}
    lines = [{"date": "2026-12-23T12:00:00+00:00", "commit": "abc1234", "profile": "demo", "profile_hash": h,
              "figures": {**_test_figures(g), "selectors": {f"das_div_tau{tau}": das}}} for h, g, tau in reads]
    ledger.write_text("".join(json.dumps(line) + "\n" for line in lines))
    assert docs_sync.check(tmp_path) == ["README.md"]
    docs_sync.sync(tmp_path)
    text = (tmp_path / "README.md").read_text()
    assert "read 3 time(s)** (2 setting(s)" in text
    assert "| | read 1 | read 3 |" in text  # the settings side by side, read 2 (A again) nowhere
    assert "| GAI (3 retrieved + jittered fill, σ 0.25) | 31.0 [26.0, 36.0] | 24.0 [19.0, 29.0] |" in text
    assert "47.0 [" not in text
    # read 1: 31 / 20, paired interval [+6, +16] above 0; read 3: 24 / 20, paired interval [-1, +9]
    assert "| GAI / Base (target ≥ 1.3×, paired interval above 0) | 1.55×, met | 1.20×, not met |" in text
    # each read's validation-chosen τ differs: one row per objective, τ in the cell
    assert ("| Table 2: DAS, τ chosen on validation (div) | 50.0 [40.0, 60.0] (D 40.0, 3.50 types/object, τ = 0.5) "
            "| 50.0 [40.0, 60.0] (D 40.0, 3.50 types/object, τ = 0.9) |") in text  # fmt: skip


def test_readme_test_set_block_shows_the_flywheel_rows_of_a_read_that_has_them(tmp_path):
    """A read of a flywheel run (Base₁ / GAI₁ in its figures) shows both rows and GAI₁ − GAI, Base₁ − Base;
    a read without them shows "–" in those rows."""
    _copy_docs(tmp_path)
    plain, fly = _test_figures(31.0), _test_figures(33.0)
    for k, g in (("base1", 27.0), ("gai1", 38.5)):
        fly[f"{k}_gsr"], fly[f"{k}_gsr_ci"] = g, [g - 4.0, g + 4.0]
    for k, d in (("gai1_vs_gai", 5.5), ("base1_vs_base", 7.0)):
        fly[f"{k}_diff"], fly[f"{k}_ci_low"], fly[f"{k}_ci_high"] = d, d - 2.0, d + 2.0
    reads = [("A" * 12, plain), ("B" * 12, fly)]
    (tmp_path / docs_sync.TEST_LEDGER).write_text("".join(json.dumps(
        {"date": "2026-12-24T03:00:00+00:00", "commit": "abc1234", "profile": "demo", "profile_hash": h,
         "figures": f}) + "\n" for h, f in reads))  # fmt: skip
    docs_sync.sync(tmp_path)
    text = (tmp_path / "README.md").read_text()
    assert "| setting, commit, date | `AAAAAAAAAA`, `abc1234`, 2026-12-24 | `BBBBBBBBBB`, `abc1234`, 2026-12-24 |" in text
    assert "| Base₁ (flywheel: retrained on Stage 0 ∪ D^succ) | – | 27.0 [23.0, 31.0] |" in text
    assert "| GAI₁ (flywheel: round-1 +Comp, retrieving from D^succ₁) | – | 38.5 [34.5, 42.5] |" in text
    assert "| GAI₁ − GAI (paired, points) | – | **+5.5** [+3.5, +7.5] |" in text
    assert "| Base₁ − Base (paired, points) | – | **+7.0** [+5.0, +9.0] |" in text


def _copy_docs(tmp_path: Path) -> Path:
    """README.md and docs/ copied to a scratch root (the committed files are never touched)."""
    for rel in ("README.md", "docs"):
        src, dst = ROOT / rel, tmp_path / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
    return tmp_path


def test_performance_page_figures_come_from_benchmarks_jsonl():
    """Every block of the page is registered (so --check covers it), and no figure block is typed by hand."""
    page = (ROOT / "docs/performance.md").read_text()
    names = set(re.findall(r"<!-- docs_sync:(\w+) -->", page))
    assert names == set(benchmarks.RENDERERS) and len(names) >= 10
    assert {p for p, _ in docs_sync.BLOCKS.values()} >= {Path("docs/performance.md")}
    assert len(benchmark_records.load(ROOT)) >= 25
    assert "| Dec 13 20:19 (quiet, per-worker scene cache) | recorded in `2d85bec` | 14,025 | 3.93 | 7.74 | 0.90 |" in page


def test_docs_sync_notices_a_changed_benchmark_figure(tmp_path):
    """A figure changed in benchmarks.jsonl makes the page stale; sync re-renders it, with the target verdict."""
    root = _copy_docs(tmp_path)
    path = root / benchmark_records.BENCHMARKS
    text = path.read_text()
    assert '"speedup": 1.73,' in text
    path.write_text(text.replace('"speedup": 1.73,', '"speedup": 1.63,', 1))
    assert docs_sync.check(root) == ["docs/performance.md"]
    assert docs_sync.main(["--check", "--root", str(root)]) == 1
    assert docs_sync.sync(root) == ["docs/performance.md"] and docs_sync.check(root) == []
    page = (root / "docs/performance.md").read_text()
    assert "**speed-up 1.63×**" in page and "speed-up ≥ 1.7: 1.63, **not met**" in page
    assert "speed-up ≥ 1.7: 1.73, **met**" not in page


def test_record_appends_a_dated_record_at_head_and_rerenders(tmp_path):
    root = _copy_docs(tmp_path)
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x", "--allow-empty"],
                   cwd=root, check=True)  # fmt: skip
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True).stdout.strip()
    before = (root / benchmark_records.BENCHMARKS).read_text()
    out = ('progress line\n{"scenes": 12, "grasps": 720, "seconds_1": 70.0, "seconds_2": 35.5, "speedup": 1.972, '
           '"identical": true, "matches_run": true, "run": "storage/runs/gai"}\ndone\n')  # fmt: skip
    changed = docs_sync.record("stage1", "python -m ragrasp.bench.stage1 --profile gai --scenes 12", "quiet test machine",
                               out, root, targets={"speedup": ">= 1.7"})  # fmt: skip
    assert changed == ["docs/results/benchmarks.jsonl", "docs/performance.md"]
    after = (root / benchmark_records.BENCHMARKS).read_text()
    assert after.startswith(before) and len(after.splitlines()) == len(before.splitlines()) + 1
    rec = json.loads(after.splitlines()[-1])
    assert rec["id"] == "stage1" and rec["commit"] == head and rec["figures"]["speedup"] == 1.972
    assert dt.date.fromisoformat(rec["date"]) == dt.datetime.now(dt.timezone.utc).date()
    page = (root / "docs/performance.md").read_text()
    assert f"commit `{head}`, quiet test machine" in page and "speed-up ≥ 1.7: 1.972, **met**" in page
    assert docs_sync.check(root) == []
    # bad input: nothing written, one-line error, exit 2
    for argv, stdin in ((["--record", "stage1", "--command", "c", "--conditions", "q"], "no json here\n"),
                        (["--record", "nope", "--command", "c", "--conditions", "q"], out),
                        (["--record", "synthesis", "--command", "c", "--conditions", "q"], '[1, 2]\n'),
                        (["--record", "stage1", "--command", "c", "--conditions", "q", "--target", "speedup=>1"], out)):
        res = subprocess.run([sys.executable, "-m", "ragrasp.docs_render.sync", *argv, "--root", str(root)],
                             input=stdin, capture_output=True, text=True)  # fmt: skip
        assert res.returncode == 2 and "error:" in res.stderr.strip().splitlines()[-1], (argv, res.stderr)
        assert (root / benchmark_records.BENCHMARKS).read_text() == after, argv
    assert (ROOT / benchmark_records.BENCHMARKS).read_text() != after  # the committed file was never touched


def test_record_shows_a_benchmarks_own_output_form(tmp_path):
    """A record in the form the benchmark prints is shown: the funnel table from ``ragrasp.bench.synthesis``'s
    shares, and every printed number where the section's sentence names figures the output lacks."""
    root = _copy_docs(tmp_path)
    subprocess.run(["git", "init", "-q"], cwd=root, check=True)
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "x", "--allow-empty"],
                   cwd=root, check=True)  # fmt: skip
    stage = lambda share, rej, rej_share: {"seconds_share": share, "rejected": rej, "rejected_share": rej_share}  # noqa: E731
    out = {"validated": 1, "validated_per_s": 0.5, "types_with_100": 0,
           "stage_seconds_share": {"fit": 0.25, "label": 0.75}, "stage_rejection_share": {"fit": 0.25, "label": 0.5},
           "funnel": {"1": {"attempts": 4, "validated": 1, "seconds": 2.0,
                            "stages": {"fit": stage(0.25, 1, 0.25), "label": stage(0.75, 2, 0.5)}}}}  # fmt: skip
    docs_sync.record("synthesis_funnel", "python -m ragrasp.bench.synthesis --limit 1", "test", json.dumps(out) + "\n",
                     root, targets={"validated_per_s": ">= 2"})  # fmt: skip
    docs_sync.record("sampler", "python -m ragrasp.bench.sampler", "test", '{"grasps_per_s": 999.5, "preset": "demo"}\n', root)
    page = (root / "docs/performance.md").read_text()
    assert "| 1 Large Diameter | 4 | 1 | 25.0 / 25 | 75.0 / 50 |" in page
    assert "| all | 4 | 1 | 25.0 / 25 | 75.0 / 50 |" in page and "validated/s ≥ 2: 0.5, **not met**" in page
    assert "`python -m ragrasp.bench.sampler`: `grasps_per_s` 999.5." in page
    readme = (root / "README.md").read_text()  # the README's performance section: the newest record, pooled
    assert "1 validated of 4 attempts, **0.5 validated/s**; 0 of 1 types with ≥ 100 validated." in readme
    assert "| share of wall time % | 25.0 | 75.0 |" in readme and "| share of attempts rejected % | 25 | 50 |" in readme
    assert docs_sync.check(root) == []


def test_every_recordable_benchmark_shows_any_record(tmp_path):
    """--record accepts only ids the page shows: a record with figures no sentence expects still appears."""
    root = _copy_docs(tmp_path)
    path = root / benchmark_records.BENCHMARKS
    for i, bench in enumerate(benchmark_records.IDS):
        rec = {"id": bench, "date": "2027-01-02", "commit": "abc1234", "command": f"cmd-{bench}", "conditions": "c",
               "figures": {"unusual_figure": 12345 + i}}  # fmt: skip
        path.write_text(path.read_text() + json.dumps(rec) + "\n")
    docs_sync.sync(root)
    page = (root / "docs/performance.md").read_text()
    for i, bench in enumerate(benchmark_records.IDS):
        assert f"`unusual_figure` {12345 + i:,}" in page, bench


def test_readme_is_a_front_page_and_its_links_resolve():
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target
    for page in (ROOT / "docs").rglob("*.md"):
        for target in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", page.read_text()):
            if not target.startswith("http"):
                assert (page.parent / target).exists(), (page.relative_to(ROOT), target)


def test_quick_start_scripts_exist_and_parse():
    cmds = _commands("Quick start")
    assert cmds == ["bash scripts/pipeline.sh tiny", "bash scripts/test.sh"]
    for cmd in cmds:
        script = ROOT / shlex.split(cmd)[1]
        assert subprocess.run(["bash", "-n", str(script)]).returncode == 0, script
    # CI runs the Quick start's two commands first and last; in between only the imported-dataset
    # path and the test-set reads, which need the tiny run (docs/profiles.md, docs/cli.md)
    ci = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line.startswith(("bash ", ".venv/"))]
    assert ci[0] == cmds[0] and ci[-1] == cmds[1], ci
    assert all("tiny_import" in line or "bench_test.sh" in line for line in ci[1:-1]), ci


def test_every_readme_command_exists_and_its_help_lists_the_flags_shown():
    cmds = _commands("Commands")
    assert len(cmds) == 5
    _check_help(cmds)


def test_the_scale_out_commands_exist_and_their_help_lists_the_flags_shown():
    """The cluster's commands (their one home is docs/cli.md; the README links there) run until stopped,
    so only their flags are checked (`dask scheduler` / `dask worker` from the pinned `distributed`, the
    bench's and the flows' `--dask-address` / `--runner`)."""
    cmds = _commands("Scale-out on a Dask cluster", ROOT / "docs" / "cli.md")
    assert len(cmds) == 5
    _check_help(cmds)


def _check_help(cmds: list[str]) -> None:
    for cmd in cmds:
        argv = _argv(cmd)
        assert Path(argv[0]).exists(), cmd
        out = subprocess.run(_help_argv(argv), capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert out.returncode == 0, (cmd, out.stderr[-2000:])
        for flag in [a for a in argv if a.startswith("-") and a != "-m"]:
            assert re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", out.stdout), (cmd, flag)


def test_readme_commands_run_as_printed_on_the_tiny_run(tmp_path):
    from ragrasp.config import load_profile

    prof = load_profile("tiny")
    if not (prof.run_dir / "gai" / "table4.parquet").exists():
        if os.environ.get("CI"):
            pytest.fail(f"no tiny run under {prof.run_dir} (.ci/run runs scripts/pipeline.sh tiny before the tests)")
        pytest.skip("no tiny run in storage/ (run the full pipeline first)")
    import trimesh

    (tmp_path / "storage").symlink_to(prof.root)
    trimesh.creation.capsule(height=0.08, radius=0.035).export(tmp_path / "mug.obj")
    ran = []
    for cmd in _commands("Commands"):
        argv = _argv(cmd)
        if (Path(argv[0]).name, argv[1]) in NOT_RUN:
            continue
        out = subprocess.run(argv, capture_output=True, text=True, timeout=600, cwd=tmp_path)
        assert out.returncode == 0, (cmd, out.stdout[-2000:], out.stderr[-3000:])
        ran.append(cmd)
    assert len(ran) == 4
    assert pq.read_table(tmp_path / "g.parquet").num_rows > 0
    assert "success" in pq.read_table(tmp_path / "g_results.parquet").column_names
    assert pq.read_table(tmp_path / "mug_grasps.parquet").num_rows > 0
