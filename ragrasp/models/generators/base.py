"""The generator interface shared by every grasp generator (nflow, the diffusion baseline, ...).

A generator is an ``nn.Module`` holding the object encoder, the grasp-type embedding and the pose
heads (`GraspGenerator`); a subclass adds the model of the **squeeze wrist pose** (R_s, t_s) and
implements `loss` and `sample_context`. Conditioning is c = [f(points), E(type)]
(`GraspGenerator.context`); `condition` binds one conditioning and returns a distribution-like
`Conditioned` (``sample``, and for generators with an exact inverse ``log_prob`` / ``latents`` /
``decode``), so code built on top (RAGrasp's Stage III) depends only on this module.

Also here, because every kind needs them: `GraspBatch` (a training batch), `GraspSamples` (the
result of sampling), `topk` (the spec's "keep the ``keep`` most likely of ``n``" rule, §3.7) and
`draw_per_row` (base noise / latents where a list of generators gives every object its own stream,
so an object's samples do not depend on which other objects share the batch).

Must not import a concrete generator (``nflow``, ``diffusion``) nor the training loop.
"""

from __future__ import annotations

import abc
import copy
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, NamedTuple, TypeVar

import numpy as np
import torch
from torch import Tensor, nn

from ragrasp.models.generators.config import GeneratorConfig
from ragrasp.models.nets.encoder import ObjectEncoder
from ragrasp.models.nets.flow import GraspTypeEmbedding
from ragrasp.models.nets.heads import HeadLosses, PoseHeads, pose_to_rt

__all__ = [
    "Conditioned",
    "GraspBatch",
    "GraspGenerator",
    "GraspSamples",
    "Generators",
    "align",
    "draw_per_row",
    "topk",
]

Generators = torch.Generator | list[torch.Generator] | None
T = TypeVar("T")


class GraspBatch(NamedTuple):
    """A training batch: points (B, N, 3) float32, poses (B, 29) float32, type_id (B,) int64."""

    points: Tensor
    pregrasp: Tensor
    grasp: Tensor
    squeeze: Tensor
    type_id: Tensor


@dataclass
class GraspSamples:
    """Generated grasps: poses (..., 29) float64, log_prob (...) (the flow's log p of (R_s, t_s),
    w.r.t. normalised Haar x Lebesgue [m]; for the diffusion baseline the ODE log-density of its
    standardised 12-vector), and (nflow only) the latents (..., 3, 3) / (..., 3) they came from."""

    pregrasp: Tensor
    grasp: Tensor
    squeeze: Tensor
    log_prob: Tensor
    latent_rot: Tensor | None = None
    latent_trans: Tensor | None = None

    @property
    def shape(self) -> torch.Size:
        return self.log_prob.shape

    def numpy(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name).detach().cpu().numpy() for f in fields(self) if getattr(self, f.name) is not None}


def align(context: Tensor, batch_ndim: int) -> Tensor:
    """Insert singleton axes before the feature axis so context (*c, D) broadcasts over batch_ndim dims."""
    while context.dim() - 1 < batch_ndim:
        context = context.unsqueeze(-2)
    return context


def draw_per_row(draw: Callable[[tuple[int, ...], torch.Generator | None], T], n: int, batch: tuple[int, ...],
                 generator: Generators) -> T:  # fmt: skip
    """``draw((n, *batch), generator)`` -- a tensor or a tuple of tensors with the sample axis first.

    With a list of generators, row b of the first batch axis comes from generator b alone
    (``draw((n, *batch[1:]), g_b)``, stacked on axis 1)."""
    if not isinstance(generator, (list, tuple)):
        return draw((n,) + tuple(batch), generator)
    if not batch or len(generator) != batch[0]:
        raise ValueError(f"{len(generator)} generators for {batch[0] if batch else 0} rows")
    parts = [draw((n,) + tuple(batch[1:]), g) for g in generator]
    if isinstance(parts[0], Tensor):
        return torch.stack(parts, 1)
    return type(parts[0])(*(torch.stack(xs, 1) for xs in zip(*parts)))


def topk(log_prob: Tensor, keep: int, *tensors: Tensor) -> tuple[Tensor, list[Tensor]]:
    """Top-`keep` along axis 0 of log_prob (n, *batch) (NaN ranks last); returns values and gathered
    tensors with the sample axis moved to the end of the batch axes: (*batch, keep, ...)."""
    n = log_prob.shape[0]
    if not 1 <= keep <= n:
        raise ValueError(f"keep must be in [1, {n}], got {keep}")
    lp = torch.nan_to_num(log_prob, nan=-torch.inf)
    values, idx = lp.topk(keep, dim=0)  # sorted, highest first
    out = []
    for x in tensors:
        extra = x.dim() - lp.dim()
        ix = idx.reshape(idx.shape + (1,) * extra).expand((keep,) + x.shape[1:])
        out.append(torch.gather(x, 0, ix).movedim(0, lp.dim() - 1))
    return values.movedim(0, -1), out


class GraspGenerator(nn.Module, abc.ABC):
    """Encoder + type embedding + heads; subclasses add the squeeze-wrist-pose model.

    Subclasses implement `loss` (training) and `sample_context` (sampling under a computed
    context); generators with an exact inverse also override `log_prob_context`,
    `latents_context` and `decode_context` (``has_inverse = True``).
    """

    kind: str = ""
    has_inverse: bool = False

    def __init__(self, cfg: GeneratorConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = ObjectEncoder(cfg.encoder_config())
        self.type_embedding = GraspTypeEmbedding(cfg.n_types, cfg.type_dim, cfg.type_disabled)
        self.heads = PoseHeads(self.context_dim, cfg.head_hidden, cfg.head_blocks, cfg.head_frame,
                               smooth_l1_beta=cfg.smooth_l1_beta, clamp_joints=cfg.clamp_joints)  # fmt: skip
        self.completion: nn.Module | None = None
        self._exact_cache: tuple[tuple, nn.Module] | None = None

    # ------------------------------------------------------------------ what a kind implements

    @abc.abstractmethod
    def loss(self, batch: GraspBatch, generator: torch.Generator | None = None) -> tuple[Tensor, dict[str, Tensor]]:
        """(total loss, named parts) of a training batch; random draws come from ``generator``."""

    @abc.abstractmethod
    def sample_context(self, ctx: Tensor, n: int, keep: int, generator: Generators = None) -> GraspSamples:
        """``n`` candidates per context row (ctx (*batch, D)), the ``keep`` most likely: (*batch, keep, 29)."""

    def log_prob_context(self, ctx: Tensor, R_s: Tensor, t_s: Tensor) -> Tensor:
        raise NotImplementedError(f"the {self.kind} generator has no density of given grasps")

    def latents_context(self, ctx: Tensor, R_s: Tensor, t_s: Tensor):
        raise NotImplementedError(f"the {self.kind} generator has no exact inverse (latents)")

    def decode_context(self, ctx: Tensor, latents) -> GraspSamples:
        raise NotImplementedError(f"the {self.kind} generator has no exact inverse (decode)")

    # ------------------------------------------------------------------ conditioning

    @property
    def context_dim(self) -> int:
        return self.encoder.out_dim + self.cfg.type_dim

    @property
    def dtype(self) -> torch.dtype:
        return self.type_embedding.embedding.weight.dtype

    @property
    def device(self) -> torch.device:
        return self.type_embedding.embedding.weight.device

    def set_completion(self, net: nn.Module | None) -> None:
        """Attach a (frozen) completion network; `context(..., complete=True)` then completes clouds."""
        if net is not None:
            net = copy.deepcopy(net).to(self.device, self.dtype).eval()
            for p in net.parameters():
                p.requires_grad_(False)
        self.completion = net

    def train(self, mode: bool = True):
        super().train(mode)
        if self.completion is not None:
            self.completion.eval()
        return self

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]

    def prepare_points(self, points, complete: bool = False) -> Tensor:
        """points (B, N, 3) as a tensor of the model's dtype; completed first when ``complete``."""
        pts = torch.as_tensor(np.asarray(points) if not isinstance(points, Tensor) else points)
        pts = pts.to(self.device, self.dtype)
        if pts.dim() != 3 or pts.shape[-1] != 3:
            raise ValueError(f"points must have shape (B, N, 3), got {tuple(pts.shape)}")
        if complete:
            if self.completion is None:
                raise ValueError("complete=True but the model has no completion network (set_completion)")
            with torch.no_grad():
                pts = self.completion(pts).dense
        return pts

    def context(self, points, type_ids, *, complete: bool = False) -> Tensor:
        """c = [f(points), E(type)]: points (B, N, 3), type_ids (B,) -> (B, D) or (B, T) -> (B, T, D)."""
        feat = self.encoder(self.prepare_points(points, complete))
        tid = torch.as_tensor(type_ids, dtype=torch.long, device=self.device)
        if tid.dim() == 0:
            tid = tid.expand(feat.shape[0])
        if tid.shape[0] != feat.shape[0] or tid.dim() > 2:
            raise ValueError(f"type_ids must be (B,) or (B, T) with B = {feat.shape[0]}, got {tuple(tid.shape)}")
        emb = self.type_embedding(tid).to(feat.dtype)
        if tid.dim() == 2:
            feat = feat[:, None, :].expand(-1, tid.shape[1], -1)
        return torch.cat((feat, emb), dim=-1)

    def condition(self, points, type_ids, *, complete: bool = False, exact: bool = False) -> "Conditioned":
        """The generator's distribution under one conditioning (see `Conditioned`); ``exact``: on
        the float64 copy (`exact_copy`), as `latents_of` / `decode` use."""
        model = self.exact_copy() if exact else self
        with torch.no_grad():
            ctx = model.context(points, type_ids, complete=complete)
        return Conditioned(model, ctx)

    # ------------------------------------------------------------------ shared pieces

    def head_loss(self, context: Tensor, batch: GraspBatch, R_s: Tensor | None = None,
                  t_s: Tensor | None = None) -> HeadLosses:  # fmt: skip
        """Teacher-forced SmoothL1 losses of the heads; (R_s, t_s) of ``batch.squeeze`` unless given."""
        if R_s is None or t_s is None:
            R_s, t_s, _ = pose_to_rt(batch.squeeze.to(context.dtype))
        return self.heads.loss(context, R_s, t_s, batch.pregrasp.to(context.dtype), batch.grasp.to(context.dtype),
                               batch.squeeze.to(context.dtype))  # fmt: skip

    def complete_grasps(self, context: Tensor, R_s: Tensor, t_s: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Heads on generated squeeze wrist poses (..., 3, 3), (..., 3): (pregrasp, grasp, squeeze) (..., 29)."""
        return self.heads.predict(align(context, R_s.dim() - 2), R_s, t_s)

    @torch.no_grad()
    def sample(self, points, type_ids, n: int = 100, keep: int = 10, *, generator: Generators = None,
               complete: bool = False) -> GraspSamples:  # fmt: skip
        """``n`` candidates per (object, type) row, the ``keep`` of highest log-likelihood.

        points (B, N, 3), type_ids (B,) or (B, T) -> GraspSamples with poses (B, [T,] keep, 29), sorted
        by decreasing log_prob. ``generator``: one torch.Generator, or a list of B (one per object,
        so an object's samples do not depend on which other objects share the batch).
        """
        was_training = self.training
        self.eval()
        try:
            return self.sample_context(self.context(points, type_ids, complete=complete), n, keep, generator)
        finally:
            self.train(was_training)

    # ------------------------------------------------------------------ exact float64 copy

    def _fingerprint(self) -> tuple:
        return tuple((id(t), t._version, t.dtype) for t in list(self.parameters()) + list(self.buffers()))

    def exact_copy(self) -> "GraspGenerator":
        """A float64, eval-mode deep copy, cached until any parameter or buffer of self changes."""
        key = self._fingerprint()
        if self._exact_cache is not None and self._exact_cache[0] == key:
            return self._exact_cache[1]
        cache, self._exact_cache = self._exact_cache, None
        try:
            model = copy.deepcopy(self)
        finally:
            self._exact_cache = cache
        model = model.double().eval()
        self._exact_cache = (key, model)
        return model

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_exact_cache"] = None
        return state


def _tensor(x: Any, dtype: torch.dtype, device: torch.device | None = None) -> Tensor:
    return torch.as_tensor(np.asarray(x) if not isinstance(x, Tensor) else x, dtype=dtype, device=device)


class Conditioned:
    """A generator bound to one conditioning (context (B, [T,] D)): a distribution over grasps.

    ``sample(n, keep)`` as `GraspGenerator.sample`; ``log_prob(R_s, t_s)`` the density of given
    squeeze wrist poses (B, ..., 3, 3), (B, ..., 3); ``latents(grasps)`` / ``decode(latents)`` the
    exact inverse pair (nflow). Grasps are squeeze 29-vectors (B, ..., 29) or a tuple (R, t).
    """

    def __init__(self, model: GraspGenerator, context: Tensor):
        self.model, self.context = model, context

    @property
    def has_inverse(self) -> bool:
        return self.model.has_inverse

    def _rt(self, grasps) -> tuple[Tensor, Tensor]:
        if isinstance(grasps, (tuple, list)):
            dt, dev = self.context.dtype, self.context.device
            return _tensor(grasps[0], dt, dev), _tensor(grasps[1], dt, dev)
        R, t, _ = pose_to_rt(_tensor(grasps, self.context.dtype, self.context.device))
        return R, t

    @torch.no_grad()
    def sample(self, n: int = 100, keep: int = 10, generator: Generators = None) -> GraspSamples:
        return self.model.sample_context(self.context, n, keep, generator)

    def log_prob(self, grasps) -> Tensor:
        R, t = self._rt(grasps)
        return self.model.log_prob_context(self.context, R, t)

    @torch.no_grad()
    def latents(self, grasps):
        R, t = self._rt(grasps)
        return self.model.latents_context(self.context, R, t)

    @torch.no_grad()
    def decode(self, latents) -> GraspSamples:
        return self.model.decode_context(self.context, latents)
