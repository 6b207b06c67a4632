"""A forked companion process for one `ragrasp grasp`: it reads the user's object, renders its partial
view and readies the contact sheet's renderer while this process imports torch and loads the run.

Why: a one-shot `ragrasp grasp` spends most of its wall time starting up, and the work splits in two
independent halves. Reading a mesh needs trimesh (about a second of imports: scipy.spatial, networkx);
the view and the sheet need MuJoCo's renderer (an EGL context and the hand's meshes uploaded: 0.3 s
before the first picture); none of it needs the model. Loading the run needs torch (another second and
a half). Python imports do not overlap in threads (the GIL; measured: 2.11 s sequential, 2.13 s
threaded), but a forked process on the second core does. At the end this process hands the companion
the top grasps and it writes the sheet with its warm renderer.

Same results: the companion runs the library's own functions (`load_user_object`,
`ragrasp.inference.view.render_view`, `ragrasp.inference.outputs.draw_sheet`) on the same arrays, so
every check, message, point and pixel is what an in-process run gives (`tests/test_grasp_companion.py`).
Its `UserObject` is plain numpy (`UserMesh`, `RawPart`): taking it back imports no trimesh here.

The fork happens before torch or any thread exists in this process (forking a threaded process can
deadlock the child); where that cannot be guaranteed, or the platform has no ``fork``, everything runs
in this process when asked for, as `ragrasp serve` and the library do.
"""

from __future__ import annotations

import multiprocessing
import sys
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from contextlib import ExitStack
from pathlib import Path

__all__ = ["Companion"]

#: What the companion process holds between its jobs: the object it read, the sheet's open renderer.
_HELD: dict = {}


class Companion:
    """``load_user_object(*object_args)`` and the mesh's view (``view = (n_points, seed)``), started now in
    a forked process when that is safe, which then opens the sheet's renderer when ``sheet`` is asked for.
    `object` returns the `UserObject` or raises what the read raised (an `InputError` with its one line)."""

    def __init__(self, object_args: tuple, view: tuple[int, int], sheet: bool) -> None:
        self._args, self._view = object_args, view
        self._pool: ProcessPoolExecutor | None = None
        self._object: Future | None = None
        self._renderer: Future | None = None
        if _can_fork():
            sys.stdout.flush()  # the child flushes its copies of the buffers when it exits
            sys.stderr.flush()
            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("fork"))
            self._object = self._pool.submit(_read, object_args, view)
            if sheet:
                self._renderer = self._pool.submit(_open_renderer)

    @property
    def in_child(self) -> bool:
        return self._pool is not None

    def object(self):
        """The object (blocks until it is read; read once, asked for any number of times). In this
        process, a mesh's view is left to `grasp_object`, as everywhere else; so it is when the companion
        died (a crash in a native library): the object is then read here."""
        if self._object is not None and isinstance(self._object.exception(), BrokenProcessPool):
            self._object = None
            self._renderer = None
        if self._object is None:
            from ragrasp.inference.inputs import load_user_object

            self._object = Future()
            try:
                self._object.set_result(load_user_object(*self._args))
            except Exception as exc:  # noqa: BLE001 - kept and re-raised by the Future, as from the child
                self._object.set_exception(exc)
        return self._object.result()

    def contact_sheet(self, res, path: Path) -> Path:
        """`ragrasp.inference.outputs.contact_sheet`, drawn by the companion when it holds a renderer of
        ``res.asset``'s shape (the view's mesh; not --verify's convex parts), else in this process."""
        from ragrasp.inference.outputs import contact_sheet, sheet_labels, sheet_meta

        verify = res.request is not None and res.request.verify
        if self._renderer is None or verify or self._renderer.exception() is not None or not self._renderer.result():
            return contact_sheet(res, path)
        try:
            return self._pool.submit(_draw, res.squeeze, sheet_labels(res), sheet_meta(res), path).result()
        except BrokenProcessPool:  # the companion died while drawing: nothing of it was published
            return contact_sheet(res, path)

    def close(self) -> None:
        """Stop the companion (its renderer closed with it); idempotent."""
        if self._pool is not None:
            if self._renderer is not None and self._renderer.done() and self._renderer.exception() is None:
                try:
                    self._pool.submit(_close_renderer)
                except BrokenProcessPool:
                    pass  # it died: nothing left to close
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _can_fork() -> bool:
    """Fork only a single-threaded process that has not imported torch (its thread pools)."""
    return ("fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1
            and "torch" not in sys.modules)  # fmt: skip


# --- the companion's side ----------------------------------------------------------------------------


def _read(object_args: tuple, view: tuple[int, int]):
    from ragrasp.inference.inputs import load_user_object
    from ragrasp.inference.view import render_view

    obj = load_user_object(*object_args)
    if obj.mesh is not None:
        render_view(obj, *view)
    _HELD["object"] = obj
    return obj


def _open_renderer() -> bool:
    """Open the sheet's renderer for the object's view asset (False: no mesh, the sheet is drawn by the
    main process from the completed cloud's hull)."""
    from ragrasp.inference.outputs import SHEET_SIZE
    from ragrasp.inference.view import view_asset
    from ragrasp.sim.render import grasp_renderer

    obj = _HELD.get("object")
    if obj is None or obj.mesh is None:
        return False
    stack = ExitStack()
    _HELD["render"], _HELD["stack"] = stack.enter_context(grasp_renderer(view_asset(obj), (SHEET_SIZE, SHEET_SIZE))), stack
    return True


def _draw(squeeze, labels: list[str], meta: str, path: Path) -> Path:
    from ragrasp.inference.outputs import draw_sheet

    return draw_sheet(_HELD["render"], squeeze, labels, meta, path)


def _close_renderer() -> None:
    stack = _HELD.pop("stack", None)
    if stack is not None:
        stack.close()
