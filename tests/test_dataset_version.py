import numpy as np

from ragrasp.dataset.store import make_shard, write_shard
from ragrasp.dataset.version import dataset_version


def _poses(n=2):
    p = np.zeros((n, 29))
    p[:, 3] = 1.0
    return p


def test_version_changes_with_shards_and_only_then(tmp_path):
    empty = dataset_version(tmp_path)
    p = _poses()
    write_shard(tmp_path, make_shard("a", 0.08, p, p, p, 1, source="synth"))
    one = dataset_version(tmp_path)
    assert one != empty and one == dataset_version(tmp_path)
    assert not write_shard(tmp_path, make_shard("a", 0.08, p, p, p, 1, source="synth"))  # complete: untouched
    assert dataset_version(tmp_path) == one
    p3 = _poses(3)
    write_shard(tmp_path, make_shard("a", 0.08, p3, p3, p3, 1, source="synth"), overwrite=True)
    assert dataset_version(tmp_path) != one
