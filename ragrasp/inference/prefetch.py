"""Read the user's object in a child process while this one loads the trained run.

Why: a one-shot `ragrasp grasp` spends most of its wall time importing libraries, and the two big
halves are independent — reading a mesh needs trimesh (about a second of imports: scipy.spatial,
networkx), loading the run needs torch (another second and a half). Python imports do not overlap in
threads (the GIL; measured: 2.11 s sequential, 2.13 s threaded), but a forked child on the second core
does. The child runs exactly `load_user_object`, so every check and message is the same; its
`UserObject` is plain numpy (`UserMesh`, `RawPart`), so taking it back imports no trimesh here.

The fork happens before torch or any thread exists in this process (forking a threaded process can
deadlock the child); where that cannot be guaranteed, or the platform has no ``fork``, the object is
read in this process when asked for, as before.
"""

from __future__ import annotations

import multiprocessing
import sys
import threading
from concurrent.futures import Future, ProcessPoolExecutor

__all__ = ["ObjectPrefetch"]


class ObjectPrefetch:
    """``load_user_object(*args)``, started now in a forked child when that is safe; `result` returns
    the `UserObject` or raises what the read raised (an `InputError` with its one line)."""

    def __init__(self, *args) -> None:
        self._args = args
        self._pool: ProcessPoolExecutor | None = None
        self._future: Future | None = None
        if _can_fork():
            from ragrasp.inference.inputs import load_user_object

            sys.stdout.flush()  # the child flushes its copies of the buffers when it exits
            sys.stderr.flush()
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork"))
            self._future = self._pool.submit(load_user_object, *args)

    @property
    def in_child(self) -> bool:
        return self._pool is not None

    def result(self):
        """The object (blocks until the child is done; read once, asked for any number of times); the
        child is shut down either way."""
        if self._future is None:
            from ragrasp.inference.inputs import load_user_object

            self._future = Future()
            try:
                self._future.set_result(load_user_object(*self._args))
            except Exception as exc:  # noqa: BLE001 - kept and re-raised by the Future, as from the child
                self._future.set_exception(exc)
        try:
            return self._future.result()
        finally:
            self.close()

    def close(self) -> None:
        """Stop the child (e.g. the run failed to load first); idempotent."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _can_fork() -> bool:
    """Fork only a single-threaded process that has not imported torch (its thread pools)."""
    return ("fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1
            and "torch" not in sys.modules)  # fmt: skip
