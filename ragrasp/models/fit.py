"""One training loop for every learned part: `fit(trainable, data, cfg) -> TrainResult`.

Used by the grasp generators (nflow, diffusion; `ragrasp.models.training`), the completion network
(`ragrasp.models.completion`) and whatever comes next (the grasp-type selector). A *trainable* is an
``nn.Module`` with ``loss(batch, generator) -> (total, {name: part})``; the *data* has
``batch(step)``, a pure function of (its seed, step), so a resumed run sees exactly the batches an
uninterrupted one would. Validation data (optional) has ``batch(j)`` for its ``val_batches`` fixed
batches.

The loop: AdamW, then a cosine learning rate (``schedule``: torch's `CosineAnnealingLR` to
``lr_min`` over ``max_iter - 1`` steps, or the closed form over ``max_iter``), gradient tensors with
a NaN / inf zeroed, the gradient norm clipped at ``grad_clip``. With ``init_batch`` iteration 0 is
a data-initialisation batch (ActNorm, the diffusion normaliser): its loss is computed without
gradients and no optimiser step is taken. One history row per iteration (step, split "train",
loss, the parts, lr, grad_norm, time_s) plus a "val" row every ``val_every`` iterations and at the
end.

Checkpoints: ``checkpoint_path`` is written atomically every ``ckpt_every`` iterations and when the
loop ends or stops; it holds the caller's ``header`` (what the model *is*: configs, data split --
its format belongs to the model's module, `ragrasp.models.checkpoints`), the module's state, the
optimiser, scheduler, the loss generator, optionally the global RNG states, the step, the history
and the elapsed time. If it exists, the run resumes from it after ``accept(state)`` (which raises
on another config or data) -- losses then continue bitwise identically (same thread count and
torch build). With ``snapshot_dir`` an immutable copy is kept at every ``ckpt_every`` step and at
the end (`list_snapshots`).

Must not import a concrete model, data set or store: it is generic on purpose.
"""

from __future__ import annotations

import math
import os
import random
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

import numpy as np
import torch
from torch import Tensor, nn

from ragrasp.atomic import atomic_path
from ragrasp.models.device import to_device
from ragrasp.safe_torch import load_torch_file

__all__ = ["FitConfig", "TrainResult", "fit", "list_snapshots", "snapshot_path"]


class Trainable(Protocol):
    def loss(self, batch: Any, generator: torch.Generator | None = None) -> tuple[Tensor, dict[str, Tensor]]: ...


class BatchSource(Protocol):
    def batch(self, step: int) -> Any: ...


@dataclass(frozen=True)
class FitConfig:
    """The loop's settings (module docstring). ``ckpt_every`` None: checkpoint only at the end.
    ``time_budget_s``: stop (with a checkpoint) at the first iteration boundary past it -- such a
    run is not reproducible in its step count. ``save_rng``: also store the global torch / numpy /
    Python RNG states (for trainables that draw from them). ``device``: where the trainable and
    every batch are put (`ragrasp.models.device`; the loss generator stays on the CPU)."""

    max_iter: int
    lr: float = 1e-3
    lr_min: float = 1e-4
    weight_decay: float = 0.01
    grad_clip: float | None = 10.0
    seed: int = 0
    val_every: int = 1000
    val_batches: int = 0
    ckpt_every: int | None = None
    init_batch: bool = True
    schedule: Literal["cosine_annealing", "cosine"] = "cosine_annealing"
    time_budget_s: float | None = None
    save_rng: bool = True
    device: str = "cpu"


@dataclass
class TrainResult:
    """What a `fit` call did: the full history (resumed part included), steps done in total,
    where it resumed from, whether it stopped before ``max_iter``, its wall time, the checkpoint."""

    history: list[dict] = field(default_factory=list)
    step: int = 0
    resumed_from: int = 0
    stopped_early: bool = False
    wall_s: float = 0.0
    checkpoint: Path | None = None

    @property
    def losses(self) -> list[float]:
        return [h["loss"] for h in self.history if h.get("split", "train") == "train"]

    @property
    def finished(self) -> bool:
        return not self.stopped_early


# ------------------------------------------------------------------------------------------------
# snapshots


def snapshot_path(snapshot_dir: str | os.PathLike, step: int) -> Path:
    """``<snapshot_dir>/step_NNNNNN.pt``: the immutable checkpoint of iteration ``step``."""
    return Path(snapshot_dir) / f"step_{int(step):06d}.pt"


def _snapshot(ckpt_path: Path, snapshot_dir: Path, step: int) -> Path:
    """Freeze the checkpoint just written as the snapshot of ``step`` (kept if it already exists).

    A hard link suffices: the checkpoint is only ever replaced by an atomic rename, never written
    in place, so the linked inode keeps this step's bytes. Falls back to an atomic copy."""
    snap = snapshot_path(snapshot_dir, step)
    if snap.exists():
        return snap
    snap.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(ckpt_path, snap)
    except OSError:
        with atomic_path(snap) as tmp:
            shutil.copyfile(ckpt_path, tmp)
    return snap


def list_snapshots(snapshot_dir: str | os.PathLike) -> list[tuple[int, Path]]:
    """(step, path) of every snapshot in ``snapshot_dir``, by increasing step."""
    folder = Path(snapshot_dir)
    if not folder.is_dir():
        return []
    out = []
    for p in folder.glob("step_*.pt"):
        digits = p.stem[len("step_") :]
        if digits.isdigit():
            out.append((int(digits), p))
    return sorted(out)


# ------------------------------------------------------------------------------------------------
# the loop


def _floats(parts: dict[str, Tensor]) -> dict[str, float]:
    return {k: float(v.detach()) if isinstance(v, Tensor) else float(v) for k, v in parts.items()}


def _parameters(trainable: nn.Module) -> list[nn.Parameter]:
    if hasattr(trainable, "trainable_parameters"):
        return list(trainable.trainable_parameters())
    return [p for p in trainable.parameters() if p.requires_grad]


def _validate(trainable: nn.Module, val: BatchSource | None, cfg: FitConfig, step: int) -> dict | None:
    if val is None or cfg.val_batches == 0:
        return None
    trainable.eval()
    gen = torch.Generator().manual_seed(cfg.seed + 7919)
    rows = []
    try:
        with torch.no_grad():
            for j in range(cfg.val_batches):
                batch = val.batch(j) if cfg.device == "cpu" else to_device(val.batch(j), cfg.device)
                loss, parts = trainable.loss(batch, gen)
                rows.append({"loss": float(loss), **_floats(parts)})
    finally:
        trainable.train()
    return {"step": step, "split": "val", **{k: float(np.mean([r[k] for r in rows])) for k in rows[0]}}


def _clip_finite(params: list[nn.Parameter], max_norm: float) -> float:
    """Zero every gradient tensor holding a NaN / inf, then clip the gradient norm at ``max_norm``; the norm.

    The total norm is computed first (what `clip_grad_norm_` computes): it is finite exactly when every
    gradient is, so the usual step checks nothing per tensor (a demo flow has ~300 parameter tensors:
    three small ops and a sync each) and clips with that norm, the same floats as before. Only a step
    with a non-finite gradient takes the per-tensor path."""
    grads = [p.grad for p in params if p.grad is not None]
    total = torch.nn.utils.get_total_norm(grads)
    if bool(torch.isfinite(total)):
        torch.nn.utils.clip_grads_with_norm_(params, max_norm, total)
        return float(total)
    for g in grads:
        if not bool(torch.isfinite(g).all()):
            g.zero_()
    return float(torch.nn.utils.clip_grad_norm_(params, max_norm))


def _cosine(cfg: FitConfig, step: int) -> float:
    t = min(step / max(cfg.max_iter, 1), 1.0)
    return cfg.lr_min + 0.5 * (cfg.lr - cfg.lr_min) * (1.0 + math.cos(math.pi * t))


def fit(
    trainable: nn.Module,
    data: BatchSource,
    cfg: FitConfig,
    *,
    val: BatchSource | None = None,
    checkpoint_path: str | os.PathLike | None = None,
    header: Callable[[], dict] | None = None,
    accept: Callable[[dict], None] | None = None,
    on_save: Callable[[list[dict]], None] | None = None,
    snapshot_dir: str | os.PathLike | None = None,
    load: Callable[[Path], dict] | None = None,
    stop_after: int | None = None,
    progress: bool = False,
    desc: str = "train",
    log_every: int = 0,
    on_step: Callable[[dict, int], None] | None = None,
) -> TrainResult:
    """Train (or resume) ``trainable`` on ``data``; see the module docstring.

    header(): the model-describing part of every checkpoint; accept(state): raise if a found
    checkpoint belongs to another run; load(path): read a checkpoint (default ``torch.load`` with
    ``weights_only``); on_save(history): after every checkpoint (e.g. loss curves); stop_after:
    stop once this many iterations are done in total (a later call continues); on_step(row,
    max_iter): after every training iteration with its history row (``row["step"] + 1`` steps done),
    so a caller can show progress (the loop itself knows nothing of loggers or UIs).
    """
    t_wall = time.perf_counter()
    ckpt = Path(checkpoint_path) if checkpoint_path is not None else None
    device = torch.device(cfg.device)
    trainable.to(device)  # before the optimiser sees the parameters (a no-op on the CPU)
    params = _parameters(trainable)
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = (torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(cfg.max_iter - 1, 1), eta_min=cfg.lr_min)
             if cfg.schedule == "cosine_annealing" else None)  # fmt: skip
    gen = torch.Generator().manual_seed(cfg.seed)
    result = TrainResult(checkpoint=ckpt)
    elapsed = 0.0

    if ckpt is not None and ckpt.exists():
        state = load(ckpt) if load is not None else load_torch_file(ckpt)
        if accept is not None:
            accept(state)
        trainable.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        if sched is not None and state.get("scheduler") is not None:
            sched.load_state_dict(state["scheduler"])
        gen.set_state(state["generator"])
        if state.get("torch_rng") is not None:
            torch.set_rng_state(state["torch_rng"])
            np.random.set_state(state["numpy_rng"])
            random.setstate(state["python_rng"])
        result.step = result.resumed_from = int(state["step"])
        result.history = list(state["history"])
        elapsed = float(state.get("elapsed_s", 0.0))
    if result.step >= cfg.max_iter:
        trainable.eval()
        result.wall_s = time.perf_counter() - t_wall
        return result

    def save() -> None:
        if ckpt is None:
            return
        step = result.step
        state = {
            **(header() if header is not None else {}), "model": trainable.state_dict(),
            "optimizer": opt.state_dict(), "scheduler": sched.state_dict() if sched is not None else None,
            "generator": gen.get_state(), "step": step, "finished": step >= cfg.max_iter,
            "history": result.history, "elapsed_s": elapsed,
        }  # fmt: skip
        if cfg.save_rng:
            state.update(torch_rng=torch.get_rng_state(), numpy_rng=np.random.get_state(), python_rng=random.getstate())
        with atomic_path(ckpt) as tmp:
            torch.save(state, tmp)
        if snapshot_dir is not None and step > 0 and (
            (cfg.ckpt_every and step % cfg.ckpt_every == 0) or step >= cfg.max_iter
        ):
            _snapshot(ckpt, Path(snapshot_dir), step)
        if on_save is not None:
            on_save(result.history)

    end = cfg.max_iter if stop_after is None else min(cfg.max_iter, int(stop_after))
    from tqdm.auto import tqdm

    bar = tqdm(total=cfg.max_iter, initial=result.step, desc=desc, disable=not progress, dynamic_ncols=True)
    trainable.train()
    t_budget = time.perf_counter()
    try:
        while result.step < end:
            if cfg.time_budget_s is not None and time.perf_counter() - t_budget > cfg.time_budget_s:
                break
            step = result.step
            t0 = time.perf_counter()
            if sched is None:
                for group in opt.param_groups:
                    group["lr"] = _cosine(cfg, step)
            lr = float(opt.param_groups[0]["lr"])
            batch = data.batch(step) if device.type == "cpu" else to_device(data.batch(step), device)
            if step == 0 and cfg.init_batch:
                with torch.no_grad():  # data-dependent init (ActNorm / normaliser); no optimiser step
                    loss, parts = trainable.loss(batch, gen)
                grad_norm = float("nan")
            else:
                loss, parts = trainable.loss(batch, gen)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = _clip_finite(params, cfg.grad_clip or math.inf)
                opt.step()
                if sched is not None:
                    sched.step()
            elapsed += time.perf_counter() - t0
            row = {"step": step, "split": "train", "loss": float(loss.detach()), **_floats(parts), "lr": lr,
                   "grad_norm": grad_norm, "time_s": elapsed}  # fmt: skip
            result.history.append(row)
            result.step = step + 1
            bar.update(1)
            bar.set_postfix(loss=f"{row['loss']:.4f}")
            if on_step is not None:
                on_step(row, cfg.max_iter)
            if log_every and result.step % log_every == 0:
                extra = " ".join(f"{k} {v:.4g}" for k, v in _floats(parts).items())
                print(f"[{desc}] step {result.step}/{cfg.max_iter} loss {row['loss']:.4f} {extra}", flush=True)
            if result.step % cfg.val_every == 0 or result.step == cfg.max_iter:
                vrow = _validate(trainable, val, cfg, result.step)
                if vrow is not None:
                    result.history.append({**vrow, "lr": lr, "time_s": elapsed})
            if cfg.ckpt_every and result.step % cfg.ckpt_every == 0 and result.step < end:
                save()
    finally:
        bar.close()
    result.stopped_early = result.step < cfg.max_iter
    trainable.eval()
    save()
    result.wall_s = time.perf_counter() - t_wall
    return result
