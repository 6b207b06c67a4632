"""`ragrasp grasp` reads the user's object, renders its view and draws the contact sheet in a forked
companion process while it loads the run (`ragrasp.inference.companion`): the main process then never
imports trimesh or scipy (a second of its start-up), the grasps and the sheet's pixels are the ones an
in-process run gives, and a bad object is still reported before a bad run. Fresh interpreters, as a
user starts the command (a pytest process has torch loaded, so there everything runs in-process: the
path the other `ragrasp grasp` tests cover)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from ragrasp.cli import main as cli_main
from PIL import Image

from ragrasp.inference import companion
from tests.grasp_run import build_run

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("torch_one_thread")

#: main(argv) in a fresh interpreter, then which heavy packages (and whether the sheet's renderer) this
#: main process imported.
PARENT = """
import json, sys
from ragrasp.cli import main
rc = main({argv!r})
heavy = {{m.split(".")[0] for m in sys.modules}} & {{"trimesh", "scipy", "networkx"}}
print(json.dumps({{"rc": rc, "loaded": sorted(heavy | ({{"ragrasp.sim.render"}} & set(sys.modules)))}}))
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    storage = tmp_path_factory.mktemp("companion") / "storage"
    build_run(storage, "plain", das=False)
    return storage / "runs" / "plain"


def _env() -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}


def test_a_fresh_grasp_uses_the_companion_and_gives_the_in_process_grasps_and_sheet(run_dir, tmp_path, capsys):
    trimesh.creation.box(extents=(0.05, 0.08, 0.12)).export(tmp_path / "carton.obj")
    argv = ["grasp", str(tmp_path / "carton.obj"), "--run", str(run_dir), "-k", "4", "--seed", "3", "--no-dgb"]
    proc = subprocess.run([sys.executable, "-c", PARENT.format(argv=[*argv, "-o", str(tmp_path / "child.parquet")])],
                          cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out == {"rc": 0, "loaded": []}, out  # trimesh, scipy and the renderer were the companion's, not ours

    assert cli_main([*argv, "-o", str(tmp_path / "here.parquet")]) == 0  # torch is loaded here: read in-process
    capsys.readouterr()
    child, here = pq.read_table(tmp_path / "child.parquet"), pq.read_table(tmp_path / "here.parquet")
    assert child.num_rows == here.num_rows == 4
    for col in ("pregrasp", "grasp", "squeeze", "type_id", "log_prob", "record_id"):
        np.testing.assert_array_equal(np.asarray(child.column(col).to_pylist()), np.asarray(here.column(col).to_pylist()))
    sheets = [np.asarray(Image.open(tmp_path / f"{name}_sheet.png")) for name in ("child", "here")]
    assert sheets[0].shape == sheets[1].shape and sheets[0].std() > 0
    np.testing.assert_array_equal(sheets[0], sheets[1])  # drawn by the companion's warm renderer, pixel for pixel


def test_a_companion_that_dies_leaves_the_work_to_the_main_process(run_dir, tmp_path):
    """A crash in a native library kills the companion (here: it exits at once): the object is read and
    the sheet drawn here instead, and the command still succeeds."""
    trimesh.creation.box(extents=(0.05, 0.08, 0.12)).export(tmp_path / "carton.obj")
    argv = ["grasp", str(tmp_path / "carton.obj"), "--run", str(run_dir), "-k", "2", "--no-dgb", "-o", str(tmp_path / "g.parquet")]
    code = ("import os\nimport ragrasp.inference.companion as c\n"
            "def die(*args):\n    open('died', 'w').close()\n    os._exit(3)\n"
            "c._read = die\n" + PARENT.format(argv=argv))  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1])["rc"] == 0
    assert (tmp_path / "died").exists()  # the companion did run the read, and died in it
    assert pq.read_table(tmp_path / "g.parquet").num_rows == 2 and (tmp_path / "g_sheet.png").stat().st_size > 0


@pytest.mark.parametrize("case", ["broken", "table"])
def test_the_objects_error_comes_before_the_runs(tmp_path, case):
    """A bad object (unreadable; a table above it) and a bad --run (a folder, not a trained run): the object's
    line, as when it was read first."""
    (tmp_path / "notarun").mkdir()
    if case == "broken":
        (tmp_path / "obj.stl").write_bytes(b"\x00garbage" * 40)
        extra, needle = [], "obj.stl"
    else:
        trimesh.creation.box(extents=(0.05, 0.06, 0.07)).export(tmp_path / "obj.stl")
        extra, needle = ["--table", "0.2"], "above the object's top"
    proc = subprocess.run([sys.executable, "-m", "ragrasp.cli", "grasp", "obj.stl", "-o", "g.parquet", "--run", "notarun",
                           *extra], cwd=tmp_path, env=_env(), capture_output=True, text=True, timeout=300)  # fmt: skip
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr[-2000:]
    assert needle in lines[0] and "notarun" not in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["notarun", "obj.stl"]  # nothing written


def test_in_a_process_with_torch_the_object_is_read_here_once(tmp_path, monkeypatch):
    import ragrasp.inference.inputs as inputs

    calls = []
    monkeypatch.setattr(inputs, "load_user_object", lambda *a: calls.append(a) or "obj")
    here = companion.Companion(("m.obj", None, None, None, None), (4096, 0), sheet=True)
    assert not here.in_child  # torch is imported in this test process: no fork
    assert here.object() == here.object() == "obj" and len(calls) == 1
    here.close()
