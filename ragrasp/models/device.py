"""Where the learned stages run: ``learning.device: auto | cpu | cuda`` resolved to a torch device.

Why one module: training, sampling, inversion and DAS must agree on what "auto" means and must
draw their random numbers the same way on every device. Random draws always come from the
caller's (CPU) ``torch.Generator`` and are then moved (`randn`, `randint`), so a CUDA run sees the
*same* noise as the CPU run of the same seeds (only the arithmetic differs), and on the CPU the
move is a no-op: every CPU figure stays bit-identical to the code before devices existed.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

__all__ = ["DeviceName", "RunDevice", "cuda_available", "randint", "randn", "resolve_device", "to_device"]

#: a profile's setting (``learning.device``)
DeviceName = Literal["auto", "cpu", "cuda"]
#: a resolved setting, as a training / selector config records it
RunDevice = Literal["cpu", "cuda"]


def cuda_available() -> bool:
    return bool(torch.cuda.is_available())


def resolve_device(name: str) -> RunDevice:
    """``auto`` -> ``cuda`` when torch sees a GPU, else ``cpu``; ``cuda`` without one is an error
    (a run that silently fell back to the CPU would give other figures than the profile asked for)."""
    if name == "auto":
        return "cuda" if cuda_available() else "cpu"
    if name == "cuda" and not cuda_available():
        raise RuntimeError("learning.device is 'cuda' but torch sees no CUDA device (torch.cuda.is_available() "
                           "is False); use 'auto' or 'cpu'")  # fmt: skip
    if name not in ("cpu", "cuda"):
        raise ValueError(f"device must be auto, cpu or cuda, got {name!r}")
    return name  # type: ignore[return-value]


def _gen_device(generator: torch.Generator | None) -> torch.device:
    return generator.device if generator is not None else torch.device("cpu")


def randn(shape, generator: torch.Generator | None = None, dtype: torch.dtype | None = None,
          device: torch.device | str | None = None) -> Tensor:  # fmt: skip
    """``torch.randn`` drawn where ``generator`` lives (the CPU by default), then moved to ``device``."""
    out = torch.randn(tuple(shape), generator=generator, dtype=dtype, device=_gen_device(generator))
    return out if device is None else out.to(device)


def randint(high: int, shape, generator: torch.Generator | None = None, device: torch.device | str | None = None) -> Tensor:
    """``torch.randint(0, high, shape)`` drawn where ``generator`` lives, then moved to ``device``."""
    out = torch.randint(0, high, tuple(shape), generator=generator, device=_gen_device(generator))
    return out if device is None else out.to(device)


def to_device(batch, device: torch.device | str):
    """A NamedTuple / tuple / dict of tensors (a training batch) with every tensor on ``device``."""
    dev = torch.device(device)
    if isinstance(batch, Tensor):
        return batch if batch.device == dev else batch.to(dev)
    if isinstance(batch, dict):
        return {k: to_device(v, dev) for k, v in batch.items()}
    if isinstance(batch, tuple) and hasattr(batch, "_fields"):
        return type(batch)(*(to_device(v, dev) for v in batch))
    if isinstance(batch, (tuple, list)):
        return type(batch)(to_device(v, dev) for v in batch)
    return batch
