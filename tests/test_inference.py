"""`ragrasp grasp`: a real (small) trained run built in tmp, the user's mesh / cloud end to end,
DAS vs explicit types, the tabletop filter, verification, outputs, and one-line errors on bad input."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from ragrasp.cli import main as cli_main
from ragrasp.inference.errors import InputError
from ragrasp.inference.inputs import load_user_object
from ragrasp.inference.outputs import check_outputs, write_outputs
from ragrasp.inference.pipeline import grasp_object, load_trained
from ragrasp.inference.request import GraspRequest
from ragrasp.inference.runs import find_runs, resolve_run
from ragrasp.retrieval.index import RetrievalIndex
from ragrasp.sim.grasp_set import load_grasp_set
from tests.grasp_run import TYPES, build_run

pytestmark = pytest.mark.usefixtures("torch_one_thread")

@pytest.fixture(scope="module")
def storage(tmp_path_factory):
    root = tmp_path_factory.mktemp("grasp") / "storage"
    build_run(root, "plain", das=False)
    build_run(root, "withdas", das=True)
    return root


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "mug_body.stl"
    trimesh.creation.cylinder(radius=30.0, height=90.0, sections=24).export(path)  # millimetres
    return path


def test_most_capable_run_is_the_one_with_das(storage):
    runs = find_runs(storage)
    assert [r.name for r in runs] == ["withdas", "plain"]
    assert resolve_run(None, storage).name == "withdas"
    assert resolve_run(storage / "runs" / "plain" / "models" / "nflow_comp" / "checkpoint.pt", storage).name == "plain"
    keyed = storage / "runs" / "withdas" / "models" / "nflow_comp" / "data-0123456789abcdef" / "checkpoint.pt"
    assert runs[0].checkpoint == keyed and resolve_run(keyed, storage).checkpoint == keyed
    with pytest.raises(InputError, match="no trained run"):
        resolve_run(None, storage / "nowhere")


def test_mesh_end_to_end_with_das_retrieval_and_outputs(storage, mesh_file, tmp_path):
    loaded = load_trained(resolve_run(None, storage))
    obj = load_user_object(mesh_file, units="mm")
    assert abs(obj.half_diagonal - 0.5 * np.sqrt(60**2 + 60**2 + 90**2) / 1000) < 1e-3  # real size kept, metres
    res = grasp_object(loaded, obj, GraspRequest(k=6, seed=3))
    assert res.type_source.startswith("DAS") and sum(res.plan.values()) == 6 and set(res.plan) <= set(TYPES)
    assert len(res) == 6 and np.all(np.diff(res.log_prob) <= 0)  # top-k by likelihood
    assert sum(res.from_retrieval.values()) > 0  # retrieved D^succ successes were inverted and decoded
    assert res.partial.shape == (4096, 3) and np.isfinite(res.completed).all()
    again = grasp_object(loaded, load_user_object(mesh_file, units="mm"), GraspRequest(k=6, seed=3))
    np.testing.assert_array_equal(res.squeeze, again.squeeze)  # seeded
    paths = write_outputs(res, tmp_path / "out" / "g.parquet")
    gs = load_grasp_set(paths["grasps"])  # the project's own reader accepts it
    assert len(gs) == 6 and np.allclose(gs.squeeze, res.squeeze)
    meta = json.loads(pq.read_schema(paths["grasps"]).metadata[b"ragrasp_grasp"])
    assert meta["units"] == 1e-3 and len(meta["frame_offset"]) == 3
    assert len(list((paths["dgb"] / "graspdata").rglob("*.npy"))) == 6
    assert paths["sheet"].read_bytes()[:4] == b"\x89PNG"
    assert "DAS" in paths["summary"].read_text()
    assert check_outputs(tmp_path / "out" / "g.parquet", [mesh_file]) == paths  # all four marked as ours: a re-run may replace them


def test_explicit_types_table_filter_and_cloud_input(storage, tmp_path):
    loaded = load_trained(resolve_run(storage / "runs" / "plain", storage))
    from ragrasp.perception.store import read_views

    sid = RetrievalIndex.load(storage / "runs" / "plain" / "gai" / "index").scene_ids[0]
    pts = read_views(storage / "pointclouds", sid).points[0] * 1000 + np.array([10.0, -20.0, 400.0])
    np.save(tmp_path / "scan.npy", pts)
    obj = load_user_object(tmp_path / "scan.npy", units="mm")
    res = grasp_object(loaded, obj, GraspRequest(k=4, type_id=2))
    assert res.plan == {2: 4} and set(res.type_id.tolist()) == {2}
    assert abs(res.obj.offset[2] - 0.4) < 0.05  # the origin found on the completion lies near the object
    allres = grasp_object(loaded, load_user_object(tmp_path / "scan.npy", units="mm"), GraspRequest(k=4, types="all"))
    assert allres.plan == {1: 2, 2: 2} and "no DAS" not in allres.type_source
    plain = grasp_object(loaded, load_user_object(tmp_path / "scan.npy", units="mm"), GraspRequest(k=4))
    assert "no DAS selector" in plain.type_source
    tab = grasp_object(loaded, load_user_object(tmp_path / "scan.npy", units="mm"), GraspRequest(k=4, type_id=2, table_z=0.0))
    assert tab.n_table_dropped > 0 or tab.table_z_obj < -0.1
    from ragrasp.inference.pipeline import hand_min_z
    from ragrasp.sim.protocol import EvalProtocol
    from ragrasp.sim.scene import GraspScene

    scene = GraspScene.build(tab.asset, EvalProtocol())
    assert all(hand_min_z(scene, p) >= tab.table_z_obj for p in tab.squeeze)
    with pytest.raises(InputError, match="--type 5"):
        grasp_object(loaded, load_user_object(tmp_path / "scan.npy", units="mm"), GraspRequest(type_id=5))
    with pytest.raises(InputError, match="--verify needs the object's mesh"):
        grasp_object(loaded, load_user_object(tmp_path / "scan.npy", units="mm"), GraspRequest(verify=True))


def test_verify_runs_the_six_force_test(storage, mesh_file):
    loaded = load_trained(resolve_run(storage / "runs" / "plain", storage))
    res = grasp_object(loaded, load_user_object(mesh_file, units="mm"), GraspRequest(k=2, verify=True), storage)
    stages = res.verdicts.column("fail_stage").to_pylist()
    assert res.verdicts.num_rows == 2 and all(f in ("", "penetration") or f.startswith("force:") for f in stages)
    assert res.asset.meta["status"].startswith("ok")  # collision parts from the library's decomposition


def _bad_inputs(d):
    np.save(d / "empty.npy", np.zeros((0, 3)))
    np.save(d / "few.npy", np.random.default_rng(0).random((50, 3)) * 0.05)
    a = np.random.default_rng(0).random((500, 3)) * 0.05
    a[7, 2] = np.inf
    np.save(d / "nan.npy", a)
    np.savetxt(d / "huge.xyz", np.random.default_rng(0).random((500, 3)) * 80.0)
    sheet = trimesh.Trimesh([[0, 0, 0], [0.05, 0, 0.05], [0, 0.06, 0.03], [0.05, 0.06, 0.08]], [[0, 1, 2], [1, 3, 2]])
    sheet.export(d / "flat.obj")  # a tilted flat sheet: no volume, whatever its orientation
    t = np.linspace(0, 0.08, 500)[:, None]
    np.save(d / "line.npy", t * np.array([[1.0, 1.0, 1.0]]))
    return {"empty.npy": "empty point cloud", "few.npy": "only 50 points", "nan.npy": "NaN/inf",
            "huge.xyz": "--units mm", "flat.obj": "zero volume", "line.npy": "one line",
            "missing.ply": "no such file"}  # fmt: skip


def test_bad_input_is_one_line_naming_the_file_and_writes_nothing(storage, tmp_path, capsys):
    cases = _bad_inputs(tmp_path)
    for name, expect in cases.items():
        out = tmp_path / "o" / f"{name}.parquet"
        rc = cli_main(["grasp", str(tmp_path / name), "--run", str(storage / "runs" / "plain"), "-o", str(out)])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1, (name, err)
        assert name in err and expect in err, (name, err)
        assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_cli_writes_grasps_for_a_mesh(storage, mesh_file, tmp_path, capsys):
    out = tmp_path / "cli" / "g.npz"
    rc = cli_main(["grasp", str(mesh_file), "--units", "mm", "--storage", str(storage), "--types", "1,2", "-k", "4",
                   "--no-sheet", "-o", str(out)])  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0 and "--types 1,2" in text and "withdas" in text
    with np.load(out) as z:
        assert z["squeeze"].shape == (4, 29) and sorted(set(z["type_id"].tolist())) == [1, 2]
    assert not (tmp_path / "cli" / "g_sheet.png").exists() and (tmp_path / "cli" / "g_dgb").is_dir()
    assert check_outputs(out, [mesh_file], sheet=False)["grasps"] == out  # the .npz is recognised as ours too


def test_cli_glb_folder_holds_one_3d_scene_per_grasp_and_refuses_a_foreign_folder(storage, mesh_file, tmp_path, capsys):
    out, scenes = tmp_path / "o" / "g.parquet", tmp_path / "scenes"
    argv = ["grasp", str(mesh_file), "--units", "mm", "--run", str(storage / "runs" / "plain"), "--types", "1,2",
            "-k", "3", "--no-sheet", "--no-dgb", "-o", str(out)]  # fmt: skip
    assert cli_main([*argv, "--glb", str(scenes)]) == 0
    files = sorted(scenes.glob("*.glb"))
    assert [f.name for f in files] == ["grasp_000.glb", "grasp_001.glb", "grasp_002.glb"]
    squeeze = pq.read_table(out).column("squeeze").to_pylist()
    for rank, f in enumerate(files):
        scene = trimesh.load(f)
        assert scene.metadata["rank"] == rank and scene.metadata["type_id"] in (1, 2)
        assert "hand/robot0:V_palm" in scene.graph.nodes_geometry
        assert any(n.startswith("object/") for n in scene.graph.nodes_geometry)
        palm, _ = scene.graph.get("hand/robot0:V_palm")
        x, y, z = palm[:3, 3]
        near = np.linalg.norm(np.asarray(squeeze)[:, :3] - [x, -z, y], axis=1)  # glTF y-up -> object frame
        assert near.argmin() == rank and near[rank] < 0.12  # each file holds its own grasp's hand
    assert cli_main([*argv, "--glb", str(scenes)]) == 0  # ours (marked): a re-run replaces it
    capsys.readouterr()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "keep.txt").write_text("mine")
    out.unlink()
    assert cli_main([*argv, "--glb", str(mine)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--glb {mine}" in err and "not written by ragrasp grasp" in err
    assert (mine / "keep.txt").read_text() == "mine" and not out.exists()  # nothing written, nothing replaced
    assert cli_main([*argv[:-1], str(scenes / "g.parquet"), "--glb", str(scenes)]) == 2  # -o inside the folder
    assert "would hold the grasps output" in capsys.readouterr().err
