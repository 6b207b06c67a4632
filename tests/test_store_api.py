"""One store interface: the grasp store, the view store and the in-memory backend keep one contract."""

import numpy as np
import pytest

from ragrasp.dataset.shard import make_shard
from ragrasp.dataset.store import GraspStore, is_complete, list_shards, read_shard, shard_dir
from ragrasp.errors import StoreError
from ragrasp.perception.partial_cloud import PartialViews
from ragrasp.perception.store import ViewStore, list_scenes, read_views, scene_dir
from ragrasp.store_api import MemoryStore, SceneStore


def _shard(object_id: str, shift: float = 0.0):
    rng = np.random.default_rng(len(object_id))
    p = np.zeros((3, 29))
    p[:, 3] = 1.0
    p[:, :3] = rng.normal(scale=0.05, size=(3, 3)) + shift
    return make_shard(object_id, 0.06, p, p, p, np.array([1, 2, 2]), source="synth", source_success=1)


def _views(sid: str, shift: float = 0.0):
    rng = np.random.default_rng(7)
    v = 2
    return PartialViews(points=(rng.normal(size=(v, 16, 3)) + shift).astype(np.float32),
                        extrinsics=np.tile(np.eye(4), (v, 1, 1)), intrinsics=np.tile(np.eye(3), (v, 1, 1)),
                        image_sizes=np.full((v, 2), 64, np.int64), backend="multiray", seed=0,
                        n_hits=np.full(v, 16, np.int64), scene_id=sid)  # fmt: skip


def _same(a, b):
    if hasattr(a, "grasp"):
        return a.scene_id == b.scene_id and np.array_equal(a.grasp, b.grasp) and np.array_equal(a.type_id, b.type_id)
    return np.array_equal(a.points, b.points) and np.array_equal(a.extrinsics, b.extrinsics)


BACKENDS = {
    "grasp-zarr": (lambda tmp: GraspStore(tmp), lambda sid, s=0.0: _shard(sid.split("/")[0], s)),
    "grasp-memory": (lambda tmp: MemoryStore("grasps", check_id=lambda s: shard_dir("", s)),
                     lambda sid, s=0.0: _shard(sid.split("/")[0], s)),
    "views-zarr": (lambda tmp: ViewStore(tmp), _views),
    "views-memory": (lambda tmp: MemoryStore("views", check_id=lambda s: scene_dir("", s)), _views),
}


@pytest.mark.parametrize("backend", list(BACKENDS))
def test_every_store_keeps_the_scene_store_contract(tmp_path, backend):
    make_store, item = BACKENDS[backend]
    store = make_store(tmp_path)
    assert isinstance(store, SceneStore)
    a, b = "boxa/scale060", "boxb/scale060"
    assert store.list() == [] and not store.is_complete(a)
    with pytest.raises(StoreError):
        store.read(a)
    assert store.write(b, item(b)) and store.write(a, item(a))
    assert store.list() == [a, b] and store.is_complete(a)
    first = store.read(a)
    assert _same(first, item(a))
    assert store.write(a, item(a, 1.0)) is False and _same(store.read(a), first)  # write-once
    assert store.write(a, item(a, 1.0), overwrite=True) and not _same(store.read(a), first)
    with pytest.raises(StoreError, match="invalid scene id"):
        store.write("../escape", item(a))


def test_memory_store_isolates_items_and_the_old_functions_still_work(tmp_path):
    mem = MemoryStore()
    v = _views("boxa/scale060")
    mem.write("boxa/scale060", v)
    v.points[:] = 0  # mutating what was written ...
    got = mem.read("boxa/scale060")
    assert not np.all(got.points == 0)  # ... does not reach the store
    got.points[:] = 0
    assert not np.all(mem.read("boxa/scale060").points == 0)
    grasps, views = GraspStore(tmp_path / "ds"), ViewStore(tmp_path / "pc")
    grasps.write("boxa/scale060", _shard("boxa"))
    views.write("boxa/scale060", _views("boxa/scale060"))
    assert list_shards(tmp_path / "ds") == ["boxa/scale060"] and is_complete(tmp_path / "ds", "boxa/scale060")
    assert np.array_equal(read_shard(tmp_path / "ds", "boxa/scale060").grasp, _shard("boxa").grasp)
    assert list_scenes(tmp_path / "pc") == ["boxa/scale060"]
    assert np.array_equal(read_views(tmp_path / "pc", "boxa/scale060").points, _views("x").points)
    with pytest.raises(StoreError, match="shard of 'boxa/scale060' given for scene 'boxb/scale060'"):
        grasps.write("boxb/scale060", _shard("boxa"))
