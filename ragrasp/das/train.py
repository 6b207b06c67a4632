"""Training the type selectors: targets, a small seeded loop, atomic checkpoints with exact resume.

Targets from each training scene's *own* ledger rates r (T,), NaN where a type was not evaluated:

* head 1 (BCE with logits), ``relative`` (the default) or ``soft``, see below. ``soft`` = r itself, so sigmoid(head 1) estimates the success rate and
  τ thresholds an estimated rate, as the paper describes τ; ``threshold`` = 1[r >= head1_bar] (the
  rejected alternative: τ in [0.3, 0.9] then hardly changes the candidate set, measured in
  `ragrasp.studies.das_experiment`); ``relative`` = r / max_t r (0 where nothing succeeded): "this type
  succeeds at least a fraction τ as often as the object's best type". Soft targets make τ an absolute
  success bar, so where every rate is low (our Stage I: 7-33 % per type) no type ever reaches
  τ >= 0.5 and DAS collapses to its head 2; relative targets keep the τ sweep meaningful there and
  match soft targets where rates are high (`ragrasp.studies.das_experiment`, both regimes), hence the default.
  ``relative_threshold`` = 1[r >= head1_bar x max_t r] (0 where nothing succeeded): binary
  "feasible" labels as the paper words head 1, on the relative scale; trained without weight decay
  its confident logits pass float32 saturation, so float32 τ = 1.0 admits several types
  (`ragrasp.studies.das_validate` compares it with the default on a validation split of training objects).
  NaN entries are masked out of the loss.
* head 2 (CE): a uniform distribution over the types that tie for the scene's highest rate; a
  scene whose best rate is 0 (nothing succeeded) carries no "most probable type" and is weighted 0.

Loop (same semantics as the grasp-model loop in ``ragrasp.models.training``, so it can be swapped
for the shared ``fit`` later): AdamW, cosine annealing lr -> lr_min, gradient-norm clipping; batch
``step`` draws row indices from ``numpy.random.default_rng([seed, 0, step])``, a pure function of
(seed, step), so a resumed run sees exactly the batches of an uninterrupted one. Checkpoints
(``<out_dir>/checkpoint.pt``, atomic) hold model, optimiser, scheduler, RNG states, step and
history; a second call on the same ``out_dir`` resumes, or returns at once when finished, and
refuses another config or other data. Curves: ``losses.parquet`` and ``losses.png``.
"""

from __future__ import annotations

import hashlib
import math
import os
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import torch
import torch.nn.functional as F

from ragrasp.atomic import atomic_path, write_parquet, write_text
from ragrasp.plotting import pyplot, save_png
from ragrasp.das.data import DasTrainingData, SuccessTable, build_training_data
from ragrasp.das.model import SelectorConfig, TypeSelectorNet
from ragrasp.retrieval.index import RetrievalIndex
from ragrasp.safe_torch import load_torch_file

__all__ = ["CHECKPOINT_NAME", "config_hash", "load_selector", "selector_from_parts", "selector_state", "selector_targets", "split_objects",
           "train_selector"]

CHECKPOINT_NAME = "checkpoint.pt"
CHECKPOINT_KIND = "ragrasp.das_selector"
CHECKPOINT_VERSION = 1
LOSSES_NAME = "losses.parquet"
PLOT_NAME = "losses.png"


def config_hash(cfg: SelectorConfig) -> str:
    """The selector run's config hash (= `cfg.version_hash()`, defined once in `ragrasp.validation`)."""
    return cfg.version_hash()


def selector_targets(rates: np.ndarray, cfg: SelectorConfig) -> dict[str, np.ndarray]:
    """Head-1 targets and mask, head-2 target distributions and weights for own rates (n, T)."""
    r = np.asarray(rates, dtype=np.float64)
    fin = np.isfinite(r)
    r0 = np.where(fin, r, 0.0)
    best = np.where(fin, r, -np.inf).max(axis=1, keepdims=True)
    if cfg.head1_targets == "soft":
        y1 = r0
    elif cfg.head1_targets == "relative":
        y1 = np.where(best > 0, r0 / np.where(best > 0, best, 1.0), 0.0)
    elif cfg.head1_targets == "relative_threshold":
        y1 = ((best > 0) & (r0 >= cfg.head1_bar * best)).astype(np.float64)
    else:
        y1 = (r0 >= cfg.head1_bar).astype(np.float64)
    tie = fin & (r >= best)
    y2 = tie / np.maximum(tie.sum(1, keepdims=True), 1)
    w2 = (best[:, 0] > 0).astype(np.float64)
    return {"y1": y1 * fin, "m1": fin.astype(np.float64), "y2": y2, "w2": w2}


def split_objects(object_ids: tuple[str, ...], fraction: float, seed: int) -> set[str]:
    """Objects held out for validation: the first ceil(fraction x n) in seeded hash order (none for < 2)."""
    objects = sorted(set(object_ids))
    if fraction <= 0 or len(objects) < 2:
        return set()
    order = sorted(objects, key=lambda o: hashlib.sha256(f"{int(seed)}:{o}".encode()).hexdigest())
    return set(order[: max(1, min(len(objects) - 1, math.ceil(fraction * len(objects))))])


def _loss(net: TypeSelectorNet, cfg: SelectorConfig, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict]:
    multi, single = net(batch["f"], batch["s"])
    logp = torch.log_softmax(single, dim=1)
    w2 = batch["w2"]
    ce = -(batch["y2"] * logp).sum(1)
    ce = (ce * w2).sum() / w2.sum().clamp_min(1.0)
    parts = {"ce": ce}
    if multi is None:
        return ce, parts
    m1 = batch["m1"]
    bce = F.binary_cross_entropy_with_logits(multi, batch["y1"], reduction="none")
    bce = (bce * m1).sum() / m1.sum().clamp_min(1.0)
    parts["bce"] = bce
    return bce + cfg.single_weight * ce, parts


def _tensors(data: DasTrainingData, tg: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """All training rows as float32 tensors (batches index into them)."""
    t = lambda a: torch.as_tensor(np.ascontiguousarray(a), dtype=torch.float32)  # noqa: E731
    return {"f": t(data.features), "s": t(data.s_retrieved), **{k: t(v) for k, v in tg.items()}}


def _take(all_rows: dict[str, torch.Tensor], rows: np.ndarray) -> dict[str, torch.Tensor]:
    idx = torch.as_tensor(rows, dtype=torch.long, device=next(iter(all_rows.values())).device)
    return {k: v.index_select(0, idx) for k, v in all_rows.items()}


def _history_table(history: list[dict]) -> pa.Table:
    keys = ["step", "split", "loss", "bce", "ce", "lr", "grad_norm", "time_s"]
    cols = {k: [r.get(k) for r in history] for k in keys}
    return pa.table({k: pa.array([(float("nan") if v is None else v) for v in cols[k]] if k not in ("step", "split")
                                 else cols[k], type={"step": pa.int64(), "split": pa.string()}.get(k, pa.float64()))
                     for k in keys})  # fmt: skip


def _write_curves(history: list[dict], out_dir: Path, title: str) -> None:
    write_parquet(_history_table(history), out_dir / LOSSES_NAME)
    with pyplot() as plt:
        fig, ax = plt.subplots(figsize=(7, 4))
        for split, style in (("train", "-"), ("val", "o-")):
            rows = [r for r in history if r["split"] == split]
            for key in ("loss", "bce", "ce"):
                pts = [(r["step"], r[key]) for r in rows if r.get(key) is not None]
                if pts:
                    ax.plot(*zip(*pts), style, ms=3, label=f"{split} {key}", alpha=1.0 if key == "loss" else 0.6)
        ax.set_xlabel("iteration")
        ax.set_ylabel("loss")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
        fig.tight_layout()
        save_png(plt, fig, out_dir / PLOT_NAME, dpi=90)


def selector_state(path: str | os.PathLike) -> dict:
    """The raw selector checkpoint dict (tensors and plain values, read without pickle), kind and version checked."""
    state = load_torch_file(path)  # tensors and plain values only: a handed-over checkpoint runs no code
    if not isinstance(state, dict) or state.get("kind") != CHECKPOINT_KIND or state.get("version") != CHECKPOINT_VERSION:
        raise ValueError(f"{path} is not a DAS selector checkpoint ({CHECKPOINT_KIND} v{CHECKPOINT_VERSION})")
    return state


def train_selector(
    cfg: SelectorConfig,
    index: RetrievalIndex,
    ledger: SuccessTable,
    out_dir: str | os.PathLike,
    *,
    stop_after: int | None = None,
) -> Path:
    """Train (or resume) one selector (``cfg.kind`` "das" or "single"); returns ``<out_dir>/checkpoint.pt``.

    index: the training scenes' global features; ledger: their Stage I per-type counts
    (`SuccessTable.from_ledger`). ``stop_after``: stop with a checkpoint after this many iterations
    in total (tests of resuming); a later call continues."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ckpt = out_dir / CHECKPOINT_NAME
    data = build_training_data(index, ledger, k=cfg.k_retrieved, weighting=cfg.weighting)
    held = split_objects(data.object_ids, cfg.val_fraction, cfg.split_seed)
    is_val = np.array([o in held for o in data.object_ids])
    tr_rows, va_rows = np.flatnonzero(~is_val), np.flatnonzero(is_val)
    tg = selector_targets(data.rates, cfg)
    data_meta = {"fingerprint": data.fingerprint(), "n_train": int(len(tr_rows)), "n_val": int(len(va_rows)),
                 "val_objects": sorted(held), "type_ids": list(data.type_ids), "feature_dim": int(data.features.shape[1])}  # fmt: skip

    torch.manual_seed(cfg.seed)
    net = TypeSelectorNet(cfg, data.features.shape[1], data.type_ids)
    net.set_normalisation(data.features[tr_rows], data.rates[tr_rows])
    net.to(cfg.device)  # a no-op on the CPU; batches follow (`_tensors`)
    net.train()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(cfg.max_iter, 1), eta_min=cfg.lr_min)
    step, history, elapsed = 0, [], 0.0
    if ckpt.exists():
        state = selector_state(ckpt)
        if state["config_hash"] != config_hash(cfg):
            raise ValueError(f"{ckpt} was trained with another selector config ({state['config_hash']} != "
                             f"{config_hash(cfg)}); use another out_dir")  # fmt: skip
        if state["data"]["fingerprint"] != data_meta["fingerprint"]:
            raise ValueError(f"{ckpt} was trained on other data (fingerprint {state['data']['fingerprint']} != "
                             f"{data_meta['fingerprint']}); use another out_dir")  # fmt: skip
        net.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        torch.set_rng_state(state["torch_rng"])
        step, history, elapsed = int(state["step"]), list(state["history"]), float(state["elapsed_s"])

    title = f"DAS selector ({cfg.kind}, head 1 {cfg.head1_targets}) {config_hash(cfg)}"

    def save() -> Path:
        state = {"kind": CHECKPOINT_KIND, "version": CHECKPOINT_VERSION, "config": cfg.model_dump(mode="json"),
                 "config_hash": config_hash(cfg), "data": data_meta, "type_ids": list(net.type_ids),
                 "feature_dim": net.feature_dim, "model": net.state_dict(), "optimizer": opt.state_dict(),
                 "scheduler": sched.state_dict(), "torch_rng": torch.get_rng_state(), "step": step,
                 "finished": step >= cfg.max_iter, "history": history, "elapsed_s": elapsed}  # fmt: skip
        with atomic_path(ckpt) as tmp:
            torch.save(state, tmp)
        _write_curves(history, out_dir, title)
        return ckpt

    write_text(cfg.model_dump_json(indent=2), out_dir / "selector_config.json")
    if step >= cfg.max_iter:
        return ckpt
    all_rows = {k: v.to(cfg.device) for k, v in _tensors(data, tg).items()}
    val_batch = _take(all_rows, va_rows) if len(va_rows) else None
    end = cfg.max_iter if stop_after is None else min(cfg.max_iter, int(stop_after))
    while step < end:
        t0 = time.perf_counter()
        rng = np.random.default_rng([cfg.seed, 0, step])
        batch = _take(all_rows, tr_rows[rng.integers(len(tr_rows), size=cfg.batch_size)])
        lr = float(opt.param_groups[0]["lr"])
        loss, parts = _loss(net, cfg, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = float(torch.nn.utils.clip_grad_norm_(net.parameters(), cfg.grad_clip))
        opt.step()
        sched.step()
        elapsed += time.perf_counter() - t0
        history.append({"step": step, "split": "train", "loss": float(loss.detach()), "lr": lr, "grad_norm": grad_norm,
                        "time_s": elapsed, **{k: float(v.detach()) for k, v in parts.items()}})  # fmt: skip
        step += 1
        if val_batch is not None and (step % cfg.val_every == 0 or step == cfg.max_iter):
            net.eval()
            with torch.no_grad():
                vloss, vparts = _loss(net, cfg, val_batch)
            net.train()
            history.append({"step": step, "split": "val", "loss": float(vloss), "lr": lr, "time_s": elapsed,
                            **{k: float(v) for k, v in vparts.items()}})  # fmt: skip
        if step % cfg.ckpt_every == 0 and step < end:
            save()
    return save()


def load_selector(path: str | os.PathLike) -> TypeSelectorNet:
    """The trained selector (eval mode) of a `train_selector` checkpoint; ``.cfg``, ``.type_ids``."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"DAS selector checkpoint {path} does not exist")
    state = selector_state(path)
    return selector_from_parts(state["config"], state["feature_dim"], state["type_ids"], state["model"])


def selector_from_parts(config: dict, feature_dim: int, type_ids, weights: dict) -> TypeSelectorNet:
    """The selector (eval mode) from its JSON config, feature size, type axis and weights: what a
    checkpoint holds, and what a model bundle (`ragrasp.inference.bundle`) stores as JSON + safetensors."""
    net = TypeSelectorNet(SelectorConfig.model_validate(config), int(feature_dim), tuple(int(t) for t in type_ids))
    net.load_state_dict(weights)  # on the CPU wherever it trained: selecting is a few small matmuls
    net.eval()
    return net
