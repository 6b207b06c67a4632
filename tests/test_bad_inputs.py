"""Bad-input corpus for the `ragrasp` command: every case must fail with exit code 2 and one line on
stderr that names the file or field, write nothing, and leave earlier outputs as they were.

Cases cover what used to give silent wrong answers (exit 0) or tracebacks: grasp files (0 rows,
duplicate ids, near-zero quaternion, joints far outside limits, NaN, pickled .npz, garbage),
`evaluate X -o X`, profiles (unsafe name, a built-in's name), object sets with no usable object
(garbage, truncated, empty), colliding mesh ids, and OS errors (a file where a folder is expected).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
import trimesh

from ragrasp.cli import main
from ragrasp.errors import ObjectError
from ragrasp.hand.constants import JOINT_NAMES, POSE_DIM
from ragrasp.hand.limits import joint_limits
from ragrasp.objects.mesh_folder import load_mesh_parts
from ragrasp.sim.grasp_set import GraspSet, save_grasp_set

N = 3


def _poses(n: int = N) -> np.ndarray:
    lo, hi = joint_limits()
    pose = np.zeros((n, POSE_DIM))
    pose[:, :3] = [0.0, -0.1, 0.05]
    pose[:, 3] = 1.0  # identity quaternion (w, x, y, z)
    pose[:, 7:] = (lo + hi) / 2
    return pose


def _grasps(n: int = N, **change) -> dict:
    cols = {"record_id": np.array([f"r{i}" for i in range(n)]), "object_id": np.array(["box_000"] * n),
            "scale": np.full(n, 0.06), "pregrasp": _poses(n), "grasp": _poses(n), "squeeze": _poses(n)}  # fmt: skip
    cols.update(change)
    return cols


def _write(path: Path, cols: dict) -> Path:
    if path.suffix == ".npz":
        np.savez(path, **cols)
    else:
        save_grasp_set(GraspSet(cols["object_id"], cols["scale"], cols["pregrasp"], cols["grasp"], cols["squeeze"],
                                cols["record_id"]), path)  # fmt: skip
    return path


def _write_parquet_raw(path: Path, cols: dict) -> Path:
    """Bypass GraspSet (which would refuse some of these) to write a malformed Parquet file."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({k: list(v) if np.ndim(v) > 1 else v for k, v in cols.items()})
    pq.write_table(table, path)
    return path


def _mesh_dir(tmp: Path, files: dict[str, bytes | str]) -> Path:
    d = tmp / "meshes"
    d.mkdir(exist_ok=True)
    for name, content in files.items():
        (d / name).write_bytes(content if isinstance(content, bytes) else content.encode())
    return d


def _box_obj() -> str:
    return trimesh.exchange.obj.export_obj(trimesh.creation.box(extents=(1, 2, 3)))


def _cut_faces(text: str) -> str:
    """The OBJ text cut in the middle of a face line, 60 % into the face records."""
    lines = text.splitlines(keepends=True)
    faces = [i for i, ln in enumerate(lines) if ln.startswith("f ")]
    k = faces[int(len(faces) * 0.6)]
    return "".join(lines[:k]) + lines[k][: len(lines[k]) // 2].rstrip()


def _profile(tmp: Path, name: str = "badrun", objects: str | None = None) -> Path:
    p = tmp / f"profile_{name.replace('/', '_').replace('.', '_')}.yaml"
    objects = objects or "{source: procedural, n_objects: 2, seed: 0, kinds: [box, cylinder], scales: [0.06]}"
    p.write_text(f"name: '{name}'\nstorage_root: {tmp / 'storage'}\nobjects: {objects}\n"
                 "evaluation: {workers: 1}\n")  # fmt: skip
    return p


def _far_joint() -> np.ndarray:
    g = _poses()
    lo, _ = joint_limits()
    g[1, 7 + JOINT_NAMES.index("THJ4")] = lo[JOINT_NAMES.index("THJ4")] - 1.0
    return g


def _tiny_quat() -> np.ndarray:
    g = _poses()
    g[2, 3:7] = [1e-6, 0, 0, 0]
    return g


def _nan() -> np.ndarray:
    g = _poses()
    g[0, 0] = np.nan
    return g


# Each case: (id, setup(tmp) -> argv, words the one-line message must contain)
CASES = [
    ("joints-far-outside-limits", lambda t: ["evaluate", str(_write(t / "g.parquet", _grasps(grasp=_far_joint())))],
     ["g.parquet", "'r1'", "grasp", "THJ4", "limits"]),
    ("near-zero-quaternion", lambda t: ["evaluate", str(_write(t / "g.npz", _grasps(squeeze=_tiny_quat())))],
     ["g.npz", "'r2'", "squeeze", "quaternion"]),
    ("zero-rows", lambda t: ["evaluate", str(_write(t / "g.parquet", _grasps(0)))], ["g.parquet", "0 rows"]),
    ("duplicate-record-ids", lambda t: ["evaluate", str(_write(t / "g.npz", _grasps(record_id=np.array(["a", "b", "a"]))))],
     ["g.npz", "duplicate record id 'a'"]),
    ("duplicate-ids-across-folder", lambda t: ["evaluate", str(_dup_folder(t))], ["two.npz", "one.npz", "'r0'"]),
    ("nan-in-pose", lambda t: ["evaluate", str(_write(t / "g.npz", _grasps(pregrasp=_nan())))],
     ["g.npz", "pregrasp", "non-finite", "wrist position"]),
    ("npz-object-array", lambda t: ["evaluate", str(_pickled_npz(t))], ["g.npz", "'object_id'", "Python objects"]),
    ("npz-garbage", lambda t: ["evaluate", str(_garbage(t / "g.npz"))], ["g.npz", "not a readable .npz"]),
    ("parquet-garbage", lambda t: ["evaluate", str(_garbage(t / "g.parquet"))], ["g.parquet", "not a readable Parquet"]),
    ("missing-pose-column", lambda t: ["evaluate", str(_write_parquet_raw(t / "g.parquet", _without("squeeze")))],
     ["g.parquet", "missing key", "squeeze"]),
    ("grasp-file-missing", lambda t: ["evaluate", str(t / "nope.parquet")], ["nope.parquet", "does not exist"]),
    ("evaluate-output-is-input", lambda t: ["evaluate", str(_write(t / "g.parquet", _grasps())), "-o", str(t / "g.parquet")],
     ["g.parquet", "being evaluated"]),
    ("evaluate-output-inside-input-folder", lambda t: ["evaluate", str(_folder(t)), "-o", str(t / "gs" / "r.parquet")],
     ["r.parquet", "inside the grasp folder"]),
    ("evaluate-output-is-a-folder", lambda t: ["evaluate", str(_write(t / "g.parquet", _grasps())), "-o", str(_dir(t / "outdir"))],
     ["outdir", "is a directory"]),
    ("unknown-object-id", lambda t: ["evaluate", str(_write(t / "g.npz", _grasps(object_id=np.array(["box_000", "mug", "box_000"]))))],
     ["record 'r1'", "unknown object id 'mug'"]),
    ("profile-name-escapes-storage", lambda t: ["objects", "--profile", str(_profile(t, "../../elsewhere"))],
     ["name", "../../elsewhere"]),
    ("custom-profile-named-like-builtin", lambda t: ["objects", "--profile", str(_profile_like_tiny(t))],
     ["'tiny'", "built-in", "own name"]),
    ("zero-usable-objects-garbage", lambda t: ["objects", "--profile", str(_mesh_profile(t, {"a.stl": b"\x00garbage" * 40,
                                                                                               "b.obj": "not a mesh\n"}))],
     ["0 usable objects", "a.stl", "unreadable", "b.obj"]),
    ("truncated-obj-only", lambda t: ["objects", "--profile", str(_mesh_profile(t, {"box.obj": _cut_faces(_box_obj())}))],
     ["0 usable objects", "box.obj", "mid-line"]),
    ("empty-mesh-folder", lambda t: ["objects", "--profile", str(_mesh_profile(t, {}))], ["meshes", "no objects"]),
    ("mesh-ids-collide", lambda t: ["objects", "--profile", str(_mesh_profile(t, {"a b.obj": _box_obj(), "a+b.obj": _box_obj()}))],
     ["'a b.obj'", "'a+b.obj'", "'a_b'"]),
    ("mesh-dir-is-a-file", lambda t: ["objects", "--profile", str(_mesh_profile(t, None))], ["mesh_dir", "not a directory"]),
    ("file-where-folder-expected", lambda t: ["objects", "--profile", str(_profile(t)), "-o", str(_garbage(t / "f") / "m.parquet")],
     ["/f", "is a file, expected a directory"]),
]


def _without(key: str) -> dict:
    cols = _grasps()
    cols.pop(key)
    return cols


def _dup_folder(t: Path) -> Path:
    d = _dir(t / "gs")
    _write(d / "one.npz", _grasps())
    _write(d / "two.npz", _grasps())
    return d


def _folder(t: Path) -> Path:
    d = _dir(t / "gs")
    _write(d / "one.parquet", _grasps())
    return d


def _dir(p: Path) -> Path:
    p.mkdir(exist_ok=True)
    return p


def _garbage(p: Path) -> Path:
    p.write_bytes(b"\x00\x01garbage\xff" * 20)
    return p


def _pickled_npz(t: Path) -> Path:
    cols = _grasps()
    cols["object_id"] = np.array(["box_000", 1, None], dtype=object)
    np.savez(t / "g.npz", **cols)
    return t / "g.npz"


def _profile_like_tiny(t: Path) -> Path:
    p = t / "tiny.yaml"
    p.write_text("name: tiny\nobjects: {source: procedural, n_objects: 1, kinds: [box], scales: [0.06]}\n")
    return p


def _mesh_profile(t: Path, files: dict | None) -> Path:
    d = _mesh_dir(t, files) if files is not None else _garbage(t / "meshes_file")
    return _profile(t, "meshrun", f"{{source: mesh_folder, mesh_dir: '{d}', scales: [0.08], decomposition: hull}}")


def _snapshot(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(root.rglob("*"))}  # fmt: skip


@pytest.mark.parametrize("case, setup, words", CASES, ids=[c[0] for c in CASES])
def test_bad_input_fails_clearly_and_writes_nothing(case, setup, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    work = _dir(tmp_path / "work")
    argv = setup(work)
    if "--profile" not in argv:  # keep everything (object caches too) under tmp_path
        argv += ["--profile", str(_profile(work))]
    earlier = work / "earlier_results.parquet"  # an output from before must survive
    earlier.write_bytes(b"earlier")
    before = _snapshot(tmp_path)
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, f"{case}: exit code {code}, stderr {err!r}"
    assert "Traceback" not in err
    errors = [line for line in err.splitlines() if line.startswith(f"ragrasp {argv[0]}: error: ")]
    assert len(errors) == 1 and err.endswith(errors[0]), err  # one line (skipped-object warnings may precede)
    err = errors[0]
    for word in words:
        assert word in err, f"{case}: {word!r} not in {err!r}"
    assert _snapshot(tmp_path) == before, f"{case}: files were written or changed"


def test_truncated_obj_is_reported_as_truncated_not_as_a_smaller_object(tmp_path):
    text = _box_obj()
    (tmp_path / "whole.obj").write_text(text)
    (tmp_path / "cut.obj").write_text(_cut_faces(text))
    assert load_mesh_parts(tmp_path / "whole.obj")[0].mesh.is_watertight
    with pytest.raises(ObjectError, match=r"cut.obj: unreadable OBJ .*(truncated|cut mid-line)"):
        load_mesh_parts(tmp_path / "cut.obj")
    (tmp_path / "no_newline.obj").write_text(text.rstrip("\n"))  # complete, just no final newline: fine
    assert load_mesh_parts(tmp_path / "no_newline.obj")[0].mesh.is_watertight


def test_outputs_get_umask_permissions(tmp_path):
    import os

    from ragrasp.atomic import write_parquet, write_text
    import pyarrow as pa

    old = os.umask(0o027)
    try:
        a = write_text("x", tmp_path / "a.txt")
        b = write_parquet(pa.table({"x": [1]}), tmp_path / "b.parquet")
    finally:
        os.umask(old)
    assert oct(a.stat().st_mode & 0o777) == oct(0o640) and oct(b.stat().st_mode & 0o777) == oct(0o640)


def test_command_line_exit_code_and_message(tmp_path):
    """The same through a real process: exit status 2, the error as the last stderr line, input intact."""
    import subprocess
    import sys

    grasps = _write(tmp_path / "g.parquet", _grasps())
    before = grasps.read_bytes()
    cmd = [sys.executable, "-m", "ragrasp.cli", "evaluate", str(grasps), "-o", str(grasps),
           "--profile", str(_profile(tmp_path))]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("ragrasp evaluate: error: -o ")
    assert "Traceback" not in proc.stderr and grasps.read_bytes() == before
