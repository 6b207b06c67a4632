"""The dataset store's format version and where its self-description lives, checked when a store is opened.

Why a module of its own: `ragrasp.dataset.store` must refuse a store of another format before it
reads a shard, and the describer (`ragrasp.dataset.describe`) imports the store; both need the
version and the file names, so they live here, below both.

Format versions (``format_version`` in ``<root>/meta/info.json``):

- **1**: shards (``shards/<object_id>/scaleSSS.zarr``, shard ``schema_version`` 1) and the Parquet
  manifests only: no description. Stores written before descriptions existed are format 1; a
  ``meta/info.json`` with ``format_version: 1`` is one too.
- **2** (current): format 1 plus ``meta/info.json`` (features, frames, counts, a sha256 per data
  file, the generating commit and config) and the dataset card ``README.md``.

A store with no ``meta/info.json`` is still read (a store is written shard by shard; its stage
describes it when it finishes), so only a *stated* other version is refused here, with the command
that converts it. `ragrasp dataset validate` refuses an undescribed store.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ragrasp.errors import StoreError

__all__ = ["CARD_FILE", "FORMAT_VERSION", "INFO_FILE", "META_DIR", "UPGRADABLE", "check_format", "describe_command",
           "read_info", "upgrade_command"]  # fmt: skip

FORMAT_VERSION = 2
#: Format versions `ragrasp dataset upgrade` converts from.
UPGRADABLE = (1,)
META_DIR = "meta"
INFO_FILE = f"{META_DIR}/info.json"
CARD_FILE = "README.md"

_SEEN: dict[tuple[str, int, int], str | None] = {}


def upgrade_command(root: str | os.PathLike) -> str:
    """The command that converts an old-format store (`ragrasp.dataset.upgrade`)."""
    return f"ragrasp dataset upgrade {root}"


def describe_command(root: str | os.PathLike) -> str:
    """The command that re-describes a current-format store after its files changed."""
    return f"ragrasp dataset describe {root}"


def read_info(root: str | os.PathLike) -> dict | None:
    """The parsed ``meta/info.json`` of a store, or None when it has none; StoreError when unreadable."""
    path = Path(root) / INFO_FILE
    if not path.is_file():
        return None
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise StoreError(f"{path}: not readable JSON ({type(exc).__name__}: {exc}); "
                         f"rewrite it with '{upgrade_command(root)}'") from exc  # fmt: skip
    if not isinstance(info, dict):
        raise StoreError(f"{path}: expected a JSON object, got {type(info).__name__}")
    return info


def _version_error(root: Path, version: object) -> str | None:
    where = root / INFO_FILE
    if version == FORMAT_VERSION:
        return None
    if version in UPGRADABLE:
        return (f"{where}: format_version={version!r} is an old dataset format (this ragrasp reads "
                          f"{FORMAT_VERSION}); convert it with '{upgrade_command(root)}'")  # fmt: skip
    return (f"{where}: format_version={version!r} is not a format this ragrasp knows (it reads "
                      f"{FORMAT_VERSION}, converts {', '.join(map(str, UPGRADABLE))}): a newer ragrasp wrote it, "
                      "or the field was edited; use the ragrasp that wrote it")  # fmt: skip


def check_format(root: str | os.PathLike) -> None:
    """Refuse (StoreError naming the file and the conversion command) a store whose ``meta/info.json``
    states another format version. Memoised on the file's size and mtime: readers call it per shard."""
    root = Path(root)
    path = root / INFO_FILE
    try:
        st = path.stat()
    except FileNotFoundError:
        return
    key = (str(path), st.st_size, st.st_mtime_ns)
    if key not in _SEEN:
        info = read_info(root) or {}
        _SEEN[key] = _version_error(root, info.get("format_version"))
    if _SEEN[key] is not None:
        raise StoreError(_SEEN[key])
