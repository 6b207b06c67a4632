"""The grasp dataset store: exact round trips, atomic + idempotent writes, manifest, torch Dataset."""

import json
import re
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
import zarr

from ragrasp.atomic import tmp_sibling
from ragrasp.dataset import manifest as manifest_mod
from ragrasp.dataset import store, zarr_io
from ragrasp.dataset.schema import SCHEMA_VERSION, TYPE_NAMES, parse_type, type_folder, type_name
from ragrasp.dataset.shard import ShardData, make_shard, with_evaluation
from ragrasp.dataset.store import is_complete, list_shards, read_shard, shard_dir, write_shard
from ragrasp.dataset.torch_dataset import GraspDataset
from ragrasp.errors import GraspRecordError, StoreError

README = Path(__file__).resolve().parents[1] / "storage" / "README.md"


def random_poses(rng, n):
    p = np.zeros((n, 29))
    p[:, :3] = rng.normal(scale=0.1, size=(n, 3))
    q = rng.normal(size=(n, 4))
    p[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    p[:, 7:] = rng.uniform(0.0, 0.3, size=(n, 22))
    return p


def shard(object_id="box_000", scale=0.08, n=6, seed=0, types=(1, 1, 2, 14, 14, 14), **kw):
    rng = np.random.default_rng(seed)
    return make_shard(object_id, scale, random_poses(rng, n), random_poses(rng, n), random_poses(rng, n),
                      np.array(types[:n]), source=kw.pop("source", "synth"), **kw)  # fmt: skip


def fake_evaluation(data: ShardData, success) -> pa.Table:
    n = len(data)
    rng = np.random.default_rng(1)
    return pa.table({
        "record_id": data.record_id, "success": np.asarray(success, bool),
        "fail_stage": ["" if s else "force:-x" for s in success],
        **{k: rng.uniform(size=n) for k in ("delta_pos", "delta_angle", "pd", "spd", "contact_dist", "cdc")},
        "contact_num": pa.array(rng.integers(0, 10, n), pa.int32()),
    }).replace_schema_metadata({"protocol_hash": "abc123"})  # fmt: skip


def test_type_table_has_dexonomy_numbering():
    assert len(TYPE_NAMES) == 33 and TYPE_NAMES[1] == "Large_Diameter" and TYPE_NAMES[33] == "Inferior_Pincer"
    assert TYPE_NAMES[14] == "Tripod" and TYPE_NAMES[24] == "Tip_Pinch" and TYPE_NAMES[18] == "Extensior_Type"
    assert parse_type("1_Large_Diameter") == 1 and parse_type("tripod") == 14 and parse_type("24") == 24
    assert parse_type("99_Foo") is None and parse_type("mug") is None
    assert type_folder(16) == "16_Lateral" and type_name(0) == "untyped"


def test_round_trip_is_exact(tmp_path):
    data = shard(rejected=[{"record_id": "a7", "stage": "fit", "reason": "no_contact", "type_id": 2}],
                 source_success=np.array([1, 0, -1, 1, 1, 0]), attrs={"seed": 3})  # fmt: skip
    data = with_evaluation(data, fake_evaluation(data, [True, False, True, True, False, True]))
    assert write_shard(tmp_path, data) is True
    path = shard_dir(tmp_path, "box_000/scale080")
    assert path == tmp_path / "shards" / "box_000" / "scale080.zarr" and path.is_dir()
    back = read_shard(tmp_path, "box_000/scale080")
    for key in ("pregrasp", "grasp", "squeeze"):
        assert getattr(back, key).dtype == np.float64
        np.testing.assert_array_equal(getattr(back, key), getattr(data, key))
    for key in ("type_id", "record_id", "source", "evaluated", "success", "source_success", "fail_stage"):
        np.testing.assert_array_equal(getattr(back, key), getattr(data, key))
    for key, arr in data.metrics.items():
        np.testing.assert_array_equal(back.metrics[key], arr)
    assert back.type_id.dtype == np.int16 and back.metrics["contact_num"].dtype == np.int32
    assert back.rejected.record_id.tolist() == ["a7"] and back.rejected.reason.tolist() == ["no_contact"]
    assert back.attrs == {"seed": 3, "protocol_hash": "abc123"}
    assert (back.object_id, back.scale, back.scene_id) == ("box_000", 0.08, "box_000/scale080")
    np.testing.assert_array_equal(back.valid_mask(), [True, False, True, True, False, True])
    assert len(back.to_grasp_set()) == 6


def test_unevaluated_defaults_and_empty_shard(tmp_path):
    data = shard(n=2, types=(0, 3), source="import:dgb", source_success=np.array([1, -1]))
    assert not data.evaluated.any() and np.isnan(data.metrics["pd"]).all() and (data.metrics["contact_num"] == -1).all()
    np.testing.assert_array_equal(data.valid_mask(), [True, False])
    empty = make_shard("box_001", 0.06, np.zeros((0, 29)), np.zeros((0, 29)), np.zeros((0, 29)), 0, source="synth",
                       rejected=[{"record_id": "0", "stage": "eval", "reason": "force:-x", "type_id": 11}])  # fmt: skip
    write_shard(tmp_path, empty)
    back = read_shard(tmp_path, "box_001/scale060")
    assert len(back) == 0 and back.grasp.shape == (0, 29) and len(back.rejected) == 1


def test_invalid_records_are_refused():
    with pytest.raises(GraspRecordError, match="type id 40"):
        shard(types=(40, 1, 1, 1, 1, 1))
    with pytest.raises(GraspRecordError, match="unknown source"):
        shard(source="somewhere")
    rng = np.random.default_rng(0)
    bad = random_poses(rng, 3)
    bad[1, 9] = np.nan
    with pytest.raises(GraspRecordError, match="'grasp'.*record 1.*non-finite"):
        make_shard("o", 0.08, random_poses(rng, 3), bad, random_poses(rng, 3), 1, source="synth")
    with pytest.raises(GraspRecordError, match="'squeeze' has shape"):
        make_shard("o", 0.08, random_poses(rng, 3), random_poses(rng, 3), random_poses(rng, 2), 1, source="synth")
    with pytest.raises(GraspRecordError, match="object id"):
        shard(object_id="../evil")
    with pytest.raises(StoreError, match="invalid scene id"):
        shard_dir("/tmp", "a/b/c")


def test_write_is_idempotent_unless_overwrite(tmp_path):
    assert write_shard(tmp_path, shard(seed=0))
    marker = shard_dir(tmp_path, "box_000/scale080") / "zarr.json"
    before = marker.read_bytes()
    assert write_shard(tmp_path, shard(seed=1)) is False  # complete shard: nothing changes
    assert marker.read_bytes() == before
    np.testing.assert_array_equal(read_shard(tmp_path, "box_000/scale080").grasp, shard(seed=0).grasp)
    assert write_shard(tmp_path, shard(seed=1), overwrite=True) is True
    np.testing.assert_array_equal(read_shard(tmp_path, "box_000/scale080").grasp, shard(seed=1).grasp)
    assert [p.name for p in shard_dir(tmp_path, "box_000/scale080").parent.iterdir()] == ["scale080.zarr"]


def test_crash_mid_write_leaves_nothing_valid(tmp_path, monkeypatch):
    calls = {"n": 0}
    real_put = zarr_io._put

    def crashing_put(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 5:
            raise RuntimeError("simulated crash")
        return real_put(*args, **kwargs)

    monkeypatch.setattr(zarr_io, "_put", crashing_put)
    with pytest.raises(RuntimeError, match="simulated crash"):
        write_shard(tmp_path, shard())
    assert list_shards(tmp_path, include_incomplete=True) == [] and not is_complete(tmp_path, "box_000/scale080")
    with pytest.raises(StoreError, match=re.escape(str(shard_dir(tmp_path, "box_000/scale080")))):
        read_shard(tmp_path, "box_000/scale080")
    monkeypatch.setattr(zarr_io, "_put", real_put)
    assert write_shard(tmp_path, shard()) and is_complete(tmp_path, "box_000/scale080")


def test_killed_writer_leftover_temp_dir_is_never_valid(tmp_path):
    final = shard_dir(tmp_path, "box_000/scale080")
    final.parent.mkdir(parents=True)
    tmp = tmp_sibling(final, "tmp")
    zarr_io.write_group(tmp, shard())  # a fully written group that was never renamed (kill -9)
    assert list_shards(tmp_path, include_incomplete=True) == []
    with pytest.raises(StoreError, match="no grasp shard"):
        read_shard(tmp_path, "box_000/scale080")
    with pytest.raises(StoreError, match="temporary directory"):
        store.read_shard_dir(tmp)
    assert write_shard(tmp_path, shard()) and list_shards(tmp_path) == ["box_000/scale080"]


def _set_attr(path, **attrs):
    group = zarr.open_group(store=str(path), mode="r+", zarr_format=3)
    group.attrs.update(attrs)


def test_half_written_shard_is_refused_then_replaced(tmp_path):
    write_shard(tmp_path, shard(seed=0))
    path = shard_dir(tmp_path, "box_000/scale080")
    _set_attr(path, complete=False)
    with pytest.raises(StoreError, match=f"{re.escape(str(path))}.*incomplete"):
        read_shard(tmp_path, "box_000/scale080")
    assert list_shards(tmp_path) == [] and list_shards(tmp_path, include_incomplete=True) == ["box_000/scale080"]
    assert write_shard(tmp_path, shard(seed=1)) is True  # replaced without overwrite
    np.testing.assert_array_equal(read_shard(tmp_path, "box_000/scale080").grasp, shard(seed=1).grasp)


def test_unknown_schema_version_and_missing_array(tmp_path):
    write_shard(tmp_path, shard())
    path = shard_dir(tmp_path, "box_000/scale080")
    _set_attr(path, schema_version=99)
    with pytest.raises(StoreError, match=f"schema_version=99.*reads schema_version={SCHEMA_VERSION} only"):
        read_shard(tmp_path, "box_000/scale080")
    _set_attr(path, schema_version=SCHEMA_VERSION)
    import shutil

    shutil.rmtree(path / "success")
    with pytest.raises(StoreError, match="lacks array 'success'"):
        read_shard(tmp_path, "box_000/scale080")


def build_dataset(root):
    a = shard("box_000", 0.08, types=(1, 1, 2, 14, 14, 14),
              rejected=[{"record_id": "r1", "stage": "fit", "reason": "x", "type_id": 2}] * 3)  # fmt: skip
    write_shard(root, with_evaluation(a, fake_evaluation(a, [True, False, True, True, True, False])))
    b = shard("box_000", 0.06, n=2, types=(1, 2))
    write_shard(root, with_evaluation(b, fake_evaluation(b, [True, True])))
    c = shard("cyl_001", 0.10, n=3, types=(0, 0, 0), source="import:bodex", source_success=-1)
    write_shard(root, c)


def test_manifest_counts_per_object_and_type(tmp_path):
    build_dataset(tmp_path)
    write_shard(tmp_path, shard("half_002"))
    _set_attr(shard_dir(tmp_path, "half_002/scale080"), complete=False)
    out = manifest_mod.build_manifest(tmp_path)
    assert out.skipped == ("half_002/scale080",)
    objects = pq.read_table(tmp_path / "manifest.parquet")  # pyarrow alone
    rows = {(r["object_id"], r["type_id"]): r for r in objects.to_pylist()}
    assert set(rows) == {("box_000", 1), ("box_000", 2), ("box_000", 14), ("cyl_001", 0)}
    r1 = rows[("box_000", 1)]
    assert (r1["n_scenes"], r1["n_grasps"], r1["n_evaluated"], r1["n_success"]) == (2, 3, 3, 2)
    assert r1["success_rate"] == pytest.approx(2 / 3) and r1["type_name"] == "Large_Diameter"
    r2 = rows[("box_000", 2)]
    assert (r2["n_grasps"], r2["n_success"], r2["n_rejected"]) == (2, 2, 3) and r2["yield_rate"] == pytest.approx(2 / 5)
    r14 = rows[("box_000", 14)]
    assert (r14["n_grasps"], r14["n_success"], r14["n_scenes"]) == (3, 2, 1)
    r0 = rows[("cyl_001", 0)]
    assert r0["n_evaluated"] == 0 and np.isnan(r0["success_rate"]) and r0["type_name"] == "untyped"
    scenes = pq.read_table(tmp_path / "manifest_scenes.parquet").to_pylist()
    assert {r["scene_id"] for r in scenes} == {"box_000/scale080", "box_000/scale060", "cyl_001/scale100"}
    assert all((tmp_path / r["shard"]).is_dir() for r in scenes)
    meta = objects.schema.metadata
    assert meta[b"schema_version"] == str(SCHEMA_VERSION).encode() and json.loads(meta[b"skipped"]) == ["half_002/scale080"]
    assert manifest_mod.type_success_rates(manifest_mod.read_manifest(tmp_path), "box_000")[1] == pytest.approx(2 / 3)


def test_readme_example_runs_without_ragrasp_api(tmp_path):
    build_dataset(tmp_path)
    manifest_mod.build_manifest(tmp_path)
    code = re.search(r"## Reading without ragrasp\s+```python\n(.*?)```", README.read_text(), re.S).group(1)
    assert len(code.strip().splitlines()) == 5
    # the example's paths are a tiny run's: replaced by this test's store (a stale path would read the real run)
    assert "storage/runs/tiny/dataset/shards/box_000/scale080.zarr" in code and "storage/runs/tiny/dataset/manifest.parquet" in code
    code = code.replace("storage/runs/tiny/dataset/shards/box_000/scale080.zarr", str(shard_dir(tmp_path, "box_000/scale080")))
    code = code.replace("storage/runs/tiny/dataset/manifest.parquet", str(tmp_path / "manifest.parquet"))
    scope: dict = {}
    exec(compile(code, "README", "exec"), scope)
    assert scope["grasps"].shape == (6, 29) and scope["types"].tolist() == [1, 1, 2, 14, 14, 14]
    assert len(scope["manifest"]) == 4


def fake_views(n_views=4, n_points=4096):
    calls = []

    def views_for(scene_id):
        calls.append(scene_id)
        rng = np.random.default_rng(abs(hash(scene_id)) % 2**32)
        return rng.normal(size=(n_views, n_points, 3)).astype(np.float32)

    return views_for, calls


def test_torch_dataset_samples_are_seeded(tmp_path):
    build_dataset(tmp_path)
    views_for, calls = fake_views()
    ds = GraspDataset(tmp_path, views_for, seed=7)
    assert len(ds) == 4 + 2  # valid = evaluated successes; the unevaluated, unflagged BODex shard is left out
    points, grasp, tid = ds[0]
    assert points.shape == (1024, 3) and points.dtype == torch.float32
    assert grasp.shape == (29,) and grasp.dtype == torch.float32 and tid.dtype == torch.int64
    views = views_for(ds.scene_ids[ds.scene_of[0]])
    assert any(np.isin(points.numpy(), v).all() for v in views)  # resampled from one view
    again = GraspDataset(tmp_path, views_for, seed=7)
    for i in range(len(ds)):
        a, b = ds[i], again[i]
        assert all(torch.equal(x, y) for x, y in zip(a, b))
    ds.set_epoch(1)
    assert not torch.equal(ds[0][0], again[0][0])
    assert not torch.equal(GraspDataset(tmp_path, views_for, seed=8)[0][0], again[0][0])
    stored = read_shard(tmp_path, "box_000/scale060")
    np.testing.assert_allclose(ds[0][1].numpy(), stored.grasp[0].astype(np.float32))
    assert sorted(int(ds[i][2]) for i in range(len(ds))) == sorted([1, 2, 1, 2, 14, 14])
    loader = torch.utils.data.DataLoader(ds, batch_size=3)
    pts, grasps, types = next(iter(loader))
    assert pts.shape == (3, 1024, 3) and grasps.shape == (3, 29) and types.shape == (3,)


def test_torch_dataset_filters(tmp_path):
    build_dataset(tmp_path)
    views_for, _ = fake_views(n_views=2, n_points=100)
    assert len(GraspDataset(tmp_path, views_for, types=[14])) == 2
    assert len(GraspDataset(tmp_path, views_for, only_valid=False)) == 6 + 2 + 3
    assert len(GraspDataset(tmp_path, views_for, scene_ids=["cyl_001/scale100"], only_valid=False)) == 3
    bad = GraspDataset(tmp_path, lambda sid: np.zeros((0, 10, 3)))
    with pytest.raises(StoreError, match="expected \\(V, N, 3\\)"):
        bad[0]


def test_valid_grasps_fingerprint_equals_the_datasets_without_building_one(tmp_path):
    from ragrasp.dataset.fingerprint import valid_grasps_fingerprint
    from ragrasp.models.data import TrajectoryDataset
    from ragrasp.testing.fixtures import synthetic_fixture

    ds, pc = tmp_path / "ds", tmp_path / "pc"
    scenes = synthetic_fixture(ds, pc, n_objects=3, grasps_per_type=3, n_views=1, n_points_view=16)
    # one evaluated shard with failures: only its successes count
    rng = np.random.default_rng(3)
    p = random_poses(rng, 4)
    ev = pa.table({"record_id": [str(i) for i in range(4)], "success": [True, False, True, False],
                   **{k: [0.0] * 4 for k in ("delta_pos", "delta_angle", "pd", "spd", "contact_dist", "cdc")},
                   "contact_num": [0] * 4,
                   "fail_stage": ["", "hold", "", "hold"]})  # fmt: skip
    write_shard(ds, make_shard("mixed", 0.06, p, p, p, np.array([1, 1, 2, 2]), source="synth", evaluation=ev))
    sids = list_shards(ds)
    dummy = lambda sid: np.zeros((1, 1, 3), np.float32)  # noqa: E731
    for ids, types in ((None, None), (scenes[:2], None), (sids, (2,)), ([], None)):
        want = TrajectoryDataset(ds, dummy, scene_ids=ids, types=types).fingerprint()
        assert valid_grasps_fingerprint(ds, ids, types) == want
    before = valid_grasps_fingerprint(ds)
    p2 = p.copy()
    p2[1, 7] += 0.01  # a failed grasp moves: the training data is the same
    write_shard(ds, make_shard("mixed", 0.06, p, p2, p, np.array([1, 1, 2, 2]), source="synth", evaluation=ev),
                overwrite=True)  # fmt: skip
    assert valid_grasps_fingerprint(ds) == before
    p2[0, 7] += 0.01  # a valid one moves: new data
    write_shard(ds, make_shard("mixed", 0.06, p, p2, p, np.array([1, 1, 2, 2]), source="synth", evaluation=ev),
                overwrite=True)  # fmt: skip
    assert valid_grasps_fingerprint(ds) != before


def test_rebuilding_an_unchanged_manifest_leaves_its_files_as_they_were(tmp_path):
    """Every stage's description rebuilds the manifests: a rerun over the same shards must not touch them
    (the flywheel's served-from-cache rerun checks mtimes), while a changed store still rewrites them."""
    build_dataset(tmp_path)
    manifest_mod.build_manifest(tmp_path)
    files = [tmp_path / "manifest.parquet", tmp_path / "manifest_scenes.parquet"]
    before = [p.stat().st_mtime_ns for p in files]
    manifest_mod.build_manifest(tmp_path)
    assert [p.stat().st_mtime_ns for p in files] == before
    assert not [p for p in tmp_path.iterdir() if ".tmp-" in p.name]  # the unused temporary is gone
    shutil.rmtree(shard_dir(tmp_path, "cyl_001/scale100"))
    manifest_mod.build_manifest(tmp_path)
    assert all(p.stat().st_mtime_ns != t for p, t in zip(files, before))
