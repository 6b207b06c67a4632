"""Bad profiles, for every `ragrasp` command that takes `--profile`: exit code 2, one line on stderr that
names the value and what was expected, and nothing written (no storage, no output file).

The cases are the ones that used to pass or mislead: ``objects.scales: [50.0]`` (millimetres read as
metres: a 100 m object), ``synthesis.types: [999]`` (no template), a missing ``x.yaml`` reported as an
"unknown profile", and ``--profile ../../prefect`` reading the project's own `prefect.yaml`.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ragrasp.cli import main
from ragrasp.errors import ConfigError
from ragrasp.profiles import builtin_profiles, find_profile


def _yaml(tmp: Path, body: str) -> Path:
    p = tmp / "profile.yaml"
    p.write_text(f"name: badprofile\nstorage_root: {tmp / 'storage'}\n{body}")
    return p


# (id, --profile value from tmp, words the one-line message must contain)
PROFILES = [
    ("scales-in-millimetres", lambda t: str(_yaml(t, "objects: {scales: [50.0]}\n")),
     ["objects.scales", "[50.0]", "[0.01, 0.5]", "metres"]),
    ("scale-zero", lambda t: str(_yaml(t, "objects: {scales: [0.0, 0.06]}\n")), ["objects.scales", "[0.0]"]),
    ("untemplated-type", lambda t: str(_yaml(t, "synthesis: {types: [1, 999]}\n")),
     ["synthesis.types", "[999]", "templated types", "1, 2, 3"]),
    ("no-types", lambda t: str(_yaml(t, "synthesis: {types: []}\n")), ["synthesis.types", "empty"]),
    ("missing-yaml-path", lambda t: str(t / "x.yaml"), ["x.yaml", "no such profile file"]),
    ("builtin-name-as-missing-file", lambda t: "tiny.yaml", ["tiny.yaml", "no such profile file", "'tiny'"]),
    ("name-escapes-profiles-folder", lambda t: "../../prefect", ["'../../prefect'", "not a built-in profile name"]),
    ("absolute-path-without-yaml", lambda t: str(t / "prefect"), ["prefect", "not a .yaml file path"]),
    ("directory-named-yaml", lambda t: str(_mkdir(t / "d.yaml")), ["d.yaml", "is a directory"]),
    ("unknown-name", lambda t: "nope", ["unknown profile 'nope'", "built-in profiles", "tiny"]),
    ("flywheel-misspelt", lambda t: str(_yaml(t, "flywheel: {enable: true}\n")), ["flywheel.enable", "['enabled']"]),
    ("flywheel-without-stage1", lambda t: str(_yaml(t, "flywheel: {enabled: true}\nstage1: {enabled: false}\n")),
     ["flywheel.enabled needs stage1.enabled"]),
]


def _mkdir(p: Path) -> Path:
    p.mkdir()
    return p


def _commands(t: Path) -> dict[str, list[str]]:
    """Every sub-command with --profile, with otherwise valid-looking arguments (outputs under t/out)."""
    out = t / "out"
    return {"objects": ["objects", "-o", str(out / "m.parquet")], "views": ["views", "-o", str(out / "views")],
            "heuristic-grasps": ["heuristic-grasps", "-o", str(out / "g.parquet")], "evaluate": ["evaluate", str(t / "g.parquet"), "-o", str(out / "r.parquet")],
            "render": ["render", str(t / "g.parquet"), "-o", str(out / "a.png")],
            "import": ["import", "dgb", str(t / "src"), "--root", str(out / "root"), "--revalidate", "2"],
            "pipeline": ["pipeline"]}  # fmt: skip


@pytest.mark.parametrize("case", PROFILES, ids=[c[0] for c in PROFILES])
def test_bad_profile_every_command(case, tmp_path, monkeypatch, capsys):
    _, value_of, words = case
    monkeypatch.chdir(tmp_path)
    value = value_of(tmp_path)
    (tmp_path / "src").mkdir()
    (tmp_path / "g.parquet").write_bytes(b"not read: the profile fails first")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    for name, argv in _commands(tmp_path).items():
        capsys.readouterr()
        rc = main([*argv, "--profile", value])
        err = capsys.readouterr().err.strip()
        assert rc == 2, (name, err)
        assert len(err.splitlines()) == 1 and err.startswith(f"ragrasp {name}: error: "), (name, err)
        for w in words:
            assert w in err, (name, w, err)
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before  # nothing written


def test_profile_names_resolve_only_inside_the_profiles_folder(tmp_path):
    for name in builtin_profiles():
        src = find_profile(name)
        assert src.builtin and src.path.parent.name == "profiles" and src.path.name == f"{name}.yaml"
    for value in ("../../prefect", "../profiles/tiny", "..", "./tiny", ".tiny", "tiny/"):
        with pytest.raises(ConfigError):
            find_profile(value)
    own = tmp_path / "mine.yaml"
    own.write_text("name: mine\n")
    src = find_profile(own)
    assert not src.builtin and src.path == own and src.label == str(own)
