"""Bad inputs of `ragrasp grasp` (issue #22) and the meshes it must accept (issue #20, item 3).

Every refusal is asserted the same way: exit code 2, exactly one stderr line naming the flag / file and
what was expected, and *nothing written* (the whole working folder, hidden files included, is
byte-identical afterwards). Categories: data loss (outputs vs inputs and foreign files), all-dropped
tabletops, degenerate clouds / meshes, truncated files, argument parsing (and the order of the checks),
broken runs; then what must succeed: several bodies, open surfaces, unshared vertices, cm / mm units,
--size, the run's own Stage III settings, and re-runs onto the command's own outputs.

Most refusals need no trained run: they must happen before any run is read, so the tests pass a run
folder that is not a run (``notarun/``): had the check been skipped, the error would name the run.
The heavy cases share one small trained run built in tmp (`tests.grasp_run`, as tests/test_inference.py).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from ragrasp.cli import main as cli_main
from ragrasp.inference.errors import InputError
from ragrasp.inference.inputs import load_user_object
from ragrasp.inference.outputs import DGB_MARKER
from ragrasp.inference.pipeline import grasp_object, load_trained
from ragrasp.inference.request import GraspRequest
from ragrasp.inference.runs import resolve_run, stage3_settings
from tests.grasp_run import TYPES, build_run, write_stage3_samples

pytestmark = pytest.mark.usefixtures("torch_one_thread")

ROOT = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------------------------- helpers


def tree(folder: Path) -> dict[str, str]:
    """{relative path: sha256 or 'dir'} of everything under ``folder``, hidden entries included."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def refused(capsys, work: Path, argv: list[str], *needles: str) -> str:
    """Run `ragrasp grasp ARGV` in-process; assert exit 2, one line containing every needle, nothing written."""
    before = tree(work)
    rc = cli_main(["grasp", *map(str, argv)])
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and lines[0].startswith("ragrasp grasp: error: "), (argv, cap.err)
    for n in needles:
        assert n in lines[0], (argv, n, lines[0])
    assert cap.out == "", cap.out
    assert tree(work) == before, f"{argv}: files changed"
    return lines[0]


def box(path: Path, extents=(0.05, 0.06, 0.07), scale: float = 1.0) -> Path:
    m = trimesh.creation.box(np.asarray(extents) * scale)
    m.export(path)
    return path


def patch(n: int = 600, seed: int = 0) -> np.ndarray:
    """A curved partial-view-like patch (a quarter cylinder side, r 3 cm, h 8 cm) [m]."""
    rng = np.random.default_rng(seed)
    a, z = rng.uniform(0, np.pi / 2, n), rng.uniform(-0.04, 0.04, n)
    return np.stack([0.03 * np.cos(a), 0.03 * np.sin(a), z], axis=1)


@pytest.fixture
def work(tmp_path, monkeypatch):
    """A working folder with a folder that is not a run (``notarun``): the CLI's cwd."""
    (tmp_path / "notarun").mkdir()
    monkeypatch.chdir(tmp_path)
    return tmp_path


NOT_A_RUN = "not a trained GAI run"  # what the first run check says: every earlier check has passed


# ----------------------------------------------------------------------------------------------- data loss


def test_summary_name_equal_to_the_input_is_refused(work, capsys):
    np.savetxt(work / "scan_summary.txt", patch())
    refused(capsys, work, ["scan_summary.txt", "-o", "scan.parquet", "--run", "notarun"],
            "scan_summary.txt", "is the input")  # fmt: skip


def test_input_inside_the_dgb_folder_is_refused(work, capsys):
    (work / "g_dgb").mkdir()
    box(work / "g_dgb" / "obj.stl")
    (work / "g_dgb" / DGB_MARKER).write_text("even a marked folder: it would be replaced with the input in it")
    refused(capsys, work, ["g_dgb/obj.stl", "-o", "g.parquet", "--run", "notarun"], "g_dgb", "holds the input")


def test_camera_file_is_an_input_too(work, capsys):
    np.save(work / "scan.npy", patch())
    np.savetxt(work / "g_summary.txt", np.eye(4))
    refused(capsys, work, ["scan.npy", "--camera", "g_summary.txt", "-o", "g.parquet", "--run", "notarun"],
            "g_summary.txt", "is the input")  # fmt: skip


@pytest.mark.parametrize("name", ["g.parquet", "g.npz", "g_sheet.png", "g_summary.txt"])
def test_foreign_files_at_output_paths_are_refused(work, capsys, name):
    box(work / "obj.stl")
    (work / name).write_bytes(b"the user's own file\n")
    refused(capsys, work, ["obj.stl", "-o", "g" + (".npz" if name == "g.npz" else ".parquet"), "--run", "notarun"],
            name, "not written by ragrasp grasp")  # fmt: skip


def test_foreign_dgb_folder_is_refused_unless_not_written(work, capsys):
    box(work / "obj.stl")
    (work / "g_dgb").mkdir()
    (work / "g_dgb" / "notes.txt").write_text("mine")
    refused(capsys, work, ["obj.stl", "-o", "g.parquet", "--run", "notarun"], "g_dgb", DGB_MARKER)
    # with --no-dgb the folder is no output: every output check passes and the run check speaks
    refused(capsys, work, ["obj.stl", "-o", "g.parquet", "--no-dgb", "--run", "notarun"], NOT_A_RUN)


def test_output_below_a_regular_file_or_onto_a_directory(work, capsys):
    box(work / "obj.stl")
    (work / "afile").write_text("x")
    refused(capsys, work, ["obj.stl", "-o", "afile/sub/g.parquet", "--run", "notarun"], "afile", "is a file, not a folder")
    (work / "d.parquet").mkdir()
    refused(capsys, work, ["obj.stl", "-o", "d.parquet", "--run", "notarun"], "d.parquet", "is a directory")
    refused(capsys, work, ["obj.stl", "-o", "g.csv", "--run", "notarun"], "g.csv", ".parquet or .npz")


# ----------------------------------------------------------------------------------------------- tabletop


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "top"])
def test_table_values_refused_at_parsing(work, capsys, value):
    box(work / "obj.stl")
    refused(capsys, work, ["obj.stl", "--table", value, "-o", "g.parquet", "--run", "/nowhere"], "--table", value)


def test_table_above_the_object_refused_before_the_run(work, capsys):
    box(work / "obj.stl")  # z in [-0.035, 0.035] in the input frame
    refused(capsys, work, ["obj.stl", "--table", "0.2", "-o", "g.parquet", "--run", "notarun"],
            "--table 0.2", "above the object's top")  # fmt: skip
    refused(capsys, work, ["obj.stl", "--table", "0.035", "-o", "g.parquet", "--run", "notarun"], "above the object's top")
    # the same height is below the top once --up y turns the 6 cm side upwards (top at +0.03 -> not refused early)
    refused(capsys, work, ["obj.stl", "--table", "0.0", "--up", "y", "-o", "g.parquet", "--run", "notarun"], NOT_A_RUN)


# ----------------------------------------------------------------------------------------------- degenerate


@pytest.mark.parametrize("direction", [(1, 1, 1), (1, 0, 0), (0.3, -0.2, 0.9)])
def test_points_on_one_line_are_refused_in_every_orientation(work, capsys, direction):
    t = np.linspace(0, 0.1, 500)[:, None]
    np.save(work / "line.npy", t * np.asarray(direction) / np.linalg.norm(direction))
    refused(capsys, work, ["line.npy", "-o", "g.parquet", "--run", "notarun"], "line.npy", "one line")


def test_few_distinct_points_are_refused(work, capsys):
    five = patch(5)
    np.save(work / "dup.npy", five[np.arange(4100) % 5])
    refused(capsys, work, ["dup.npy", "-o", "g.parquet", "--run", "notarun"], "dup.npy", "only 5 distinct points of 4100")


def test_flat_patch_is_one_rule_in_every_orientation(work, capsys):
    """A flat patch (a box face seen head-on) is a valid partial view, lying in z = 0 or tilted."""
    rng = np.random.default_rng(1)
    flat = np.c_[rng.uniform(-0.04, 0.04, (800, 2)), np.zeros(800)]
    rot = trimesh.transformations.rotation_matrix(0.7, [1, 2, 0.5])[:3, :3]
    np.save(work / "flat.npy", flat)
    np.save(work / "tilted.npy", flat @ rot.T)
    for name in ("flat.npy", "tilted.npy"):
        refused(capsys, work, [name, "-o", "g.parquet", "--run", "notarun"], NOT_A_RUN)  # accepted: the run speaks
        obj = load_user_object(work / name)
        assert obj.points.shape == (800, 3)


@pytest.mark.parametrize("tilt", [0.0, 0.6])
def test_flat_mesh_is_refused_in_every_orientation(work, capsys, tilt):
    sheet = trimesh.creation.box((0.08, 0.06, 0.0))
    sheet.apply_transform(trimesh.transformations.rotation_matrix(tilt, [1, 1, 0]))
    sheet.export(work / "sheet.stl")
    refused(capsys, work, ["sheet.stl", "-o", "g.parquet", "--run", "notarun"], "sheet.stl", "zero volume")


# ----------------------------------------------------------------------------------------------- truncated


def _cut(path: Path, keep: float = 0.7) -> Path:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    return path


def _truncated_files(d: Path) -> list[Path]:
    pts = patch(500)
    files = []
    trimesh.PointCloud(pts).export(d / "bin.ply")
    files.append(_cut(d / "bin.ply"))
    trimesh.PointCloud(pts).export(d / "ascii.ply", encoding="ascii")
    files.append(_cut(d / "ascii.ply"))  # cut mid-line: fewer vertex lines than the header promises
    box(d / "mesh.ply")
    files.append(_cut(d / "mesh.ply"))
    box(d / "bin.stl")
    files.append(_cut(d / "bin.stl"))
    trimesh.creation.box((0.05, 0.06, 0.07)).export(d / "ascii.stl", file_type="stl_ascii")
    files.append(_cut(d / "ascii.stl"))
    np.savetxt(d / "cut.xyz", pts)  # '%.18e': cut mid-number, 1.9385...e-02 would read as 1.9385 (metres)
    files.append(d / "cut.xyz")
    (d / "cut.xyz").write_bytes((d / "cut.xyz").read_bytes()[:-15])
    np.save(d / "cut.npy", pts)
    files.append(_cut(d / "cut.npy"))
    head = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 500\nHEIGHT 1\nPOINTS 500\nDATA binary\n"
    (d / "cut.pcd").write_bytes(head.encode() + pts.astype("<f4").tobytes()[:3000])
    files.append(d / "cut.pcd")
    return files


def test_truncated_files_are_named_as_truncated(work, capsys):
    for path in _truncated_files(work):
        refused(capsys, work, [path.name, "-o", "g.parquet", "--run", "notarun"], path.name, "truncated")


def test_binary_stl_header_count_beyond_the_body(work, capsys):
    box(work / "b.stl")
    data = bytearray((work / "b.stl").read_bytes())
    data[80:84] = struct.pack("<I", 13)  # 12 triangles stored, 13 promised
    (work / "b.stl").write_bytes(bytes(data))
    refused(capsys, work, ["b.stl", "-o", "g.parquet", "--run", "notarun"], "b.stl", "promises 13 triangles")


# ----------------------------------------------------------------------------------------------- arguments

ARG_CASES = [
    (["--types", "1,1", "-k", "10"], "type 1 is listed twice"),
    (["--types", ","], "no empty entries"),
    (["--types", "1,x"], "--types"),
    (["--types", "1,2,3", "-k", "2"], "fewer grasps than types"),
    (["--types", "99"], "99 is not a grasp type id"),
    (["--type", "99"], "--type '99'"),
    (["--type", "1", "--types", "2"], "--type and --types both given"),
    (["--tau", "nan"], "--tau 'nan'"),
    (["--tau", "abc"], "--tau 'abc'"),
    (["--tau", "-0.5"], "--tau '-0.5'"),
    (["--seed", "-1"], "--seed '-1'"),
    (["--seed", "1.5"], "--seed '1.5'"),
    (["--seed", str(2**32)], "--seed"),
    (["-k", "0"], "-k '0'"),
    (["-k", "ten"], "-k 'ten'"),
    (["-k", "1001"], "expected 1-1000"),
    (["--up", "-w"], "--up '-w'"),
    (["--up", "xy"], "--up 'xy'"),
    (["--units", "km"], "--units 'km'"),
    (["--size", "0"], "--size 0"),
    (["--size", "nan"], "--size 'nan'"),
    (["--size", "0.08", "--units", "mm"], "--size and --units both given"),
    (["--camera", "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"], "--camera applies to captured point clouds"),
    (["--storage", "nowhere"], "--storage nowhere: no such folder"),
]


@pytest.mark.parametrize("extra,needle", ARG_CASES, ids=[" ".join(a) for a, _ in ARG_CASES])
def test_bad_arguments_before_any_work(work, capsys, extra, needle):
    """Each refused in one line although the run is missing: arguments are checked first."""
    box(work / "obj.stl")
    refused(capsys, work, ["obj.stl", *extra, "-o", "g.parquet", "--run", "/no/such/run"], needle)


CLOUD_CASES = [
    (["--verify"], "--verify needs the object's mesh"),
    (["--size", "0.08"], "--size applies to meshes"),
    (["--camera", "missing_pose.txt"], "--camera missing_pose.txt: no such file"),
    (["--camera", "notarun"], "is a directory"),
    (["--camera", "1 2 3"], "expected 16 finite numbers"),
    (["--camera", "2 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"], "not a rotation"),
]


@pytest.mark.parametrize("extra,needle", CLOUD_CASES, ids=[" ".join(a) for a, _ in CLOUD_CASES])
def test_bad_cloud_arguments_before_any_work(work, capsys, extra, needle):
    np.save(work / "scan.npy", patch())
    refused(capsys, work, ["scan.npy", *extra, "-o", "g.parquet", "--run", "/no/such/run"], needle)


def test_input_path_problems(work, capsys):
    (work / "adir.stl").mkdir()
    refused(capsys, work, ["adir.stl", "-o", "g.parquet"], "adir.stl: is a directory")
    refused(capsys, work, ["missing.obj", "-o", "g.parquet"], "missing.obj: no such file")
    (work / "obj.docx").write_text("x")
    refused(capsys, work, ["obj.docx", "-o", "g.parquet"], "unknown file type '.docx'")
    (work / "empty.stl").write_bytes(b"")
    refused(capsys, work, ["empty.stl", "-o", "g.parquet", "--run", "notarun"], "empty.stl", "empty file")


def test_up_minus_axis_parses_as_documented(work, capsys):
    """`--up -z` reaches the checks after parsing (argparse alone reads '-z' as an option)."""
    box(work / "obj.stl")
    refused(capsys, work, ["obj.stl", "--up", "-z", "-o", "g.parquet", "--run", "/no/such/run"], "--run /no/such/run")
    refused(capsys, work, ["obj.stl", "--up", "-y", "--tau", "nan", "-o", "g.parquet"], "--tau 'nan'")
    obj = load_user_object(work / "obj.stl", up="-z")
    np.testing.assert_allclose(obj.rotation @ [0, 0, -1], [0, 0, 1], atol=1e-12)


def test_check_order_arguments_then_outputs_then_input_then_run(work, capsys):
    (work / "g_summary.txt").write_text("mine")
    refused(capsys, work, ["missing.stl", "--tau", "nan", "-o", "g.parquet"], "missing.stl")  # the input's kind first
    box(work / "obj.stl")
    refused(capsys, work, ["obj.stl", "--tau", "nan", "-o", "g.parquet", "--run", "/no/such/run"], "--tau")
    refused(capsys, work, ["obj.stl", "-o", "g.parquet", "--run", "/no/such/run"], "g_summary.txt")
    refused(capsys, work, ["obj.stl", "-o", "h.parquet", "--run", "/no/such/run"], "--run /no/such/run")


# ----------------------------------------------------------------------------------------------- sizes


def test_size_errors_name_the_plausible_units(work, capsys):
    box(work / "seven.stl", (7.0, 7.0, 7.0))  # 7 m box: plausible in cm, not mm
    msg = refused(capsys, work, ["seven.stl", "-o", "g.parquet", "--run", "notarun"], "half-diagonal is 6.062 m",
                  "--units cm", "--size")  # fmt: skip
    assert "--units mm" not in msg
    box(work / "mm.stl", scale=1000.0)
    msg = refused(capsys, work, ["mm.stl", "-o", "g.parquet", "--run", "notarun"], "--units mm")
    assert "--units cm" not in msg
    box(work / "tiny.stl", scale=0.001)  # sub-millimetre: no unit makes it hand-sized
    refused(capsys, work, ["tiny.stl", "-o", "g.parquet", "--run", "notarun"], "--size HALF_DIAGONAL_M")
    refused(capsys, work, ["mm.stl", "--size", "0.08", "-o", "g.parquet", "--run", "notarun"], NOT_A_RUN)


# ----------------------------------------------------------------------------------------------- meshes #20


def _mug(scale: float = 1.0) -> trimesh.Trimesh:
    """A mug-like mesh: a closed body and a handle, two separate bodies in one file."""
    body = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=32)
    handle = trimesh.creation.torus(0.025, 0.006, major_sections=24, minor_sections=8)
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([0.065, 0.0, 0.0])
    mug = trimesh.util.concatenate([body, handle])
    mug.apply_scale(scale)
    return mug


def _accepted_meshes(d: Path) -> dict[str, dict]:
    _mug().export(d / "mug.stl")
    b = trimesh.creation.box((0.06, 0.05, 0.09))
    top = np.isclose(b.triangles_center[:, 2], 0.045)
    trimesh.Trimesh(b.vertices, b.faces[~top]).export(d / "open_box.obj")
    c = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=24)
    trimesh.Trimesh(c.vertices, c.faces[np.abs(c.face_normals[:, 2]) < 0.5]).export(d / "tube.ply")
    tri = b.vertices[b.faces].reshape(-1, 3)
    trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), process=False).export(d / "unshared.obj")
    _mug(100.0).export(d / "mug_cm.stl")
    _mug(1000.0).export(d / "mug_mm.obj")
    return {"mug.stl": {}, "open_box.obj": {}, "tube.ply": {}, "unshared.obj": {}, "mug_cm.stl": {"units": "cm"},
            "mug_mm.obj": {"units": "mm"}, "mug_mm.obj/size": {"size": 0.08}}  # fmt: skip


@pytest.fixture(scope="module")
def storage(tmp_path_factory):
    root = tmp_path_factory.mktemp("graspbad") / "storage"
    build_run(root, "plain", das=False)
    return root


@pytest.fixture(scope="module")
def loaded(storage):
    return load_trained(resolve_run(storage / "runs" / "plain", storage))


def test_meshes_the_object_library_accepts_give_k_grasps(loaded, tmp_path):
    cases = _accepted_meshes(tmp_path)
    mug_hd = load_user_object(tmp_path / "mug.stl").half_diagonal
    for name, kw in cases.items():
        obj = load_user_object(tmp_path / name.split("/")[0], **kw)
        assert obj.mesh is not None, name
        if name.startswith("mug") and "size" not in kw:
            assert obj.n_bodies == 2 and abs(obj.half_diagonal - mug_hd) < 1e-6, name  # cm / mm to metres
        if "size" in kw:
            assert abs(obj.half_diagonal - 0.08) < 1e-9
        if name in ("open_box.obj", "tube.ply"):
            assert not obj.watertight
        res = grasp_object(loaded, obj, GraspRequest(k=3, types=TYPES[:1]))
        assert len(res) == 3 and np.isfinite(res.log_prob).all(), name
        assert res.partial.shape == (4096, 3)


def test_verify_decomposes_a_mesh_of_several_bodies(loaded, storage, tmp_path):
    b1 = trimesh.creation.box((0.04, 0.04, 0.08))
    b2 = b1.copy()
    b2.apply_translation((0.06, 0.0, 0.0))
    trimesh.util.concatenate([b1, b2]).export(tmp_path / "two.stl")
    obj = load_user_object(tmp_path / "two.stl")
    assert obj.n_bodies == 2
    res = grasp_object(loaded, obj, GraspRequest(k=2, types=TYPES[:1], verify=True), storage)
    assert res.verdicts.num_rows == 2
    assert res.asset.meta["status"] in ("ok_coacd", "ok_hull_approx") and len(res.asset.parts) >= 1
    if res.asset.meta["status"] == "ok_coacd":
        assert len(res.asset.parts) >= 2  # one convex piece per box at least: the view's single mesh is not used


def test_table_that_drops_every_candidate_writes_nothing(loaded, storage, work, capsys):
    box(work / "obj.stl")  # top at z = +0.035: a tabletop 0.5 mm below it leaves no room for a hand
    for extra in ([], ["--no-dgb", "--no-sheet"]):
        refused(capsys, work, ["obj.stl", "--table", "0.0345", "--types", "1", "-k", "2", *extra, "-o", "g.parquet",
                               "--run", storage / "runs" / "plain"],
                "no grasp clears the table at z=0.0345", "candidates reach below it")  # fmt: skip


# ----------------------------------------------------------------------------------------------- runs


@pytest.fixture(scope="module")
def broken_runs(storage):
    """Copies of the run, each broken one way (the copies share the storage root's views)."""
    src = storage / "runs" / "plain"
    out = {}
    for name in ("badckpt", "badledger", "noindex", "retr3"):
        shutil.copytree(src, storage / "runs" / name)
        out[name] = storage / "runs" / name
    ckpt = out["badckpt"] / "models" / "nflow_comp" / "checkpoint.pt"
    ckpt.write_bytes(b"not a torch checkpoint" * 10)
    (out["badledger"] / "gai" / "stage1_ledger.parquet").write_bytes(b"PAR1 garbage")
    shutil.rmtree(out["noindex"] / "gai" / "index")
    write_stage3_samples(storage, "retr3", n_retr=3, fill="random")
    return out


@pytest.mark.parametrize("name,needle", [("badckpt", "unreadable +Comp checkpoint"),
                                         ("badledger", "unreadable Stage I ledger"),
                                         ("noindex", "missing retrieval index")])  # fmt: skip
def test_broken_runs_are_one_line(broken_runs, work, capsys, name, needle):
    box(work / "obj.stl")
    refused(capsys, work, ["obj.stl", "--run", broken_runs[name], "-o", "g.parquet"], needle)


def test_types_outside_the_run_and_outputs_inside_it(storage, work, capsys):
    box(work / "obj.stl")
    run = storage / "runs" / "plain"
    refused(capsys, work, ["obj.stl", "--type", "5", "--run", run, "-o", "g.parquet"], "--type 5",
            "D^succ for types [1, 2]")  # fmt: skip
    before = tree(run)
    refused(capsys, work, ["obj.stl", "--run", run, "-o", run / "gai" / "g.parquet"], "inside the run")
    assert tree(run) == before


def test_grasp_samples_with_the_runs_stage3_settings_and_reruns_onto_its_own_outputs(broken_runs, storage, work,
                                                                                      capsys):  # fmt: skip
    run3 = broken_runs["retr3"]
    s = stage3_settings(resolve_run(run3, storage))
    assert (s.n_retr, s.fill, s.candidates_per_grasp) == (3, "random", 10) and "samples_gai" in s.source
    assert stage3_settings(resolve_run(storage / "runs" / "plain", storage)).source.startswith("Stage III defaults")
    box(work / "obj.stl")
    argv = ["grasp", "obj.stl", "--run", str(run3), "--types", "1,2", "-k", "4", "--no-sheet", "-o", "out/g.parquet"]
    assert cli_main(argv) == 0
    text = capsys.readouterr().out
    assert "3 retrieved latents per type, fill random" in text and "samples_gai" in text
    meta = json.loads(pq.read_schema(work / "out" / "g.parquet").metadata[b"ragrasp_grasp"])
    assert meta["stage3"]["n_retr"] == 3 and meta["stage3"]["fill"] == "random"
    assert max(meta["from_retrieval"].values()) <= 3
    assert pq.read_table(work / "out" / "g.parquet").num_rows == 4
    # a re-run replaces its own outputs (marked), and only those
    (work / "out" / "mine.txt").write_text("keep me")
    assert cli_main(argv[:-2] + ["--seed", "1", "-o", "out/g.parquet"]) == 0
    capsys.readouterr()
    assert (work / "out" / "mine.txt").read_text() == "keep me" and (work / "out" / "g_dgb" / DGB_MARKER).is_file()
    assert sorted(p.name for p in (work / "out").iterdir()) == ["g.parquet", "g_dgb", "g_summary.txt", "mine.txt"]
    res_default = grasp_object(load_trained(resolve_run(storage / "runs" / "plain", storage)),
                               load_user_object(work / "obj.stl"), GraspRequest(k=4, types=TYPES))  # fmt: skip
    assert max(res_default.from_retrieval.values()) > 3  # the default n_retr 10 retrieves more: the setting matters


# ----------------------------------------------------------------------------------------------- processes


def test_real_processes_exit_2_without_traceback(broken_runs, tmp_path):
    """The installed entry point as a user runs it: one line, exit 2, no traceback, nothing written."""
    box(tmp_path / "obj.stl")
    box(tmp_path / "cut.stl")
    _cut(tmp_path / "cut.stl")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cases = [(["obj.stl", "--run", str(broken_runs["badckpt"])], "unreadable +Comp checkpoint"),
             (["cut.stl", "--run", str(broken_runs["retr3"])], "truncated"),
             (["obj.stl", "--types", ",", "--up", "-z"], "--types")]  # fmt: skip
    for argv, needle in cases:
        before = tree(tmp_path)
        p = subprocess.run([sys.executable, "-m", "ragrasp.cli", "grasp", *argv, "-o", "g.parquet"], cwd=tmp_path,
                           env=env, capture_output=True, text=True, timeout=300)  # fmt: skip
        assert p.returncode == 2 and "Traceback" not in p.stderr, (argv, p.stderr)
        assert len(p.stderr.strip().splitlines()) == 1 and needle in p.stderr, (argv, p.stderr)
        assert tree(tmp_path) == before


def test_input_errors_are_input_errors_for_library_callers(tmp_path):
    """A service calls the same functions: the same one-line InputError, no CLI needed."""
    from ragrasp.inference.outputs import check_outputs
    from ragrasp.inference.request import check_request

    with pytest.raises(InputError, match="listed twice"):
        check_request(k=10, types=[1, 1])
    with pytest.raises(InputError, match="--tau"):
        check_request(tau=float("nan"))
    assert check_request(k=4.0, types="1,2", seed=3).types == (1, 2)
    np.savetxt(tmp_path / "s_summary.txt", patch())
    with pytest.raises(InputError, match="is the input"):
        check_outputs(tmp_path / "s.parquet", [tmp_path / "s_summary.txt"])
