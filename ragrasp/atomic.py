"""Atomic file writes: write to a temporary sibling, then `os.replace` into place.

A crash leaves at most a stray `*.tmp-*` file, never a half-written artifact under the final name.
The temporary file is made by `mkstemp` (mode 0600, so no one sees it half-written); before the
rename it gets the mode a plain `open()` would have given (0666 minus the umask), so outputs are as
readable as any other file the user writes.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq


def current_umask() -> int:
    """The process umask, read without changing it where Linux allows (/proc), else set-and-restore."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _ensure_dir(folder: Path) -> None:
    """mkdir -p, but a file in the way is reported as such (mkdir says only "File exists")."""
    for parent in (folder, *folder.parents):
        if parent.exists():
            if not parent.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, "is a file, expected a directory", str(parent))
            break
    folder.mkdir(parents=True, exist_ok=True)


def default_file_mode() -> int:
    """The mode `open(path, "w")` creates files with: 0666 minus the umask."""
    return 0o666 & ~current_umask()


@contextmanager
def atomic_path(path: str | os.PathLike, *, keep_identical: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to `path`; on clean exit rename it onto `path`. `keep_identical`: an
    existing `path` with the same bytes stays as it is (a rerun that rebuilds a file it already wrote
    changes nothing on disk: mtime-based checks and content-keyed caches see the same file)."""
    final = Path(path)
    _ensure_dir(final.parent)
    fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.tmp-", dir=final.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if keep_identical and final.is_file() and tmp_path.is_file() and _same_bytes(tmp_path, final):
            return
        if tmp_path.exists():  # writers may replace the file (e.g. a library writing by name)
            os.chmod(tmp_path, default_file_mode())
        os.replace(tmp_path, final)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _same_bytes(a: Path, b: Path) -> bool:
    return a.stat().st_size == b.stat().st_size and a.read_bytes() == b.read_bytes()


def write_parquet(table: pa.Table, path: str | os.PathLike, *, keep_identical: bool = False) -> Path:
    """Write `table` to `path` atomically and return the path (`keep_identical`: see `atomic_path`)."""
    with atomic_path(path, keep_identical=keep_identical) as tmp:
        pq.write_table(table, tmp)
    return Path(path)


def write_text(text: str, path: str | os.PathLike) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def tmp_sibling(path: Path, tag: str) -> Path:
    """A hidden, unique sibling name '.<name>.<tag>-<pid>-<rand>' (readers skip dot-names)."""
    return path.with_name(f".{path.name}.{tag}-{os.getpid()}-{uuid.uuid4().hex[:8]}")


def publish_dir(path: Path, build: Callable[[Path], None], *, overwrite: bool, is_complete: Callable[[], bool]) -> bool:
    """Build a directory artifact at a temporary sibling, then rename it onto `path`.

    Returns False (touching nothing) when `is_complete()` already holds and not `overwrite`, or when
    a concurrent writer completed it first; True when this call published it. An incomplete or
    stale directory at `path` is swapped out and removed.
    """
    if not overwrite and is_complete():
        return False
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_sibling(path, "tmp")
    try:
        build(tmp)
        try:
            os.rename(tmp, path)  # atomic; fails when `path` exists as a non-empty directory
        except OSError:
            if not overwrite and is_complete():
                return False
            trash = tmp_sibling(path, "old")
            os.rename(path, trash)
            os.rename(tmp, path)
            shutil.rmtree(trash, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return True


def open_group_readonly(path: Path, what: str) -> tuple["zarr.Group", dict]:
    """Open a Zarr v3 directory read-only and read its attributes; any failure is a StoreError.

    Both stores (grasp shards, point-cloud views) check schema and completeness on top of this.
    """
    import zarr
    from zarr.storage import LocalStore

    from ragrasp.errors import StoreError

    try:
        group = zarr.open_group(store=LocalStore(path, read_only=True), mode="r", zarr_format=3)
        return group, dict(group.attrs)
    except Exception as exc:  # noqa: BLE001 - any zarr failure means the directory is unreadable
        raise StoreError(f"{what} at {path} is unreadable or half-written: {type(exc).__name__}: {exc}") from exc
