"""The training cache key's data part has one definition: `training_cache_key` uses
`valid_grasps_fingerprint`, and both agree with the fingerprint of the `TrajectoryDataset` a run
would train on, on a real (synthetic-fixture) store with an evaluated shard holding failures."""

from __future__ import annotations

import dataclasses

import numpy as np
import pyarrow as pa
import pytest

from ragrasp.dataset.fingerprint import valid_grasps_fingerprint
from ragrasp.dataset.shard import make_shard
from ragrasp.dataset.store import list_shards, write_shard
from ragrasp.models.data import TrajectoryDataset, training_cache_key
from ragrasp.models.train_config import TrainConfig
from ragrasp.testing.fixtures import synthetic_fixture

pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _mixed_shard(grasp_shift: float = 0.0):
    """One evaluated shard of 4 grasps of types (1, 1, 2, 2): grasps 0 and 2 passed."""
    rng = np.random.default_rng(3)
    p = np.zeros((4, 29))
    q = rng.normal(size=(4, 4))
    p[:, 3:7] = q / np.linalg.norm(q, axis=1, keepdims=True)
    p[:, 7:] = rng.uniform(0.0, 0.3, size=(4, 22))
    g = p.copy()
    g[0, 7] += grasp_shift
    ev = pa.table({"record_id": [str(i) for i in range(4)], "success": [True, False, True, False],
                   **{k: [0.0] * 4 for k in ("delta_pos", "delta_angle", "pd", "spd", "contact_dist", "cdc")},
                   "contact_num": [0] * 4, "fail_stage": ["", "hold", "", "hold"]})  # fmt: skip
    return make_shard("mixed", 0.06, p, g, p, np.array([1, 1, 2, 2]), source="synth", evaluation=ev)


def test_training_cache_key_is_config_hash_plus_valid_grasps_fingerprint(tmp_path):
    ds = tmp_path / "ds"
    scenes = synthetic_fixture(ds, tmp_path / "pc", n_objects=3, grasps_per_type=3, n_views=1, n_points_view=16)
    write_shard(ds, _mixed_shard())
    dummy = lambda sid: np.zeros((1, 1, 3), np.float32)  # noqa: E731
    keys = set()
    for ids, types in ((None, None), (scenes[:2], None), (list_shards(ds), (2,)), (["mixed/scale060"], (1,))):
        cfg = TrainConfig.preset_config("tiny", types=types)
        fp = valid_grasps_fingerprint(ds, ids, types)
        want = TrajectoryDataset(ds, dummy, scene_ids=ids, types=types).fingerprint()
        assert fp == want
        key = training_cache_key(cfg, ds, ids)
        assert key == f"{cfg.version_hash()}-{fp}"
        keys.add(key)
    assert len(keys) == 4  # scenes and types each change the key
    cfg = TrainConfig.preset_config("tiny")
    before = training_cache_key(cfg, ds)
    write_shard(ds, _mixed_shard(grasp_shift=0.01), overwrite=True)  # a valid grasp moves: new training data
    assert training_cache_key(cfg, ds) != before
    assert training_cache_key(cfg, ds) == f"{cfg.version_hash()}-{TrajectoryDataset(ds, dummy).fingerprint()}"


def test_trajectory_dataset_keeps_all_three_poses_of_the_valid_rows_in_one_pass(tmp_path):
    from ragrasp.dataset.shard import training_rows, valid_mask
    from ragrasp.dataset.store import read_shard

    ds = tmp_path / "ds"
    rng = np.random.default_rng(5)
    shard = _mixed_shard()
    pre, sq = shard.grasp.copy(), shard.grasp.copy()
    pre[:, 7:] *= 0.5  # distinct poses per stage, so a mix-up of rows or arrays shows
    sq[:, 7:] = np.clip(sq[:, 7:] + rng.uniform(0.01, 0.05, size=(4, 22)), 0.0, 0.35)
    shard = dataclasses.replace(shard, pregrasp=pre, squeeze=sq)
    write_shard(ds, shard)
    back = read_shard(ds, "mixed/scale060")
    assert valid_mask(back.evaluated, back.success, back.source_success).tolist() == [True, False, True, False]
    arrays = {k: getattr(back, k) for k in ("type_id", "evaluated", "success", "source_success")}
    assert training_rows(arrays, types=[2]).tolist() == [False, False, True, False]
    assert training_rows(arrays, only_valid=False, types=[1]).tolist() == [True, True, False, False]
    data = TrajectoryDataset(ds, lambda sid: np.zeros((1, 1, 3), np.float32))
    rows = [0, 2]
    for mine, stored in ((data.pregrasps, back.pregrasp), (data.grasps, back.grasp), (data.squeezes, back.squeeze)):
        np.testing.assert_array_equal(mine, stored[rows].astype(np.float32))
    assert data.type_ids.tolist() == [1, 2] and len(data) == 2
    everything = TrajectoryDataset(ds, lambda sid: np.zeros((1, 1, 3), np.float32), only_valid=False, types=[2])
    np.testing.assert_array_equal(everything.squeezes, back.squeeze[[2, 3]].astype(np.float32))
