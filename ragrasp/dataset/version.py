"""A dataset version: one short hash of which complete shards a dataset root holds.

Training tasks cache on it, so adding, replacing or removing a shard retrains, while reruns over
an unchanged dataset are served from the cache. Shards are immutable once complete (a rewrite
goes through a new directory), so (scene id, counts, marker mtime) identifies their content.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from ragrasp.dataset.store import list_shards, shard_dir


def dataset_version(root: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    for sid in list_shards(root):
        marker = Path(shard_dir(root, sid)) / "zarr.json"
        stat = marker.stat()
        digest.update(f"{sid}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode())
    return digest.hexdigest()[:16]
