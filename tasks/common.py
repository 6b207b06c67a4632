"""Cache policy shared by every task.

Key = task inputs + task source + the code version of the ragrasp parts the task depends on
(`code=`, see ragrasp.provenance: TASK_SOURCE alone misses edits to the library functions a task
calls, and hashing all of ragrasp would re-run Stage 0 for an edit to a model layer). Results
persist as files under the profile's storage root (a `Path`, never a str: a str is read as a block
slug). SERIALIZABLE isolation with a file lock keeps two pool slots from computing the same key at
once.

Each task declares its scope once, at its decorator: `@task(**cached_options(code=SYNTHESIS))`;
`with_storage(task, root)` moves it to another storage root and keeps that scope.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from prefect.cache_policies import INPUTS, TASK_SOURCE, CachePolicy
from prefect.locking.filesystem import FileSystemLockManager
from prefect.utilities.hashing import hash_objects

from ragrasp.config import PROJECT_ROOT
from ragrasp.provenance import code_version

DEFAULT_STORAGE = PROJECT_ROOT / "storage"

# Code scopes (top-level ragrasp sub-packages/modules; their imports are added automatically).
OBJECTS: tuple[str, ...] = ("objects",)
PERCEPTION: tuple[str, ...] = ("objects", "perception")
EVALUATION: tuple[str, ...] = ("sim", "hand", "objects")
SYNTHESIS: tuple[str, ...] = ("synthesis", "sim", "hand", "objects", "dataset", "perception")
LEARNING: tuple[str, ...] = (*SYNTHESIS, "models")


@dataclass
class RagraspCachePolicy(CachePolicy):
    """INPUTS + TASK_SOURCE + code_version(*code), as one policy so the scope survives `with_storage`."""

    code: tuple[str, ...] = ()

    def compute_key(self, task_ctx, inputs: dict[str, Any], flow_parameters: dict[str, Any], **kwargs: Any) -> str:
        parts = [INPUTS.compute_key(task_ctx, inputs, flow_parameters, **kwargs),
                 TASK_SOURCE.compute_key(task_ctx, inputs, flow_parameters, **kwargs),
                 code_version(*self.code)]  # fmt: skip
        return hash_objects(*[p for p in parts if p is not None], raise_on_failure=True)


def cache_policy(storage_root: Path = DEFAULT_STORAGE, code: tuple[str, ...] = ()) -> RagraspCachePolicy:
    """The policy for a task depending on ragrasp parts `code` (empty: all of ragrasp)."""
    return RagraspCachePolicy(code=tuple(code)).configure(
        isolation_level="SERIALIZABLE",
        lock_manager=FileSystemLockManager(lock_files_directory=Path(storage_root) / "prefect-locks"),
    )


def cached_options(storage_root: Path = DEFAULT_STORAGE, code: tuple[str, ...] = ()) -> dict:
    """Options for `@task(**cached_options(code=SYNTHESIS))` or `task.with_options(**cached_options(root, code))`.

    `code` names the ragrasp sub-packages/modules the task's result depends on (see
    `ragrasp.provenance.code_version`); leave it empty only for a task that may depend on anything.
    """
    return dict(cache_policy=cache_policy(storage_root, code), persist_result=True,
                result_storage=Path(storage_root) / "prefect-results")  # fmt: skip


def code_scope(task) -> tuple[str, ...]:
    """The code scope a task was declared with (empty for a task without our cache policy)."""
    policy = getattr(task, "cache_policy", None)
    return policy.code if isinstance(policy, RagraspCachePolicy) else ()


def with_storage(task, storage_root: Path):
    """The same task, caching under another artifact root (profiles and tests choose the root)."""
    return task.with_options(**cached_options(Path(storage_root), code_scope(task)))
