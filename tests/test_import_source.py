"""``dataset: {source: import}`` (issue #20 item 1): the profile section, the import + validation
that replaces Stage 0, and the store it leaves (what later stages read)."""

from pathlib import Path

import numpy as np
import pytest

from ragrasp.config import DatasetConfig, load_profile
from ragrasp.dataset.exporters import export_dgb
from ragrasp.dataset.manifest import build_manifest, read_manifest
from ragrasp.dataset.shard import make_shard
from ragrasp.dataset.source import import_source, validate_scene
from ragrasp.dataset.store import list_shards, read_shard, write_shard
from ragrasp.errors import ConfigError, ImportSourceError
from ragrasp.models.data import split_scenes
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.library import build_object_set
from tests.shapes import box_asset
from tests.test_importers import dexonomy_file
from tests.test_peer_identity import FIXTURES, random_poses


def test_dataset_section_validates_and_leaves_old_profiles_alone():
    with pytest.raises(ConfigError, match="needs dataset.format"):
        load_profile("tiny", {"dataset": {"source": "import"}})
    with pytest.raises(ConfigError, match="are for source 'import'"):
        load_profile("tiny", {"dataset": {"path": "x"}})
    with pytest.raises(ConfigError):
        load_profile("tiny", {"dataset": {"source": "import", "format": "graspit", "path": "x"}})
    tiny = load_profile("tiny")
    assert tiny.dataset.source == "synthesize" and "dataset" not in tiny.hash_payload()
    imp = load_profile("tiny_import")
    assert (imp.dataset.source, imp.dataset.format, imp.objects.source) == ("import", "dgb", "mesh_folder")
    assert imp.dataset_root == imp.run_dir / "dataset" and "dataset" in imp.hash_payload()


def cube_peer_source(tmp_path: Path, n_far: int = 2) -> tuple[DatasetConfig, ObjectSetConfig]:
    """A mesh folder with the test cube and DGB files of grasps on it: the known power grasp (passes)
    and `n_far` copies of it 0.5 m away (fail), all typed Large Diameter by our exporter."""
    cube = box_asset()
    (tmp_path / "meshes").mkdir(parents=True)
    cube.surface_mesh.export(tmp_path / "meshes" / "cube.obj")
    g = {k: np.array(v) for k, v in FIXTURES["cube_power"].items() if k != "object"}
    shift = np.r_[0.5, 0.0, 0.0, np.zeros(26)]
    poses = {k: np.stack([v] + [v + shift] * n_far) for k, v in g.items()}
    from ragrasp.hand.limits import joint_limits

    lo, hi = joint_limits()
    for k in ("pregrasp", "grasp"):
        poses[k][:, 7:] = np.clip(poses[k][:, 7:], lo, hi)
    rid = [f"cube/scale043/t1/a{i}" for i in range(1 + n_far)]
    write_shard(tmp_path / "ours", make_shard("cube", cube.scale, poses["pregrasp"], poses["grasp"], poses["squeeze"],
                                              1, source="synth", record_id=rid))  # fmt: skip
    export_dgb(tmp_path / "ours", tmp_path / "peer", obj_path="meshes/cube")
    objects = ObjectSetConfig(source="mesh_folder", mesh_dir=tmp_path / "meshes", scales=(cube.scale,))
    return DatasetConfig(source="import", format="dgb", path=tmp_path / "peer"), objects


def test_import_then_validate_leaves_a_stage0_like_store(tmp_path):
    ds, objects = cube_peer_source(tmp_path)
    root = tmp_path / "run" / "dataset"
    report = import_source(ds, objects, root)
    assert report.shards == ["cube/scale043"] and report.new == 3
    lookup = build_object_set(objects).get
    verdicts = validate_scene(lookup, "cube/scale043", root)
    assert (verdicts.n_grasps, verdicts.n_judged, verdicts.results) == (3, 3, None)
    build_manifest(root)
    shard = read_shard(root, "cube/scale043")
    # Stage 0's form: only validated grasps stored, every evaluator failure a rejected attempt
    assert shard.evaluated.all() and shard.success.all() and len(shard) == verdicts.n_success
    assert len(shard) + len(shard.rejected) == 3 and set(shard.rejected.stage) <= {"evaluator"}
    assert shard.record_id.tolist() == ["cube/scale043/t1/a0"][: len(shard)]
    row = read_manifest(root).to_pylist()[0]
    assert (row["type_id"], row["n_evaluated"], row["n_success"]) == (1, 3, len(shard))
    assert row["success_rate"] == pytest.approx(len(shard) / 3)  # failures are in the denominator

    # a re-run keeps the verdicts (the shard is not replaced) and judges nothing
    again = import_source(ds, objects, root)
    assert (again.new, again.present) == (0, 3)  # judged-and-failed records count as present too
    assert read_shard(root, "cube/scale043").evaluated.all()
    assert validate_scene(lookup, "cube/scale043", root).n_judged == 0


def test_a_changed_source_replaces_its_shard(tmp_path):
    ds, objects = cube_peer_source(tmp_path, n_far=1)
    root = tmp_path / "dataset"
    import_source(ds, objects, root)
    validate_scene(build_object_set(objects).get, "cube/scale043", root)
    first = sorted((tmp_path / "peer").rglob("*.npy"))[0]  # the source gains a grasp: '2.npy'
    rec = np.load(first, allow_pickle=True).item()
    rec["ragrasp_record_id"] = "new-grasp"
    np.save(first.parent / "2.npy", np.array(rec, dtype=object), allow_pickle=True)
    report = import_source(ds, objects, root)
    assert report.written == ["cube/scale043"] and report.new == 3
    back = read_shard(root, "cube/scale043")
    assert not back.evaluated.any() and "new-grasp" in back.record_id.tolist()


def test_unmatched_objects_name_ids_and_files_and_write_nothing(tmp_path):
    ds, _ = cube_peer_source(tmp_path)
    (tmp_path / "other").mkdir()
    box_asset().surface_mesh.export(tmp_path / "other" / "mug.obj")
    objects = ObjectSetConfig(source="mesh_folder", mesh_dir=tmp_path / "other", scales=(box_asset().scale,))
    with pytest.raises(ImportSourceError, match=r"1 object ids have no mesh in mesh_dir .*other: cube; expected "
                                                r"files cube\.\{obj\|stl"):  # fmt: skip
        import_source(ds, objects, tmp_path / "dataset")
    assert not (tmp_path / "dataset").exists()


def test_dexonomy_source_keeps_its_type_folders_and_matches_meshes(tmp_path):
    rng = np.random.default_rng(1)
    src = tmp_path / "succ_collect"
    dexonomy_file(src / "14_Tripod" / "mug_1" / "0.npy", rng, 3)
    dexonomy_file(src / "1_Large_Diameter" / "mug_1" / "0.npy", rng, 2)
    (tmp_path / "meshes").mkdir()
    box_asset().surface_mesh.export(tmp_path / "meshes" / "mug_1.obj")
    objects = ObjectSetConfig(source="mesh_folder", mesh_dir=tmp_path / "meshes", scales=(0.08,))
    with pytest.raises(ValueError, match="Dexonomy files carry their type"):
        DatasetConfig(source="import", format="dexonomy", path=src, type=5)
    report = import_source(DatasetConfig(source="import", format="dexonomy", path=src), objects, tmp_path / "dataset")
    shard = read_shard(tmp_path / "dataset", "mug_1/scale080")
    assert report.shards == ["mug_1/scale080"] and shard.type_id.tolist() == [1, 1, 14, 14, 14]


def test_unlabelled_dgb_grasps_get_the_declared_type(tmp_path):
    rng = np.random.default_rng(2)
    poses = random_poses(rng, 4)
    write_shard(tmp_path / "ours", make_shard("mug_1", 0.08, poses, poses, poses, 0, source="synth"))
    export_dgb(tmp_path / "ours", tmp_path / "peer")  # untyped: no tmpl_name in the files
    (tmp_path / "meshes").mkdir()
    box_asset().surface_mesh.export(tmp_path / "meshes" / "mug_1.obj")
    objects = ObjectSetConfig(source="mesh_folder", mesh_dir=tmp_path / "meshes", scales=(0.08,))
    import_source(DatasetConfig(source="import", format="dgb", path=tmp_path / "peer"), objects, tmp_path / "a")
    assert (read_shard(tmp_path / "a", "mug_1/scale080").type_id == 0).all()
    import_source(DatasetConfig(source="import", format="dgb", path=tmp_path / "peer", type=11), objects, tmp_path / "b")
    assert (read_shard(tmp_path / "b", "mug_1/scale080").type_id == 11).all()
    assert list_shards(tmp_path / "b") == ["mug_1/scale080"]
    assert split_scenes(tmp_path / "b", 0.0, 0)[0] == ["mug_1/scale080"]


def test_make_fixture_writes_meshes_and_dgb_files_a_tiny_import_profile_reads(tmp_path, capsys):
    from ragrasp.testing.make_fixture import main as make_fixture_main

    prof_yaml = tmp_path / "src.yaml"
    prof_yaml.write_text(f"name: fixture_src\nstorage_root: {tmp_path / 'storage'}\nobjects:\n  n_objects: 2\n"
                         "  kinds: [box, sphere]\n  scales: [0.06]\n")  # fmt: skip
    src = load_profile(prof_yaml)
    rng = np.random.default_rng(4)
    poses = random_poses(rng, 12)
    rid = [f"box_000/scale060/t2/a{i}" for i in range(12)]
    write_shard(src.dataset_root, make_shard("box_000", 0.06, poses, poses, poses, 2, source="synth", record_id=rid,
                                             source_success=1))  # fmt: skip
    out = tmp_path / "fixture"
    assert make_fixture_main(["--profile", str(prof_yaml), "--out", str(out)]) == 0
    assert sorted(p.name for p in (out / "meshes").iterdir()) == ["peer_box_000.obj", "peer_sphere_001.obj"]
    assert len(list((out / "dgb").rglob("*.npy"))) == 12
    assert make_fixture_main(["--profile", str(prof_yaml), "--out", str(out)]) == 0
    assert "fixture already made" in capsys.readouterr().out
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "mine.txt").write_text("x")
    assert make_fixture_main(["--profile", str(prof_yaml), "--out", str(tmp_path / "busy")]) == 2
    assert (tmp_path / "busy" / "mine.txt").read_text() == "x"

    imp = load_profile("tiny_import", {"objects": {"mesh_dir": str(out / "meshes"), "scales": [0.06]},
                                       "dataset": {"path": str(out / "dgb")}, "storage_root": str(tmp_path / "s2")})
    report = import_source(imp.dataset, imp.objects, imp.dataset_root)
    assert report.shards == ["peer_box_000/scale060"] and report.new == 12
    shard = read_shard(imp.dataset_root, "peer_box_000/scale060")
    assert shard.record_id.tolist() == rid and (shard.type_id == 2).all()
    np.testing.assert_allclose(shard.grasp, poses, atol=1e-12, rtol=0)


def test_bodex_source_gets_the_declared_type_and_its_scene_path_object(tmp_path):
    from tests.test_importers import dgb_poses, save, to_bodex

    rng = np.random.default_rng(9)
    robot = to_bodex(dgb_poses(rng, 12).reshape(4, 3, 29))[None]
    save(tmp_path / "src" / "mug_1" / "floating" / "scale008_grasp.npy",
         {"robot_pose": robot, "scene_path": "scene_cfg/mug_1/floating/scale008.npy", "obj_scale": [0.08]})  # fmt: skip
    (tmp_path / "meshes").mkdir()
    box_asset().surface_mesh.export(tmp_path / "meshes" / "mug_1.obj")
    objects = ObjectSetConfig(source="mesh_folder", mesh_dir=tmp_path / "meshes", scales=(0.08,))
    ds = DatasetConfig(source="import", format="bodex", path=tmp_path / "src", type=1)
    report = import_source(ds, objects, tmp_path / "dataset")
    shard = read_shard(tmp_path / "dataset", "mug_1/scale080")
    assert report.new == 4 and (shard.type_id == 1).all() and (shard.source == "import:bodex").all()
    assert shard.record_id.tolist() == [f"mug_1/floating/scale008_grasp.npy#{i}" for i in range(4)]
