"""DexGraspBench / Dexonomy / BODex import and DGB export: exact round trips, clear errors, no data loss.

Fixture files are built here from the key lists and shapes of eval_protocol.md section 3.
"""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ragrasp.dataset.exporters import dgb_scale_dir, export_dgb
from ragrasp.dataset.formats._common import object_id_from_path, scale_from_tag
from ragrasp.dataset.formats.bodex import read_bodex_file
from ragrasp.dataset.formats.dexonomy import read_dexonomy_file
from ragrasp.dataset.formats.dgb import read_dgb_file
from ragrasp.dataset.importers import import_bodex, import_dataset, import_dexonomy, import_dgb, revalidate
from ragrasp.dataset.manifest import read_manifest
from ragrasp.dataset.store import list_shards, read_shard
from ragrasp.errors import GraspRecordError, ImportSourceError
from ragrasp.hand.constants import DGB_JOINT_NAMES, JOINT_NAMES, PALM_OFFSET
from ragrasp.hand.constants import DGB_JOINT_SIGNS
from ragrasp.hand.limits import joint_limits
from ragrasp.hand.pose import from_dgb_pose, to_dgb_pose
from ragrasp.sim.evaluator import lookup_from
from ragrasp.sim.grasp_set import GraspSet
from tests.shapes import box_asset

FIXTURES = json.loads((Path(__file__).parent / "fixtures" / "ground_truth_grasps.json").read_text())
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


def save(path: Path, obj: dict) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.array(obj, dtype=object), allow_pickle=True)
    return path


def dgb_poses(rng, n):
    """Random DGB-layout 29-vectors (root, unit quaternion, joints inside our limits once converted)."""
    lo, hi = joint_limits()
    p = np.zeros((n, 29))
    p[:, :3] = rng.normal(scale=0.1, size=(n, 3))
    q = rng.normal(size=(n, 4))
    p[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    p[:, 7:] = np.asarray(DGB_JOINT_SIGNS) * (lo + rng.uniform(0.05, 0.95, size=(n, 22)) * (hi - lo))
    return p


def dgb_record(pre, grasp, squeeze, obj_path="assets/DGNObj/mug_1", scale=0.08, **extra):
    return {"obj_path": obj_path, "obj_scale": scale, "obj_pose": IDENTITY.copy(), "pregrasp_qpos": pre,
            "grasp_qpos": grasp, "squeeze_qpos": squeeze, **extra}  # fmt: skip


def dgb_folder(root: Path, n=4, seed=0, scale=0.08, obj="mug_1"):
    rng = np.random.default_rng(seed)
    pre, grasp, squeeze = dgb_poses(rng, n), dgb_poses(rng, n), dgb_poses(rng, n)
    files = []
    for i in range(n):
        rec = dgb_record(pre[i], grasp[i], squeeze[i], f"assets/DGNObj/{obj}", scale, succ_flag=bool(i % 2))
        files.append(save(root / "graspdata" / obj / dgb_scale_dir(scale) / f"{i}.npy", rec))
    return files, pre, grasp, squeeze


# --- DexGraspBench --------------------------------------------------------------------------


def test_dgb_import_export_round_trip_is_exact(tmp_path):
    files, pre, grasp, squeeze = dgb_folder(tmp_path / "src")
    report = import_dgb(tmp_path / "src", tmp_path / "store")
    assert (report.n_files, report.converted, report.rejected) == (4, 4, [])
    assert report.written == ["mug_1/scale080"] and list_shards(tmp_path / "store") == ["mug_1/scale080"]
    data = read_shard(tmp_path / "store", "mug_1/scale080")
    assert set(data.source) == {"import:dgb"} and (data.type_id == 0).all() and data.scale == 0.08
    np.testing.assert_array_equal(data.source_success, [0, 1, 0, 1])
    assert data.record_id.tolist() == [f"graspdata/mug_1/scale008_pose000/{i}.npy" for i in range(4)]
    np.testing.assert_allclose(data.grasp, from_dgb_pose(grasp), atol=1e-12, rtol=0)
    moved = np.linalg.norm(data.grasp[:, :3] - grasp[:, :3], axis=1)
    np.testing.assert_allclose(moved, PALM_OFFSET, atol=1e-12)  # the palm sits 0.034 m above DGB's root

    written = export_dgb(tmp_path / "store", tmp_path / "out")
    assert [p.relative_to(tmp_path / "out").as_posix() for p in written["mug_1/scale080"]] == [
        f"graspdata/mug_1/scale008_pose000/{i}.npy" for i in range(4)]  # fmt: skip
    for i, path in enumerate(written["mug_1/scale080"]):
        rec = np.load(path, allow_pickle=True).item()
        assert rec["obj_path"] == "assets/DGNObj/mug_1" and rec["obj_scale"] == 0.08
        np.testing.assert_array_equal(rec["obj_pose"], IDENTITY)
        for key, src in (("pregrasp_qpos", pre), ("grasp_qpos", grasp), ("squeeze_qpos", squeeze)):
            assert rec[key].shape == (29,)
            np.testing.assert_allclose(rec[key], src[i], atol=1e-12, rtol=0)
    again = import_dgb(tmp_path / "out", tmp_path / "store2")
    back = read_shard(tmp_path / "store2", "mug_1/scale080")
    np.testing.assert_allclose(back.squeeze, data.squeeze, atol=1e-12, rtol=0)
    assert again.converted == 4


def test_dgb_obj_pose_is_composed_out(tmp_path):
    rng = np.random.default_rng(3)
    ours_obj = from_dgb_pose(dgb_poses(rng, 1))[0]  # the hand in the object frame
    obj_pose = np.array([0.1, -0.2, 0.3, *Rotation.random(random_state=1).as_quat(scalar_first=True)])
    r_obj = Rotation.from_quat(obj_pose[3:], scalar_first=True)
    world = ours_obj.copy()
    world[:3] = r_obj.apply(ours_obj[:3]) + obj_pose[:3]
    world[3:7] = (r_obj * Rotation.from_quat(ours_obj[3:7], scalar_first=True)).as_quat(scalar_first=True)
    root = to_dgb_pose(world)
    rec = dgb_record(root, root, root)
    rec["obj_pose"] = obj_pose
    save(tmp_path / "src" / "0.npy", rec)
    import_dgb(tmp_path / "src", tmp_path / "store")
    got = read_shard(tmp_path / "store", "mug_1/scale080").grasp[0]
    np.testing.assert_allclose(got[:3], ours_obj[:3], atol=1e-12)
    assert abs(abs(np.dot(got[3:7], ours_obj[3:7])) - 1.0) < 1e-12
    np.testing.assert_array_equal(got[7:], ours_obj[7:])


def test_dgb_tmpl_name_and_22_joint_layout(tmp_path):
    rng = np.random.default_rng(4)
    p = dgb_poses(rng, 1)[0]
    rec = {"obj_path": "assets/DGNObj/mug_1/", "obj_scale": np.array([0.06, 0.06, 0.06]), "obj_pose": IDENTITY,
           "tmpl_name": "14_Tripod"}  # fmt: skip
    for stage in ("pregrasp", "grasp", "squeeze"):
        rec[f"{stage}_pose"], rec[f"{stage}_qpos"] = p[:7], p[7:]
    cf = read_dgb_file(save(tmp_path / "a.npy", rec))
    assert cf.type_id == 14 and cf.object_ids == ["mug_1"] and cf.scales.tolist() == [0.06]
    np.testing.assert_allclose(cf.grasp[0], from_dgb_pose(p), atol=1e-15)


def malformed(tmp_path: Path) -> dict[str, str]:
    """One bad file per failure mode -> (name, expected reason)."""
    rng = np.random.default_rng(5)
    good = dgb_record(*dgb_poses(rng, 3))
    d = tmp_path / "src" / "graspdata" / "mug_1" / "scale008_pose000"
    missing = dict(good)
    del missing["grasp_qpos"]
    save(d / "missing.npy", missing)
    save(d / "shape.npy", {**good, "squeeze_qpos": good["squeeze_qpos"][:28]})
    nan = {**good, "squeeze_qpos": good["squeeze_qpos"].copy()}
    nan["squeeze_qpos"][7 + 2] = np.nan
    save(d / "nan.npy", nan)
    save(d / "scale.npy", {**good, "obj_scale": -1.0})
    (d / "garbage.npy").write_bytes(b"not a numpy file")
    np.save(d / "array.npy", np.zeros(3))
    return {"missing.npy": "missing_key", "shape.npy": "bad_shape", "nan.npy": "non_finite",
            "scale.npy": "bad_value", "garbage.npy": "unreadable", "array.npy": "unreadable"}  # fmt: skip


def test_malformed_dgb_files_name_file_and_key(tmp_path):
    malformed(tmp_path)
    d = tmp_path / "src" / "graspdata" / "mug_1" / "scale008_pose000"
    cases = {"missing.npy": r"missing\.npy, key 'grasp_qpos': missing key",
             "shape.npy": r"shape\.npy, key 'squeeze_qpos': has shape \(28,\)",
             "nan.npy": r"nan\.npy, key 'squeeze_qpos': non-finite value in joint FFJ2",
             "scale.npy": r"scale\.npy, key 'obj_scale'", "garbage.npy": r"garbage\.npy: not a readable",
             "array.npy": r"array\.npy: expected a pickled dict"}  # fmt: skip
    for name, pattern in cases.items():
        with pytest.raises(GraspRecordError, match=pattern):
            read_dgb_file(d / name)


def test_bad_files_lose_no_other_data(tmp_path):
    expected = malformed(tmp_path)
    dgb_folder(tmp_path / "src", n=3)
    report = import_dgb(tmp_path / "src", tmp_path / "store")
    assert report.n_files == 3 + len(expected) and report.converted == 3
    assert {Path(r.file).name: r.reason for r in report.rejected} == expected
    assert report.reasons() == {"bad_shape": 1, "bad_value": 1, "missing_key": 1, "non_finite": 1, "unreadable": 2}
    assert "3 grasps read: 3 new, 0 already present, 6 rejected" in report.summary()
    assert len(read_shard(tmp_path / "store", "mug_1/scale080")) == 3
    with pytest.raises(GraspRecordError):
        import_dgb(tmp_path / "src", tmp_path / "strict", strict=True)


def test_joint_limits_reject_or_clip(tmp_path):
    files, *_ = dgb_folder(tmp_path / "src", n=3)
    rec = np.load(files[1], allow_pickle=True).item()
    rec["grasp_qpos"][7 + 3] = 1.9  # FFJ1 (DGB) = our FFJ0, upper limit 1.571
    rec["squeeze_qpos"][7 + 3] = 2.5  # squeeze targets are not checked
    save(files[1], rec)
    report = import_dgb(tmp_path / "src", tmp_path / "store")
    assert report.converted == 2 and [r.reason for r in report.rejected] == ["joint_limits"]
    assert "grasp joint FFJ0 = 1.9000 outside" in report.rejected[0].detail
    data = read_shard(tmp_path / "store", "mug_1/scale080")
    assert len(data) == 2 and data.rejected.reason.tolist() == ["joint_limits"]
    assert data.rejected.stage.tolist() == ["import"] and data.rejected.record_id[0].endswith("1.npy")
    assert read_manifest(tmp_path / "store").to_pylist()[0]["n_rejected"] == 1
    clipped = import_dgb(tmp_path / "src", tmp_path / "clipped", clip=True)
    assert clipped.converted == 3 and clipped.rejected == [] and clipped.clipped == 1
    data = read_shard(tmp_path / "clipped", "mug_1/scale080")
    assert data.grasp[1, 7 + 3] == pytest.approx(joint_limits()[1][3]) and data.squeeze[1, 7 + 3] == 2.5
    # the clipped grasp is no longer the pose the source judged: not yet validated; the others keep their flag
    assert data.source_success.tolist() == [0, -1, 0]


def test_import_is_idempotent(tmp_path):
    dgb_folder(tmp_path / "src", n=2)
    first = import_dgb(tmp_path / "src", tmp_path / "store")
    second = import_dataset("dgb", tmp_path / "src", tmp_path / "store")
    assert first.written == ["mug_1/scale080"] and second.written == [] and second.skipped == ["mug_1/scale080"]
    assert import_dgb(tmp_path / "src", tmp_path / "store", overwrite=True).written == ["mug_1/scale080"]
    with pytest.raises(GraspRecordError, match="unknown import format"):
        import_dataset("graspit", tmp_path / "src", tmp_path / "store")


# --- Dexonomy -------------------------------------------------------------------------------


def dexonomy_file(path, rng, n, *, keyframes=None, scene="mug_1", tag="scale008", scene_scale=1.0):
    pre = dgb_poses(rng, n * (keyframes or 1)).reshape(n, keyframes, 29) if keyframes else dgb_poses(rng, n)
    rec = {"grasp_qpos": dgb_poses(rng, n), "squeeze_qpos": dgb_poses(rng, n), "pregrasp_qpos": pre,
           "scene_scale": np.full(n, scene_scale), "scene_path": f"/data/scene_cfg/{scene}/floating/{tag}.npy"}  # fmt: skip
    save(path, rec)
    return rec


def test_dexonomy_batched_files(tmp_path):
    rng = np.random.default_rng(6)
    src = tmp_path / "succ_collect"
    a = dexonomy_file(src / "1_Large_Diameter" / "mug_1" / "0.npy", rng, 4, keyframes=3)
    b = dexonomy_file(src / "14_Tripod" / "mug_1" / "0.npy", rng, 3)
    c = dexonomy_file(src / "14_Tripod" / "mug_1" / "1.npy", rng, 2, scene_scale=1.5)
    report = import_dexonomy(src, tmp_path / "store")
    assert (report.converted, report.rejected) == (9, [])
    assert list_shards(tmp_path / "store") == ["mug_1/scale080", "mug_1/scale120"]
    data = read_shard(tmp_path / "store", "mug_1/scale080")
    # records follow the file paths in natural order: '1_Large_Diameter/...' before '14_Tripod/...'
    assert data.type_id.tolist() == [1] * 4 + [14] * 3 and (data.source_success == 1).all()
    np.testing.assert_allclose(data.grasp, from_dgb_pose(np.concatenate([a["grasp_qpos"], b["grasp_qpos"]])),
                               atol=1e-12, rtol=0)  # fmt: skip
    np.testing.assert_allclose(data.pregrasp[:4], from_dgb_pose(a["pregrasp_qpos"][:, -1]), atol=1e-12, rtol=0)
    np.testing.assert_allclose(data.squeeze[4:], from_dgb_pose(b["squeeze_qpos"]), atol=1e-12, rtol=0)
    assert data.record_id[0] == "1_Large_Diameter/mug_1/0.npy#0"
    big = read_shard(tmp_path / "store", "mug_1/scale120")
    assert big.scale == pytest.approx(0.12) and len(big) == 2
    np.testing.assert_allclose(big.grasp, from_dgb_pose(c["grasp_qpos"]), atol=1e-12, rtol=0)
    counts = {r["type_id"]: r["n_grasps"] for r in read_manifest(tmp_path / "store").to_pylist()}
    assert counts == {1: 4, 14: 5}


def test_dexonomy_bad_records_and_files(tmp_path):
    rng = np.random.default_rng(7)
    src = tmp_path / "succ_collect"
    rec = dexonomy_file(src / "3_Medium_Wrap" / "mug_1" / "0.npy", rng, 5)
    rec["grasp_qpos"][2, 7 + 5] = np.nan
    save(src / "3_Medium_Wrap" / "mug_1" / "0.npy", rec)
    dexonomy_file(src / "mug_1" / "untyped.npy", rng, 2)  # no '<id>_<Type>' folder
    bad = dict(rec)
    del bad["scene_scale"]
    save(src / "3_Medium_Wrap" / "mug_1" / "noscale.npy", bad)  # neither scene_scale nor obj_scale
    save(src / "3_Medium_Wrap" / "mug_1" / "shape.npy", {**rec, "squeeze_qpos": rec["squeeze_qpos"][:4]})
    report = import_dexonomy(src, tmp_path / "store")
    assert report.converted == 4
    reasons = sorted((Path(r.file).name, r.reason, r.key, r.index) for r in report.rejected)
    assert reasons == [("0.npy", "non_finite", "grasp_qpos", 2), ("noscale.npy", "missing_key", "obj_scale", None),
                       ("shape.npy", "bad_shape", "squeeze_qpos", None),
                       ("untyped.npy", "type_unknown", "folder", None)]  # fmt: skip
    nan = next(r for r in report.rejected if r.reason == "non_finite")
    assert "0.npy, key 'grasp_qpos', record 2: non-finite value in joint MFJ3" in nan.detail
    data = read_shard(tmp_path / "store", "mug_1/scale080")
    assert data.record_id.tolist() == [f"3_Medium_Wrap/mug_1/0.npy#{i}" for i in (0, 1, 3, 4)]
    with pytest.raises(GraspRecordError, match=r"shape\.npy, key 'squeeze_qpos': has shape \(4, 29\)"):
        read_dexonomy_file(src / "3_Medium_Wrap" / "mug_1" / "shape.npy", type_id=3)
    assert read_dexonomy_file(src / "mug_1" / "untyped.npy", type_id=5).type_id == 5


def test_single_dx_record_uses_nearest_keyframe(tmp_path):
    rng = np.random.default_rng(8)
    pre = dgb_poses(rng, 4)
    rec = {"grasp_qpos": dgb_poses(rng, 1), "squeeze_qpos": dgb_poses(rng, 1), "pregrasp_qpos": pre,
           "obj_scale": np.array([0.1, 0.1, 0.1]), "scene_path": "scene_cfg/bowl_2/floating/scale010"}  # fmt: skip
    cf = read_dexonomy_file(save(tmp_path / "13_Precision_Sphere" / "bowl_2" / "0_0_grasp.npy", rec),
                            rel="13_Precision_Sphere/bowl_2/0_0_grasp.npy")  # fmt: skip
    assert cf.type_id == 13 and cf.object_ids == ["bowl_2"] and cf.scales.tolist() == [0.1]
    np.testing.assert_allclose(cf.pregrasp[0], from_dgb_pose(pre[-1]), atol=1e-15)


# --- BODex ----------------------------------------------------------------------------------


def to_bodex(dgb: np.ndarray) -> np.ndarray:
    """DGB-layout poses (..., 29) -> raw BODex: URDF root (t + R [0,0,0.034]) and thumb-first joints."""
    out = np.array(dgb, dtype=float)
    flat = out.reshape(-1, 29)
    flat[:, :3] += Rotation.from_quat(flat[:, 3:7], scalar_first=True).apply([0, 0, PALM_OFFSET])
    return np.concatenate([out[..., :7], out[..., 7 + 17:], out[..., 7:7 + 17]], axis=-1)


def test_bodex_raw_round_trip(tmp_path):
    rng = np.random.default_rng(9)
    n = 5
    dgb = dgb_poses(rng, n * 3).reshape(n, 3, 29)  # [pregrasp, grasp, squeeze] per grasp
    robot = to_bodex(dgb)[None]
    path = tmp_path / "src" / "mug_1" / "floating" / "scale008_grasp.npy"
    save(path, {"robot_pose": robot, "scene_path": "scene_cfg/mug_1/floating/scale008.npy", "obj_scale": [0.08],
                "world_cfg": {}, "contact_point": np.zeros((1, n, 5, 3)), "grasp_error": np.zeros((1, n))})  # fmt: skip
    report = import_bodex(tmp_path / "src", tmp_path / "store")
    assert (report.converted, report.rejected) == (n, [])
    data = read_shard(tmp_path / "store", "mug_1/scale080")
    assert (data.type_id == 0).all() and (data.source_success == -1).all()
    for k, key in enumerate(("pregrasp", "grasp", "squeeze")):
        np.testing.assert_allclose(getattr(data, key), from_dgb_pose(dgb[:, k]), atol=1e-12, rtol=0)
        np.testing.assert_allclose(getattr(data, key)[:, :3], robot[0, :, k, :3], atol=1e-12)  # URDF root = palm
    out = export_dgb(tmp_path / "store", tmp_path / "out")["mug_1/scale080"]
    rec = np.load(out[2], allow_pickle=True).item()
    np.testing.assert_allclose(rec["grasp_qpos"], dgb[2, 1], atol=1e-12, rtol=0)  # = DGB's convert_format


def test_bodex_joint_names_and_errors(tmp_path):
    rng = np.random.default_rng(10)
    dgb = dgb_poses(rng, 2 * 3).reshape(2, 3, 29)
    names = [f"rh_{n}" for n in DGB_JOINT_NAMES]  # a file that stores MJCF order and says so
    root = dgb.copy()
    root[..., :3] += Rotation.from_quat(root[..., 3:7].reshape(-1, 4), scalar_first=True).apply(
        [0, 0, PALM_OFFSET]).reshape(2, 3, 3)  # fmt: skip
    ok = save(tmp_path / "src" / "bowl_3" / "x_grasp.npy", {"robot_pose": root[None], "joint_names": names,
                                                            "obj_scale": np.array([[0.1, 0.1, 0.1]])})  # fmt: skip
    cf = read_bodex_file(ok)
    assert cf.object_ids == ["bowl_3"] * 2 and cf.scales.tolist() == [0.1, 0.1]
    np.testing.assert_allclose(cf.squeeze, from_dgb_pose(dgb[:, 2]), atol=1e-12, rtol=0)
    robot = to_bodex(dgb)[None]
    robot[0, 1, 0, 8] = np.inf
    save(tmp_path / "src" / "bowl_3" / "y_grasp.npy", {"robot_pose": robot, "obj_scale": [0.1]})
    save(tmp_path / "src" / "bowl_3" / "z_grasp.npy", {"robot_pose": robot[0], "obj_scale": [0.1]})
    save(tmp_path / "src" / "bowl_3" / "w_grasp.npy", {"robot_pose": robot, "scene_path": "bowl_3/floating"})
    report = import_bodex(tmp_path / "src", tmp_path / "store")
    assert report.converted == 2 + 1
    got = sorted((Path(r.file).name, r.reason, r.key, r.index) for r in report.rejected)
    assert got == [("w_grasp.npy", "scale_unknown", "obj_scale", None),
                   ("y_grasp.npy", "non_finite", "robot_pose", 1),
                   ("z_grasp.npy", "bad_shape", "robot_pose", None)]  # fmt: skip
    assert "joint THJ4" in next(r.detail for r in report.rejected if r.reason == "non_finite")
    with pytest.raises(GraspRecordError, match=r"z_grasp\.npy, key 'robot_pose': has shape \(2, 3, 29\)"):
        read_bodex_file(tmp_path / "src" / "bowl_3" / "z_grasp.npy")


# --- names, re-validation -------------------------------------------------------------------


def test_object_ids_and_scale_tags():
    assert object_id_from_path("assets/DGNObj/core-mug-8f55") == "core-mug-8f55"
    assert object_id_from_path("assets/DGNObj/core-mug-8f55/") == "core-mug-8f55"
    assert object_id_from_path("/x/scene_cfg/sem-Cup 3/floating/scale006.npy") == "sem-Cup_3"
    assert object_id_from_path("C:\\data\\.hidden\\tabletop\\scale010") == "_hidden"
    assert scale_from_tag("/a/b/scale006.npy") == 0.06 and scale_from_tag("scale012_pose000") == 0.12
    assert scale_from_tag("mug.npy") is None
    assert dgb_scale_dir(0.06) == "scale006_pose000" and dgb_scale_dir(0.085) == "scale8p5_pose000"


def test_revalidate_agreement_with_source_flags(tmp_path, capsys):
    cube = box_asset()
    g = {k: np.array(v) for k, v in FIXTURES["cube_power"].items() if k != "object"}
    far = {k: v + np.r_[0.5, 0.0, 0.0, np.zeros(26)] for k, v in g.items()}  # hand 0.5 m away: fails
    for i, (poses, flag) in enumerate(((g, True), (far, False))):
        rec = {f"{k}_qpos": to_dgb_pose(v) for k, v in poses.items()}
        save(tmp_path / "src" / f"{i}.npy", {**rec, "obj_path": "objects/cube", "obj_scale": cube.scale,
                                             "obj_pose": IDENTITY, "succ_flag": flag})  # fmt: skip
    with pytest.raises(ImportSourceError, match="none of the 2 dgb files gave a usable grasp.*joint_limits"):
        import_dgb(tmp_path / "src", tmp_path / "strict")  # FFJ0 1.68 > 1.571 in both: nothing usable
    assert not (tmp_path / "strict").exists()
    report = import_dgb(tmp_path / "src", tmp_path / "store", clip=True)
    assert report.converted == 2 and report.shards == ["cube/scale043"] and report.clipped == 2
    assert "2 clipped onto the joint limits (not yet validated)" in report.summary()
    assert read_shard(tmp_path / "store", "cube/scale043").source_success.tolist() == [-1, -1]
    result = revalidate(report, lookup_from([cube]), n=2, seed=0)
    assert (result.n_sampled, result.n_success, result.n_flagged) == (2, 1, 0) and np.isnan(result.agreement)
    assert "no source success flags to compare" in capsys.readouterr().out
    flagged = revalidate(read_shard(tmp_path / "store", "cube/scale043").to_grasp_set(), lookup_from([cube]), n=2,
                         source_success=np.array([1, 0]), verbose=False)  # fmt: skip
    assert (flagged.n_flagged, flagged.agreement) == (2, 1.0)
    gs = GraspSet(["cube"], [cube.scale], far["pregrasp"][None], far["grasp"][None], far["squeeze"][None])
    single = revalidate(gs, lookup_from([cube]), n=5, source_success=np.array([1]), verbose=False)
    assert (single.n_sampled, single.n_success, single.agreement) == (1, 0, 0.0)
    assert single.results.column("fail_stage").to_pylist() == ["force:-x"]


# --- peer data with Menagerie joint ranges, our own data round trip, bad sources -----------------


def bodex_like_folder(root: Path, n=200, n_out=4, seed=7):
    """DGB-layout files like BODex-made Shadow grasps: DGB J3 (our J2) and THJ1 (our THJ0) slightly
    below 0 (inside Menagerie's -0.262, below gymnasium's 0), plus `n_out` genuinely out of range."""
    from ragrasp.hand.constants import MENAGERIE_RANGES

    rng = np.random.default_rng(seed)
    lo, hi = np.array(MENAGERIE_RANGES).T
    poses = dgb_poses(rng, n)
    poses[:, 7:] = lo + rng.uniform(0.05, 0.95, size=(n, 22)) * (hi - lo)
    for name in ("FFJ3", "MFJ3", "RFJ3", "LFJ3", "THJ1"):
        poses[:, 7 + DGB_JOINT_NAMES.index(name)] = rng.uniform(-0.083, 0.0, size=n)
    poses[:n_out, 7 + DGB_JOINT_NAMES.index("THJ1")] = -0.40  # past -0.262 too
    for i in range(n):
        save(root / "graspdata" / "mug_1" / "scale008_pose000" / f"{i}.npy",
             dgb_record(poses[i], poses[i], poses[i], succ_flag=True))  # fmt: skip
    return poses


def test_bodex_like_grasps_with_negative_j3_and_thj1_import_without_clip(tmp_path):
    bodex_like_folder(tmp_path / "src")
    report = import_dgb(tmp_path / "src", tmp_path / "store")
    assert report.converted / report.n_files >= 0.95 and report.converted == 196
    assert [r.reason for r in report.rejected] == ["joint_limits"] * 4
    assert all("THJ0" in r.detail for r in report.rejected)  # DGB THJ1 = our THJ0 (flipped axis)
    data = read_shard(tmp_path / "store", "mug_1/scale080")
    assert (data.source_success == 1).all()  # accepted unchanged, verdict kept


def test_our_stage0_data_round_trips_through_dgb_layout(tmp_path):
    """Synthesized grasps (and older ones left up to 0.01 rad past the limits) export -> import exactly."""
    from ragrasp.dataset.shard import ShardData
    from ragrasp.dataset.store import write_shard
    from ragrasp.synthesis.shard import result_to_shard
    from ragrasp.synthesis.synthesizer import synthesize_scene
    from tests.shapes import cylinder_asset

    cyl = cylinder_asset()
    res = synthesize_scene(cyl, types=(1,), n_inits=4, seed=0)
    assert len(res) >= 2
    shard = result_to_shard(res, cyl)
    lo, hi = joint_limits()
    assert np.all(shard.grasp[:, 7:] >= lo) and np.all(shard.grasp[:, 7:] <= hi)  # clipped at the source
    old = ShardData(**{**shard.__dict__, "object_id": "oldcyl"})
    old.grasp = shard.grasp.copy()
    old.grasp[:, 7 + JOINT_NAMES.index("LFJ4")] = -0.0081  # what main's synthesizer could leave behind
    for data in (shard, old):
        write_shard(tmp_path / "a", data)
    export_dgb(tmp_path / "a", tmp_path / "dgb")
    report = import_dgb(tmp_path / "dgb", tmp_path / "b")
    assert report.rejected == [] and report.converted == 2 * len(res)
    for data in (shard, old):
        back = read_shard(tmp_path / "b", data.scene_id)
        for key in ("pregrasp", "grasp", "squeeze"):
            np.testing.assert_allclose(getattr(back, key), getattr(data, key), atol=1e-12, rtol=0)
        np.testing.assert_array_equal(back.type_id, data.type_id)
        assert (back.source_success == 1).all()  # our evaluator's verdicts travel as succ_flag


def test_bad_import_sources_give_clear_errors_and_write_nothing(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ImportSourceError, match=r"empty: no \*\.npy files to import as dgb"):
        import_dgb(tmp_path / "empty", tmp_path / "store")
    with pytest.raises(ImportSourceError, match="does not exist"):
        import_dgb(tmp_path / "missing", tmp_path / "store")
    for name in ("a.npy", "b.npy"):
        (tmp_path / "junk" / name).parent.mkdir(exist_ok=True)
        (tmp_path / "junk" / name).write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(ImportSourceError, match=r"none of the 2 dgb files.*corrupt files: .*a\.npy, .*b\.npy"):
        import_dgb(tmp_path / "junk", tmp_path / "store")
    assert not (tmp_path / "store").exists()


def test_import_summary_names_the_corrupt_files(tmp_path):
    dgb_folder(tmp_path / "src", n=2)
    bad = tmp_path / "src" / "graspdata" / "mug_1" / "scale008_pose000" / "broken.npy"
    bad.write_bytes(b"not numpy")
    save(bad.with_name("nokey.npy"), {"obj_path": "x"})
    report = import_dgb(tmp_path / "src", tmp_path / "store")
    assert report.converted == 2 and report.corrupt_files() == [str(bad), str(bad.with_name("nokey.npy"))]
    assert f"corrupt files (2): {bad}, {bad.with_name('nokey.npy')}" in report.summary()


def test_export_of_a_missing_or_empty_root_is_an_error(tmp_path):
    from ragrasp.errors import StoreError

    with pytest.raises(StoreError, match="does not exist"):
        export_dgb(tmp_path / "nope", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(StoreError, match="no complete grasp shard"):
        export_dgb(tmp_path / "empty", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_format_table_lists_one_reader_per_format():
    from ragrasp.dataset.formats import FORMATS, format_for

    assert set(FORMATS) == {"dgb", "dexonomy", "bodex"} and FORMATS["bodex"].pattern == "*_grasp.npy"
    with pytest.raises(GraspRecordError, match="unknown import format 'obj'.*'dgb', 'dexonomy', 'bodex'"):
        format_for("obj")
