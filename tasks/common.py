"""Cache policy shared by every task.

Key = task inputs + task source + ragrasp's code version (see ragrasp.provenance: TASK_SOURCE alone
misses edits to the library functions a task calls). Results persist as files under the profile's
storage root (a `Path`, never a str: a str is read as a block slug). SERIALIZABLE isolation with a
file lock keeps two pool slots from computing the same key at once.
"""

from __future__ import annotations

from pathlib import Path

from prefect.cache_policies import INPUTS, TASK_SOURCE, CacheKeyFnPolicy
from prefect.locking.filesystem import FileSystemLockManager

from ragrasp.config import PROJECT_ROOT
from ragrasp.provenance import code_version

DEFAULT_STORAGE = PROJECT_ROOT / "storage"


def _code_version_key(context, parameters) -> str:
    return code_version()


def cache_policy(storage_root: Path = DEFAULT_STORAGE):
    return (INPUTS + TASK_SOURCE + CacheKeyFnPolicy(cache_key_fn=_code_version_key)).configure(
        isolation_level="SERIALIZABLE",
        lock_manager=FileSystemLockManager(lock_files_directory=storage_root / "prefect-locks"),
    )


def cached_options(storage_root: Path = DEFAULT_STORAGE) -> dict:
    """Options for `@task(**cached_options())` or `task.with_options(**cached_options(root))`."""
    return dict(cache_policy=cache_policy(storage_root), persist_result=True,
                result_storage=Path(storage_root) / "prefect-results")  # fmt: skip


def with_storage(task, storage_root: Path):
    """The same task, caching under another artifact root (profiles and tests choose the root)."""
    return task.with_options(**cached_options(Path(storage_root)))
