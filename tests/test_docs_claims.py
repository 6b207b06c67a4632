"""Docs that a test keeps true (issue #33): every `ragrasp` sub-command and flag, every `python -m`
module and its flags, every repository path the docs name exist; the storage paths exist in what the
tiny run writes; result figures are only the rendered ones; and docs/cli.md covers every sub-command
and flag of `ragrasp`. The checker is `tests/docs_claims.py`; these tests also plant stale names in a
scratch copy of the docs and see each one caught."""

import os
import re
import shutil
from pathlib import Path

import pytest

from tests import docs_claims as dc

ROOT = dc.ROOT


def _scratch_docs(tmp_path: Path) -> Path:
    """README.md, docs/*.md and storage/README.md copied to a scratch root (the committed files untouched)."""
    for doc in dc.doc_files():
        rel = doc.relative_to(ROOT)
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(doc, tmp_path / rel)
    return tmp_path


def test_the_docs_name_only_commands_flags_and_paths_that_exist():
    errors = dc.check_docs()
    assert errors == [], "\n".join(errors)


def test_a_planted_stale_flag_command_module_or_path_fails(tmp_path):
    root = _scratch_docs(tmp_path)
    assert dc.check_docs(root) == []
    cli = root / "docs/cli.md"
    text = cli.read_text()
    assert "--only-valid" in text
    cli.write_text(text.replace("--only-valid", "--only-valids", 1))
    readme = root / "README.md"
    readme.write_text(readme.read_text() + "\n## Planted\n\n```bash\n"
                      ".venv/bin/ragrasp grasps --profile tiny -o g.parquet\n"  # the old name of heuristic-grasps
                      "python -m ragrasp.bench.nothing --profile tiny\n"
                      "python -m ragrasp.testset.read --profile tiny --no-such-flag\n"
                      "python -m flows.gai stage9 --profile demo\n"
                      "python -m ragrasp.bench.gai --profile demo_val.yaml\n"
                      "```\n\nSee `ragrasp/dataset/nothing.py`, `storage/shards/box_000/scale080.zarr` "
                      "and `--units mm`.\n")  # fmt: skip
    errors = "\n".join(dc.check_docs(root))
    assert "ragrasp export has no flag --only-valids" in errors, errors
    assert "has no sub-command 'grasps'" in errors
    assert "no module ragrasp.bench.nothing" in errors
    assert "ragrasp.testset.read has no flag --no-such-flag" in errors
    assert "flows.gai has no 'stage' value 'stage9'" in errors, errors
    assert "--profile demo_val.yaml is no built-in profile" in errors
    assert "ragrasp/dataset/nothing.py: no such file" in errors
    assert "storage/shards/box_000/scale080.zarr: the tiny run writes no such path" in errors
    assert "--units is no flag of the commands this section names" in errors  # no `ragrasp grasp` there
    assert len(errors.splitlines()) == 9, errors


def test_the_parsers_are_read_without_running_the_commands(tmp_path, monkeypatch):
    """`python -m` modules are introspected at their first parse_args: nothing past it runs (here a
    benchmark that would otherwise simulate for minutes), and sub-parsers are followed."""
    monkeypatch.chdir(tmp_path)
    p = dc.module_parser("ragrasp.bench.synthesis")
    assert p is not None and "--baseline" in dc.all_options(p)
    assert list(tmp_path.iterdir()) == []
    assert dc.check_command(dc.Command("flows.gai", ("stage1", "--profile", "demo"))) == []
    assert dc.check_command(dc.Command("ragrasp.cli", ("grasp", "mug.obj", "--units", "mm", "-o", "g.parquet"))) == []
    assert dc.check_command(dc.Command("ragrasp.cli", ("export", "--units", "mm"))) == [
        "`ragrasp export --units mm`: ragrasp export has no flag --units"]


def test_every_ragrasp_sub_command_and_flag_is_in_the_cli_reference():
    """The README points to docs/cli.md for every `ragrasp` sub-command and flag: each must be named there
    in a code span or block (with its sub-command on the same line or in the same section)."""
    from ragrasp.cli import build_parser

    snips = dc.snippets(ROOT / "docs/cli.md")
    by_section: dict[str, str] = {}
    for s in snips:
        by_section[s.section] = by_section.get(s.section, "") + "\n" + s.text
    missing = []
    for name, sub in dc._subparsers(build_parser()).items():
        sections = [t for t in by_section.values() if f"ragrasp {name}" in t]
        if not sections:
            missing.append(f"ragrasp {name}")
            continue
        for action in sub._actions:
            flags = [f for f in action.option_strings if f not in ("-h", "--help")]
            named = (re.search(rf"(?<![\w-]){re.escape(f)}(?![\w-])", t) for f in flags for t in sections)
            if flags and not any(named):  # `-o` or `--out`: one of an option's names is enough
                missing.append(f"ragrasp {name} {'/'.join(flags)}")
    assert missing == [], f"not in docs/cli.md: {missing}"


def test_result_figures_are_only_the_rendered_ones(tmp_path):
    assert dc.typed_figures() == [], "\n".join(dc.typed_figures())
    root = _scratch_docs(tmp_path)
    (root / "docs/cli.md").write_text((root / "docs/cli.md").read_text() + "\nThe demo's GAI reached 39.5 % GSR.\n")
    assert [e.split(":")[0] for e in dc.typed_figures(root)] == ["docs/cli.md"]


def test_the_storage_listing_is_what_the_tiny_run_writes():
    """Every path in tests/fixtures/tiny_storage.txt exists in a real tiny run (CI has one), so the docs'
    storage paths are checked against what the code writes, not against a list that went stale."""
    from ragrasp.config import load_profile

    prof = load_profile("tiny")
    if not (prof.run_dir / "gai" / "table4.parquet").exists():
        if os.environ.get("CI"):
            pytest.fail(f"no tiny run under {prof.run_dir} (.ci/run runs scripts/pipeline.sh tiny before the tests)")
        pytest.skip("no tiny run in storage/ (run the full pipeline first)")
    real = set(dc.storage_listing(prof.root))
    stale = [p for p in dc.read_listing() if p not in real]
    assert stale == [], f"the tiny run no longer writes {stale}: run python -m tests.docs_claims --write-listing"


def test_a_storage_path_matches_the_listing_with_placeholders():
    listing = ["storage/runs/tiny/", "storage/runs/tiny/models/nflow_comp/data-<hash>/checkpoint.pt",
               "storage/runs/tiny/dataset/shards/box_000/scale080.zarr/"]  # fmt: skip
    ok = ["storage/runs/demo/models/nflow_comp/data-<fingerprint>/checkpoint.pt", "storage/runs/<profile>/dataset/",
          "storage/runs/tiny/dataset/shards/<object_id>/scaleSSS.zarr/zarr.json", "storage/profiles/demo_val.yaml"]
    assert [p for p in ok if dc.check_storage_path(p, listing)] == []
    assert dc.check_storage_path("storage/runs/demo/models/nflow_comp/checkpoint.pt", listing)
    assert dc.check_storage_path("storage/shards/box_000/scale080.zarr", listing)


def test_every_profile_help_names_the_real_profiles():
    """`--help` named 4 of the 6 built-in profiles; the text now comes from ragrasp/profiles/."""
    from ragrasp.cli import build_parser
    from ragrasp.profiles import builtin_profiles

    names = {p.stem for p in (ROOT / "ragrasp/profiles").glob("*.yaml")}
    assert set(builtin_profiles()) == names and {"demo_mixed", "tiny_import"} <= names
    for cmd in ("objects", "heuristic-grasps", "pipeline"):
        sub = dc._subparsers(build_parser())[cmd]
        (action,) = [a for a in sub._actions if "--profile" in a.option_strings]
        assert all(n in action.help for n in names), (cmd, action.help)
    parser = dc.module_parser("flows.full_pipeline")
    (action,) = [a for a in parser._actions if "--profile" in a.option_strings]
    assert all(n in action.help for n in names), action.help


def test_a_module_that_reads_sys_argv_itself_is_never_run(tmp_path, monkeypatch):
    """`python -m ragrasp.testing.model_fingerprint OUT` writes OUT from sys.argv without argparse: the
    checker must not run it (it would write a fingerprint to './--help')."""
    monkeypatch.chdir(tmp_path)
    assert dc.module_parser("ragrasp.testing.model_fingerprint") is None
    assert list(tmp_path.iterdir()) == []
