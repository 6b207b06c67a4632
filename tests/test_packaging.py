"""The build metadata keeps building: setuptools accepts pyproject.toml with no deprecation warning.

Why: setuptools deprecates a TOML-table ``project.license`` (builds stop on 2027-02-18); the SPDX
string form is the supported one. The metadata is built from a copy of pyproject.toml in a temp
folder so the test writes no egg-info into the checkout.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_BUILD = """
import warnings, sys
from setuptools import build_meta
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    name = build_meta.prepare_metadata_for_build_editable(sys.argv[1])
for w in caught:
    print("WARNING", w.category.__name__, str(w.message).splitlines()[0])
print("DIST", name)
"""


def test_metadata_builds_without_deprecation_and_declares_spdx_licence(tmp_path: Path) -> None:
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    shutil.copy(ROOT / "README.md", tmp_path / "README.md")
    out = tmp_path / "meta"
    out.mkdir()
    done = subprocess.run([sys.executable, "-c", _BUILD, str(out)], cwd=tmp_path,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    warned = [line for line in done.stdout.splitlines() if line.startswith("WARNING")
              and "Deprecat" in line]
    assert warned == [], warned
    dist = done.stdout.strip().splitlines()[-1].split(" ", 1)[1]
    metadata = (out / dist / "METADATA").read_text()
    assert "License-Expression: MIT" in metadata
