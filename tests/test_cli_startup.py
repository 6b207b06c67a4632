"""`ragrasp --help`, every sub-command's `--help` and argument errors import no heavy library.

Checked through ``sys.modules`` in a fresh interpreter (robust on a loaded CI machine, unlike a wall
time; the times themselves are in `python -m ragrasp.bench.grasp`): these used to load torch, trimesh,
mujoco, zarr and pyarrow up front, 4.2 s of CPU before argparse printed a line.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("torch", "mujoco", "prefect", "trimesh", "zarr", "pyarrow", "scipy", "matplotlib")  # numpy (~0.1 s) may load

CHECK = """
import contextlib, io, json, sys
from ragrasp.cli import main
HEAVY = {heavy!r}
out = {{}}
for argv in {argvs!r}:
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            rc = main(argv)
        except SystemExit as exc:
            rc = exc.code
    loaded = sorted({{m.split(".")[0] for m in sys.modules}} & set(HEAVY))
    out[" ".join(argv)] = {{"rc": rc, "heavy": loaded, "err": err.getvalue().strip().splitlines()[-1:]}}
print(json.dumps(out))
"""

ARGVS = [
    ["--help"],
    *[[c, "--help"] for c in ("objects", "views", "heuristic-grasps", "evaluate", "render", "import", "export", "grasp", "serve",
                              "pipeline", "bench", "dataset")],  # fmt: skip
    [],
    ["nosuchcommand"],
    ["grasp"],
    ["grasp", "mug.obj", "-o", "g.parquet", "--units", "km"],
    ["grasp", "mug.obj", "-o", "g.parquet", "--types", "1,x"],
    ["grasp", "mug.obj", "-o", "g.parquet", "--type", "1", "--types", "2"],
    ["serve", "--port", "http"],
    ["evaluate"],
    ["evaluate", "missing.parquet"],
    ["evaluate", "missing.parquet", "-o", "r.csv"],
    ["render", "g.parquet"],
    ["render", "missing.parquet", "-o", "a.png"],
    ["import", "zip", "src", "--root", "r"],
    ["export", "--root", "r"],
    ["export", "--root", "r", "-o", "o", "--format", "zip"],
    ["dataset", "fix", "r"],
    ["dataset", "validate"],
    ["pipeline", "--runner", "ray"],
    ["objects", "--profile", "nope"],
    ["views", "--profile", "missing.yaml"],
    ["pipeline", "--profile", "../../prefect"],
]


def test_help_and_argument_errors_import_nothing_heavy(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    code = CHECK.format(heavy=HEAVY, argvs=ARGVS)
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    for argv, r in result.items():
        assert r["heavy"] == [], f"`ragrasp {argv}` imported {r['heavy']}"
        want = 0 if argv.endswith("--help") else 2
        assert r["rc"] == want, (argv, r)
    assert result["objects --profile nope"]["err"][0].startswith("ragrasp objects: error: unknown profile 'nope'")
    assert list(tmp_path.iterdir()) == []  # nothing written
