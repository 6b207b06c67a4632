"""Reading torch checkpoint files without running their code.

Why: ``torch.load(weights_only=False)`` unpickles arbitrary Python objects, so a checkpoint handed to
`ragrasp grasp --run` (or found in a copied run folder) could run code the moment it is read. Every
ragrasp checkpoint holds only tensors and plain values (dicts, lists, numbers, strings, JSON-able
configs), which torch's restricted ``weights_only`` unpickler reads; anything else is refused here
with one line naming the file and the object it asked for.

The one exception is opt-in (``numpy_arrays=True``): the grasp-model training loop stores numpy's
global RNG state (a ``uint32`` array) so a resumed run draws the same numbers. Only numpy's array
reconstruction is allowed then -- it builds arrays, it cannot call anything else.
"""

from __future__ import annotations

import os
import pickle
import re
import threading
from pathlib import Path
from typing import Any

from ragrasp.errors import RagraspError

__all__ = ["UnsafeCheckpointError", "load_torch_file"]


# torch's `safe_globals` context edits one process-wide set: two threads (Prefect tasks of one process)
# inside it at once would let the first to leave remove the numpy allowance from under the other's load.
_NUMPY_ALLOWANCE = threading.Lock()


class UnsafeCheckpointError(RagraspError, ValueError):
    """A checkpoint file asks to unpickle a Python object that is not a tensor or a plain value."""


def _numpy_array_globals() -> list:
    import numpy as np

    return [np.ndarray, np.dtype, np._core.multiarray._reconstruct, type(np.dtype(np.uint32))]


def load_torch_file(path: str | os.PathLike, *, numpy_arrays: bool = False) -> Any:
    """``torch.load(path, weights_only=True)`` on CPU; a pickled object other than tensors and plain
    values raises `UnsafeCheckpointError` (one line: the file and the object it wanted) and runs nothing."""
    import torch

    path = Path(path)
    try:
        if numpy_arrays:
            with _NUMPY_ALLOWANCE, torch.serialization.safe_globals(_numpy_array_globals()):
                return torch.load(path, map_location="cpu", weights_only=True)
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        found = re.search(r"GLOBAL ([\w.]+)", str(exc))
        if found is None:  # not an object it refused: a damaged or foreign file
            raise ValueError(f"{path}: not a readable torch checkpoint ({' '.join(str(exc).split())[:120]})") from None
        what = found.group(1)
        raise UnsafeCheckpointError(f"{path}: refused to load: it holds a pickled Python object ({what}), which could "
                                    "run code; expected a ragrasp checkpoint of tensors and plain values") from None  # fmt: skip
