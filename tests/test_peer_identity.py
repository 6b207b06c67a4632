"""Peer data keeps its identity (issue #22): record ids and order survive export -> import, stores
are evaluated in place with Stage 0-style verdicts, object ids are checked before anything is
written, and a re-run says what it did."""

import json
from pathlib import Path

import numpy as np
import pytest

from ragrasp.cli import main
from ragrasp.dataset.exporters import export_dgb
from ragrasp.dataset.importers import import_dgb
from ragrasp.dataset.manifest import read_manifest
from ragrasp.dataset.shard import make_shard
from ragrasp.dataset.store import list_shards, read_shard, write_shard
from ragrasp.dataset.verdicts import evaluate_store
from ragrasp.errors import ImportSourceError, StoreError
from ragrasp.hand.limits import joint_limits
from ragrasp.hand.pose import to_dgb_pose
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.sim.evaluator import lookup_from
from tests.shapes import box_asset

FIXTURES = json.loads((Path(__file__).parent / "fixtures" / "ground_truth_grasps.json").read_text())
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def random_poses(rng, n):
    lo, hi = joint_limits()
    p = np.zeros((n, 29))
    p[:, :3] = rng.normal(scale=0.1, size=(n, 3))
    q = rng.normal(size=(n, 4))
    p[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    p[:, 7:] = lo + rng.uniform(0.05, 0.95, size=(n, 22)) * (hi - lo)
    return p


def stage0_like_store(root: Path, n: int = 120, seed: int = 0) -> list:
    """Two shards of typed, evaluated grasps whose record ids are Stage 0's ('<scene>/t<type>/a<k>')."""
    rng = np.random.default_rng(seed)
    shards = []
    for oid, scale in (("box_000", 0.06), ("sphere_003", 0.08)):
        pre, grasp, squeeze = random_poses(rng, n), random_poses(rng, n), random_poses(rng, n)
        types = rng.choice([1, 2, 14], size=n).astype(np.int16)
        rid = np.array([f"{oid}/scale{int(scale * 1000):03d}/t{t}/a{1000 - 7 * k}" for k, t in enumerate(types)])
        data = make_shard(oid, scale, pre, grasp, squeeze, types, source="synth", record_id=rid, source_success=1)
        write_shard(root, data)
        shards.append(data)
    return shards


def test_export_import_round_trip_keeps_every_record_id_and_pose(tmp_path):
    """>= 100 files per shard: DGB's '10.npy' sorts before '2.npy' as a string; ids and order must survive."""
    shards = stage0_like_store(tmp_path / "a", n=120)
    written = export_dgb(tmp_path / "a", tmp_path / "dgb")
    assert sum(len(v) for v in written.values()) == 240
    report = import_dgb(tmp_path / "dgb", tmp_path / "b")
    assert (report.converted, report.new, report.present, report.rejected) == (240, 240, 0, [])
    for data in shards:
        back = read_shard(tmp_path / "b", data.scene_id)
        assert back.record_id.tolist() == data.record_id.tolist()  # 100 % of ids, in the same order
        for key in ("pregrasp", "grasp", "squeeze"):
            np.testing.assert_allclose(getattr(back, key), getattr(data, key), atol=1e-12, rtol=0)
        np.testing.assert_array_equal(back.type_id, data.type_id)


def test_rerun_reports_nothing_new(tmp_path):
    stage0_like_store(tmp_path / "a", n=5)
    export_dgb(tmp_path / "a", tmp_path / "dgb")
    first = import_dgb(tmp_path / "dgb", tmp_path / "b")
    again = import_dgb(tmp_path / "dgb", tmp_path / "b")
    assert "10 grasps read: 10 new, 0 already present" in first.summary()
    assert (again.new, again.present) == (0, 10)
    assert "10 grasps read: 0 new, 10 already present" in again.summary()


def test_unmatched_object_ids_fail_before_anything_is_written(tmp_path):
    stage0_like_store(tmp_path / "a", n=3)
    export_dgb(tmp_path / "a", tmp_path / "dgb")
    (tmp_path / "meshes").mkdir()
    box_asset().surface_mesh.export(tmp_path / "meshes" / "box_000.obj")
    cfg = ObjectSetConfig(source="mesh_folder", mesh_dir=tmp_path / "meshes", scales=(0.06,))
    with pytest.raises(ImportSourceError) as err:
        import_dgb(tmp_path / "dgb", tmp_path / "b", objects=cfg)
    msg = str(err.value)
    assert "1 object ids have no mesh in mesh_dir" in msg and "sphere_003" in msg and "sphere_003.{obj|" in msg
    assert "nothing written" in msg and "\n" not in msg
    assert not (tmp_path / "b").exists()
    procedural = ObjectSetConfig(n_objects=4, kinds=("box", "cylinder", "capsule", "sphere"), scales=(0.06,))
    with pytest.raises(ImportSourceError, match=r"scales \[0\.08\] of objects \['sphere_003'\] are not in objects"):
        import_dgb(tmp_path / "dgb", tmp_path / "b", objects=procedural)
    assert not (tmp_path / "b").exists()


def cube_store(tmp_path: Path) -> Path:
    """Three DGB files on the test cube: a known power grasp twice (source flag True / none) and the
    same hand 0.5 m away (flag True: the source was wrong)."""
    cube = box_asset()
    g = {k: np.array(v) for k, v in FIXTURES["cube_power"].items() if k != "object"}
    far = {k: v + np.r_[0.5, 0.0, 0.0, np.zeros(26)] for k, v in g.items()}
    for i, (poses, flag) in enumerate(((g, True), (far, True), (g, None))):
        rec = {f"{k}_qpos": to_dgb_pose(v) for k, v in poses.items()}
        rec.update(obj_path="objects/cube", obj_scale=cube.scale, obj_pose=IDENTITY)
        if flag is not None:
            rec["succ_flag"] = flag
        path = tmp_path / "src" / f"{i}.npy"
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, np.array(rec, dtype=object), allow_pickle=True)
    import_dgb(tmp_path / "src", tmp_path / "store", clip=True)
    return tmp_path / "store"


def test_evaluate_store_writes_stage0_verdicts_and_only_valid_exports_them(tmp_path):
    root = cube_store(tmp_path)
    before = read_shard(root, "cube/scale043")
    assert len(before) == 3 and not before.evaluated.any()
    with pytest.raises(StoreError, match="not validated.*ragrasp evaluate"):
        export_dgb(root, tmp_path / "none", only_valid=True)
    assert not (tmp_path / "none").exists()

    report = evaluate_store(root, lookup_from([box_asset()]))
    assert (report.n_total, report.n_judged, report.n_success) == (3, 3, 2)
    after = read_shard(root, "cube/scale043")
    assert after.record_id.tolist() == ["0.npy", "2.npy"] and after.evaluated.all() and after.success.all()
    assert np.isfinite(after.metrics["delta_pos"]).all()
    rej = after.rejected
    assert rej.record_id.tolist() == ["1.npy"] and rej.stage.tolist() == ["evaluator"]
    assert rej.reason.tolist() == ["force:-x"]
    row = read_manifest(root).to_pylist()[0]
    assert (row["n_evaluated"], row["n_success"], row["n_valid"], row["success_rate"]) == (3, 2, 2, 2 / 3)
    again = evaluate_store(root, lookup_from([box_asset()]))
    assert (again.n_judged, again.n_already) == (0, 2)
    written = export_dgb(root, tmp_path / "valid", only_valid=True)
    assert [p.name for p in written["cube/scale043"]] == ["0.npy", "1.npy"]


def test_evaluate_store_sample_judges_n_and_tops_up_later(tmp_path):
    root = cube_store(tmp_path)
    first = evaluate_store(root, lookup_from([box_asset()]), n=1, seed=0)
    assert first.n_judged == 1 and int(read_shard(root, "cube/scale043").evaluated.sum()) == first.n_success
    rest = evaluate_store(root, lookup_from([box_asset()]))
    assert rest.n_judged == 2 and first.n_success + rest.n_success == 2


def write_profile(tmp_path: Path, mesh_names=("cube",)) -> Path:
    (tmp_path / "meshes").mkdir(parents=True, exist_ok=True)
    for name in mesh_names:
        box_asset().surface_mesh.export(tmp_path / "meshes" / f"{name}.obj")
    path = tmp_path / "peer.yaml"
    path.write_text(f"name: peer_cli\nstorage_root: {tmp_path / 'storage'}\nobjects:\n  source: mesh_folder\n"
                    f"  mesh_dir: {tmp_path / 'meshes'}\n  scales: [{box_asset().scale}]\n"
                    "evaluation:\n  workers: 1\n")  # fmt: skip
    return path


def test_cli_import_checks_objects_revalidates_and_evaluates_stores(tmp_path, capsys):
    root = cube_store(tmp_path / "made")
    src = tmp_path / "made" / "src"
    assert main(["import", "dgb", str(src), "--clip", "--root", str(tmp_path / "r0"), "--revalidate", "2"]) == 2
    assert "--revalidate needs --profile" in capsys.readouterr().err and not (tmp_path / "r0").exists()
    wrong = write_profile(tmp_path / "wrong", mesh_names=("mug",))
    assert main(["import", "dgb", str(src), "--clip", "--root", str(tmp_path / "r1"), "--profile", str(wrong)]) == 2
    err = capsys.readouterr().err
    assert "object ids have no mesh" in err and "cube.{obj|" in err and not (tmp_path / "r1").exists()

    prof = write_profile(tmp_path / "ok")
    assert main(["import", "dgb", str(src), "--clip", "--root", str(tmp_path / "r2"), "--profile", str(prof),
                 "--revalidate", "all"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "3 grasps read: 3 new, 0 already present" in out and "evaluated 3 of 3 stored grasps" in out
    assert read_shard(tmp_path / "r2", "cube/scale043").rejected.stage.tolist() == ["evaluator"]
    assert main(["import", "dgb", str(src), "--clip", "--root", str(tmp_path / "r2"), "--profile", str(prof)]) == 0
    assert "0 new, 3 already present" in capsys.readouterr().out

    assert main(["evaluate", str(root), "--profile", str(prof), "-o", str(tmp_path / "res.parquet")]) == 0
    out = capsys.readouterr().out
    assert "evaluated 3 of 3 stored grasps in 1 shards: 2 pass" in out and (tmp_path / "res.parquet").exists()
    assert main(["export", "--root", str(root), "-o", str(tmp_path / "v"), "--only-valid"]) == 0
    assert len(list((tmp_path / "v").rglob("*.npy"))) == 2
    assert list_shards(root) == ["cube/scale043"]
