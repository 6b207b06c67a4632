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

from ragrasp.reports import docs_sync

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
BIN = Path(sys.executable).parent
NOT_RUN = {("ragrasp", "pipeline")}  # the Quick start's pipeline itself (see the module docstring)


def _section(text: str, title: str) -> str:
    m = re.search(rf"(?m)^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.S)
    assert m, f"README has no '## {title}' section"
    return m.group(1)


def _commands(title: str) -> list[str]:
    blocks = re.findall(r"```bash\n(.*?)```", _section(README.read_text(), title), re.S)
    assert blocks, f"README '{title}' has no bash block"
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
    assert docs_sync.check() == [], "run python -m ragrasp.reports.docs_sync"


def test_docs_sync_notices_a_changed_report(tmp_path):
    """The check has power: a report whose GSR moved makes the README's block stale, and sync repairs it."""
    for rel in ("README.md", "docs/results"):
        src, dst = ROOT / rel, tmp_path / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
    path = tmp_path / "docs/results/demo/table4.parquet"
    t = pq.read_table(path)
    gsr = t.column("gsr").to_pylist()
    pq.write_table(t.set_column(t.column_names.index("gsr"), "gsr", pa.array([g + 1.0 for g in gsr])), path)
    assert docs_sync.check(tmp_path) == ["README.md"]
    assert docs_sync.sync(tmp_path) == ["README.md"] and docs_sync.check(tmp_path) == []
    assert f"| Base | {gsr[0] + 1.0:.1f} [" in (tmp_path / "README.md").read_text()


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
