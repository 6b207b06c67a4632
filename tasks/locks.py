"""File locks that die with their holder process: the one place that leans on Prefect internals.

Prefect's `FileSystemLockManager` has no public hook for "is the holder still alive", so
`ProcessLockManager` overrides its private helpers (``_get_lock_info``, ``_lock_path_for_key``,
``_ensure_lock_files_directory_exists``, ``_locks``). They are used here and nowhere else, and
`PREFECT_TESTED` names the Prefect release they were read from: ``tests/test_failures.py`` fails on
any other installed Prefect (or when a helper is gone), so an upgrade is a deliberate re-check of
this module rather than a silent break. Times are stdlib ``datetime`` (ISO text in the lock file,
which Prefect's own reader parses), not Prefect's private datetime module.
"""

from __future__ import annotations

import logging
import os
import socket
import tempfile
import time
from datetime import datetime, timedelta, timezone
from pathlib import Path

import pydantic_core
from prefect.locking.filesystem import FileSystemLockManager

from ragrasp.atomic import default_file_mode

__all__ = ["PREFECT_TESTED", "PRIVATE_HOOKS", "ProcessLockManager"]

#: The Prefect release whose `FileSystemLockManager` internals this module was checked against.
PREFECT_TESTED = "3.9.4"
#: The private members of `FileSystemLockManager` this module relies on.
PRIVATE_HOOKS = ("_get_lock_info", "_lock_path_for_key", "_ensure_lock_files_directory_exists", "_locks")

log = logging.getLogger("ragrasp.cache")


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
        expiration = datetime.now(timezone.utc) + timedelta(seconds=hold_timeout) if hold_timeout is not None else None
        info = {"holder": holder, "expiration": expiration.isoformat() if expiration is not None else None,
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
