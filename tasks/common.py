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
  that hung every rerun. `ProcessLockManager` records the holder's host, boot and PID (with the PID's
  start time) and treats a lock whose holder process is gone as free (a lock without a PID, left by
  plain Prefect or older code, once it is 6 hours old).

Each task declares its scope once, at its decorator: `@task(**cached_options(code=SYNTHESIS))`;
`with_storage(task, root)` moves it to another storage root and keeps code/reads/outputs.
"""

from __future__ import annotations

import logging
import os
import socket
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields, is_dataclass
from datetime import timedelta
from pathlib import Path
from typing import Any

import pydantic_core
from prefect.cache_policies import INPUTS, TASK_SOURCE, CachePolicy
from prefect.locking.filesystem import FileSystemLockManager
from prefect.results import ResultRecord
from prefect.types._datetime import now
from prefect.utilities.hashing import hash_objects

from ragrasp.atomic import default_file_mode
from ragrasp.config import PROJECT_ROOT
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.provenance import code_version, content_fingerprint, latest_mtime_ns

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
# locks


def _boot_id() -> str:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return ""


def _start_ticks(pid: int) -> str | None:
    """The process's start time (Linux /proc), so a reused PID is not mistaken for the holder."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    rest = stat[stat.rindex(")") + 2:].split()
    return None if rest[0] in ("Z", "X") else rest[19]  # state, ..., starttime (field 22)


def _process_alive(pid: int, start: str | None) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, another user's
    if Path("/proc").is_dir() and Path(f"/proc/{pid}").exists():
        ticks = _start_ticks(pid)
        return ticks is not None and (start is None or ticks == start)
    return True


class ProcessLockManager(FileSystemLockManager):
    """File locks that die with their holder process.

    The lock file holds `{"holder", "expiration", "host", "boot", "pid", "start"}`. A lock taken on
    this host whose process no longer runs (SIGKILL, OOM, reboot, PID reused by another process) is
    stale and is removed by whoever next looks at it. Locks from other hosts (a shared storage root)
    are respected until released or expired, since their holder cannot be checked from here.
    """

    #: A lock without a holder PID (plain Prefect, or this code before PIDs were recorded) cannot be
    #: checked; it is taken as abandoned once its file is this old [s].
    legacy_max_age_s: float = 6 * 3600

    def _stale(self, info: dict) -> bool:
        pid = info.get("pid")
        if pid is None and "host" not in info:
            try:
                return time.time() - Path(info["path"]).stat().st_mtime > self.legacy_max_age_s
            except OSError:
                return False
        if not isinstance(pid, int) or info.get("host") != socket.gethostname():
            return False
        if info.get("boot") and info.get("boot") != _boot_id():
            return True
        return not _process_alive(pid, info.get("start"))

    def _same_holder(self, key: str, info: dict) -> bool:
        """Re-read just before breaking, so a lock re-taken meanwhile is not removed (tiny window left)."""
        fresh = self._get_lock_info(key, use_cache=False)
        return fresh is not None and fresh.get("holder") == info.get("holder") and fresh.get("pid") == info.get("pid")

    def _get_lock_info(self, key: str, use_cache: bool = True):
        try:
            return super()._get_lock_info(key, use_cache=use_cache)
        except ValueError:  # unreadable lock file (not written by us): a holder we cannot check
            return {"holder": "", "expiration": None, "path": self._lock_path_for_key(key)}

    def is_locked(self, key: str, use_cache: bool = False) -> bool:
        info = self._get_lock_info(key, use_cache=use_cache)
        if info is None:
            return False
        if self._stale(info) and self._same_holder(key, info):
            log.warning("breaking lock %s: its holder (pid %s on %s) no longer runs (or, without a pid, is older "
                        "than %.0f s)", info["path"], info.get("pid"), info.get("host"), self.legacy_max_age_s)  # fmt: skip
            Path(info["path"]).unlink(missing_ok=True)
            self._locks.pop(key, None)
            return False
        return super().is_locked(key, use_cache=True)

    def acquire_lock(self, key: str, holder: str, acquire_timeout: float | None = None,
                     hold_timeout: float | None = None) -> bool:  # fmt: skip
        self._ensure_lock_files_directory_exists()
        lock_path = self._lock_path_for_key(key)
        expiration = now("UTC") + timedelta(seconds=hold_timeout) if hold_timeout is not None else None
        info = {"holder": holder, "expiration": str(expiration) if expiration is not None else None,
                "host": socket.gethostname(), "boot": _boot_id(), "pid": os.getpid(),
                "start": _start_ticks(os.getpid())}  # fmt: skip
        while True:
            if self.is_locked(key) and not self.is_lock_holder(key, holder):
                if not self.wait_for_lock(key, acquire_timeout):
                    return False
            fd, tmp = tempfile.mkstemp(dir=self.lock_files_directory, prefix=".lock-")
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(pydantic_core.to_json(info))
                os.chmod(tmp, default_file_mode())  # readable like any file (mkstemp makes 0600)
                os.link(tmp, lock_path)  # atomic create-with-content: no reader sees an empty lock
            except FileExistsError:
                if self.is_lock_holder(key, holder):
                    return True
                continue  # another actor won the race: wait for it
            finally:
                os.unlink(tmp)
            self._locks[key] = {**info, "expiration": expiration, "path": lock_path}
            return True

    async def aacquire_lock(self, key: str, holder: str, acquire_timeout: float | None = None,
                            hold_timeout: float | None = None) -> bool:  # fmt: skip
        return self.acquire_lock(key, holder, acquire_timeout, hold_timeout)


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
