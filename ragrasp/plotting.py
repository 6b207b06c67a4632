"""Matplotlib figures from any thread: pyplot under one process-wide lock, written atomically.

Why a lock: pyplot's figure registry and matplotlib's mathtext parser (pyparsing, used for tick labels
such as ``10^{-1}``) are not thread-safe, and Prefect's thread task runners run plotting steps at once
(two models' loss curves at the end of their training): the chain test failed with a pyparsing
``ParseException`` raised inside one training task while the other drew. Every figure the library
writes goes through `pyplot` + `save_png`.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ragrasp.atomic import atomic_path

__all__ = ["pyplot", "save_png"]

_LOCK = threading.RLock()


@contextmanager
def pyplot() -> Iterator:
    """``matplotlib.pyplot`` on the Agg backend, held under the process-wide plotting lock."""
    with _LOCK:
        import matplotlib

        matplotlib.use("Agg", force=True)
        import matplotlib.pyplot as plt

        yield plt


def save_png(plt, fig, path: Path, dpi: float | None = None) -> Path:
    """Write ``fig`` as PNG through a temporary sibling + rename, then close it (inside `pyplot`)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", **({} if dpi is None else {"dpi": dpi}))
    plt.close(fig)
    return path
