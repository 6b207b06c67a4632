"""Cache policy shared by every task.

Key = task inputs + task source + the code version of the ragrasp parts the task depends on
(`code=`, see ragrasp.provenance: TASK_SOURCE alone misses edits to the library functions a task
calls, and hashing all of ragrasp would re-run Stage 0 for an edit to a model layer) + the *content*
of the files the task reads (`reads=`: editing a grasp file in place must not serve stale verdicts;
moving it does not recompute). Results persist as files under the profile's storage root (a `Path`,
never a str: a str is read as a block slug).

Two failure modes of the plain Prefect setup are closed here, once for every task:

* **Cache hits check their outputs.** A record is only served if every path in the task's return
  value (and every path `outputs=` names) still exists and was not modified after the record was
  written; otherwise the record is dropped and the task recomputes (a deleted results file or shard
  must not turn into FileNotFoundError or a silently missing scene).
* **Locks of killed runs are broken.** SERIALIZABLE isolation keeps two pool slots from computing the
  same key at once, but Prefect's file locks never expire, so a run killed with kill -9 left locks
  that hung every rerun. `tasks.locks.ProcessLockManager` records the holder's host, boot and PID (with the PID's
  start time) and treats a lock whose holder process is gone as free (a lock without a PID, left by
  plain Prefect or older code, once it is 6 hours old).

Each task declares its scope once, at its decorator: `@task(**cached_options(code=SYNTHESIS))`;
`with_storage(task, root)` moves it to another storage root and keeps code/reads/outputs.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields, is_dataclass
from pathlib import Path
from typing import Any

from prefect.cache_policies import INPUTS, TASK_SOURCE, CachePolicy
from prefect.results import ResultRecord
from prefect.utilities.hashing import hash_objects

from ragrasp import PROJECT_ROOT
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.provenance import code_version, content_fingerprint, latest_mtime_ns
from tasks.locks import ProcessLockManager

DEFAULT_STORAGE = PROJECT_ROOT / "storage"
log = logging.getLogger("ragrasp.cache")

# Code scopes (top-level ragrasp sub-packages/modules; their imports are added automatically).
OBJECTS: tuple[str, ...] = ("objects",)
PERCEPTION: tuple[str, ...] = ("objects", "perception")
EVALUATION: tuple[str, ...] = ("sim", "hand", "objects")
SYNTHESIS: tuple[str, ...] = ("synthesis", "sim", "hand", "objects", "dataset", "perception")
LEARNING: tuple[str, ...] = (*SYNTHESIS, "models")

OutputsFn = Callable[[dict[str, Any]], Iterable[Path]]


# ------------------------------------------------------------------------------------------------
# output validation


def returned_paths(value: Any) -> list[Path]:
    """Every `Path` inside a task's return value (tuples, lists, dicts, dataclasses)."""
    if isinstance(value, Path):
        return [value]
    if isinstance(value, (list, tuple, set, frozenset)):
        return [p for v in value for p in returned_paths(v)]
    if isinstance(value, dict):
        return [p for v in value.values() for p in returned_paths(v)]
    if is_dataclass(value) and not isinstance(value, type):
        return [p for f in fields(value) for p in returned_paths(getattr(value, f.name))]
    return []


def stale_reason(paths: Iterable[Path], written_ns: int) -> str | None:
    """Why outputs written before `written_ns` can no longer be trusted (None: they can)."""
    for path in paths:
        if not path.exists():
            return f"{path} is missing"
        if latest_mtime_ns(path) > written_ns:
            return f"{path} changed after the cached result was written"
    return None


def _fingerprint_inputs(inputs: dict[str, Any], reads: tuple[str, ...]) -> dict[str, Any]:
    """Content fingerprints of the declared file inputs and of mesh folders behind object sets."""
    out: dict[str, Any] = {}
    for name in reads:
        if name not in inputs:
            raise ValueError(f"cached_options(reads=...) names {name!r}, which is not a parameter of the task "
                             f"(parameters: {sorted(inputs)})")  # fmt: skip
        value = inputs[name]
        paths = value if isinstance(value, (list, tuple)) else [value]
        out[name] = [content_fingerprint(Path(p)) if p is not None else None for p in paths]
    for name, value in inputs.items():
        if isinstance(value, ObjectSetConfig):
            for k, mesh_dir in enumerate(value.mesh_dirs()):  # one per mesh-folder source (first keeps its key)
                out[f"{name}.mesh_dir" + (f"{k}" if k else "")] = content_fingerprint(Path(mesh_dir))
    return out


@dataclass
class RagraspCachePolicy(CachePolicy):
    """INPUTS + TASK_SOURCE + code_version(*code) + content of `reads`, with validated cache hits.

    One policy object (not a Prefect compound) so `with_storage` can rebuild it with the same scope.
    """

    code: tuple[str, ...] = ()
    reads: tuple[str, ...] = ()
    outputs: OutputsFn | None = None
    results_dir: Path | None = None

    def compute_key(self, task_ctx, inputs: dict[str, Any], flow_parameters: dict[str, Any], **kwargs: Any) -> str:
        inputs_policy = INPUTS
        for name in self.reads:
            inputs_policy = inputs_policy - name
        parts = [inputs_policy.compute_key(task_ctx, inputs, flow_parameters, **kwargs),
                 TASK_SOURCE.compute_key(task_ctx, inputs, flow_parameters, **kwargs),
                 code_version(*self.code), _fingerprint_inputs(inputs or {}, self.reads)]  # fmt: skip
        key = hash_objects(*[p for p in parts if p is not None], raise_on_failure=True)
        self._drop_if_stale(key, inputs or {}, getattr(getattr(task_ctx, "task", None), "name", "?"))
        return key

    def _drop_if_stale(self, key: str, inputs: dict[str, Any], task_name: str) -> None:
        if self.results_dir is None:
            return
        record_path = Path(self.results_dir) / key
        try:
            written_ns = record_path.stat().st_mtime_ns
            value = ResultRecord.deserialize(record_path.read_bytes()).result
        except (OSError, ValueError, TypeError):
            return  # no (readable) record: Prefect computes anyway
        except Exception:  # an unpicklable old result (renamed class...): recompute rather than crash
            value = None
        declared = list(self.outputs(inputs)) if self.outputs is not None else []
        reason = stale_reason([*returned_paths(value), *declared], written_ns)
        if value is None and reason is None:
            reason = "the cached result can no longer be loaded"
        if reason is not None:
            log.warning("%s: not using its cached result (%s); recomputing", task_name, reason)
            record_path.unlink(missing_ok=True)


def cache_policy(storage_root: Path = DEFAULT_STORAGE, code: tuple[str, ...] = (), reads: tuple[str, ...] = (),
                 outputs: OutputsFn | None = None) -> RagraspCachePolicy:  # fmt: skip
    """The policy for a task depending on ragrasp parts `code` (empty: all of ragrasp)."""
    root = Path(storage_root)
    policy = RagraspCachePolicy(code=tuple(code), reads=tuple(reads), outputs=outputs,
                                results_dir=root / "prefect-results")  # fmt: skip
    return policy.configure(isolation_level="SERIALIZABLE",
                            lock_manager=ProcessLockManager(lock_files_directory=root / "prefect-locks"))  # fmt: skip


def cached_options(storage_root: Path = DEFAULT_STORAGE, code: tuple[str, ...] = (), reads: tuple[str, ...] = (),
                   outputs: OutputsFn | None = None) -> dict:  # fmt: skip
    """Options for `@task(**cached_options(code=SYNTHESIS))` or `task.with_options(**cached_options(root, ...))`.

    code: the ragrasp sub-packages/modules the result depends on (`ragrasp.provenance.code_version`);
        empty only for a task that may depend on anything.
    reads: names of parameters holding files/folders (or lists of them) the task reads: the key uses
        their content (sha256, memoised on size + mtime), not their path.
    outputs: `f(parameters) -> paths` the task writes but does not return (every returned `Path` is
        checked anyway); a cache hit whose outputs are missing or modified recomputes.
    """
    root = Path(storage_root)
    return dict(cache_policy=cache_policy(root, code, reads, outputs), persist_result=True,
                result_storage=root / "prefect-results")  # fmt: skip


def _policy(task) -> RagraspCachePolicy | None:
    policy = getattr(task, "cache_policy", None)
    return policy if isinstance(policy, RagraspCachePolicy) else None


def code_scope(task) -> tuple[str, ...]:
    """The code scope a task was declared with (empty for a task without our cache policy)."""
    policy = _policy(task)
    return policy.code if policy else ()


def with_storage(task, storage_root: Path):
    """The same task, caching under another artifact root (profiles and tests choose the root)."""
    policy = _policy(task)
    scope = dict(code=policy.code, reads=policy.reads, outputs=policy.outputs) if policy else {}
    return task.with_options(**cached_options(Path(storage_root), **scope))
