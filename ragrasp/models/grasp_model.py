"""The full nflow grasp model (DexLearn "nflow", spec ``learning_models.md`` §3) and shared pieces.

    points (B, N, 3) --[optional frozen CompletionNet]--> ObjectEncoder --> f (B, F)
    type id          --> GraspTypeEmbedding                              --> e (B, E)
    c = [f, e]  (B, D = F + E)
    flow:  p(R_s, t_s | c) on SO(3) x R^3   -- the squeeze wrist pose (ConditionalSO3R3Flow)
    heads: [c, vec R_s, t_s] -> pre-grasp / grasp wrist poses + joints of all three poses (PoseHeads)

Loss = mean clamped NLL of (R_s, t_s) (entries > ``nll_clamp`` replaced by the constant, NaN rows
set to 0, as DexLearn) + SmoothL1 trans + rot + joint of the heads (teacher-forced on the true
squeeze pose). The encoder is trained end to end with the flow and heads (no stop-gradient).

Sampling (`GraspFlowModel.sample`): for every (object, type) row draw ``n`` latents (Haar rotation,
N(0, I) translation), push them through the exact inverse of the flow, keep the ``keep`` samples of
highest flow log-likelihood (the log p of (R_s, t_s) only, spec §3.7), then run the heads on the
kept ones. Batched over objects and types; the context-only parts run once per row.

Re-conditioning (RAGrasp eq. 12-13): `latents_of` maps given squeeze wrist poses to their exact
latents under one object's conditioning, `decode` maps latents to full grasps under another's.
Both run on a float64 deep copy of the whole model (encoder included, so the context is float64
too), cached until a parameter changes; a round trip with the same conditioning reproduces the
pose to < 1e-10 rad / 1e-12 m (measured on flows perturbed far from the identity; the float32
sampling path alone is far less exact, see `ragrasp.models.flow.conditional_flow`). "Base" nflow, the paper's baseline, is `sample` on raw partial views
(``complete=False``) with random latents.

Frames: points and poses in the object frame (the object's AABB centre at the origin), metres, not
centred (DexLearn floating scenes). Pose vectors are ragrasp's 29-vectors [wrist xyz, quat wxyz, 22
joints]; returned poses are float64 with unit, w >= 0 quaternions and joints inside the limits.
"""

from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, fields
from typing import Any, Literal, NamedTuple

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, field_validator
from torch import Tensor, nn

from ragrasp.models.encoder import EncoderConfig, ObjectEncoder
from ragrasp.models.flow import ConditionalSO3R3Flow, FlowLatent, GraspTypeEmbedding
from ragrasp.models.heads import HeadLosses, PoseHeads, pose_to_rt

__all__ = [
    "GraspBatch",
    "GraspFlowModel",
    "GraspModelBase",
    "GraspModelConfig",
    "GraspSamples",
    "build_model",
]

Generators = torch.Generator | list[torch.Generator] | None


class GraspModelConfig(BaseModel):
    """Architecture and loss settings of the nflow model and the diffusion baseline.

    encoder: keyword arguments of `ragrasp.models.encoder.EncoderConfig` (empty: its defaults).
    Flow: ``flow_layers`` (A, M) pairs with ``flow_K`` Moebius components and conditioner MLPs of
    width ``flow_hidden`` (spec: 24, 32, 64). Heads: `PoseHeads` with ``head_hidden`` (spec 64).
    Diffusion (``kind="diffusion"``): ``diffusion_train_steps`` T (128), ``diffusion_sample_steps``
    Euler steps (10), denoiser widths ``diffusion_hidden`` (512, 256), normaliser frozen after
    ``diffusion_norm_batches`` training batches (2000).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    kind: Literal["nflow", "diffusion"] = "nflow"
    encoder: dict[str, Any] = Field(default_factory=dict)
    n_types: int = Field(40, ge=1)
    type_dim: int = Field(128, ge=1)
    type_disabled: bool = False
    flow_layers: int = Field(24, ge=1)
    flow_K: int = Field(32, ge=1)
    flow_hidden: int = Field(64, ge=1)
    flow_blocks: int = Field(2, ge=0)
    flow_context_embed_dim: int | None = None
    flow_n_bisect: int = Field(12, ge=1)
    flow_n_newton: int = Field(4, ge=0)
    nll_clamp: float = 20.0
    head_hidden: int = Field(64, ge=1)
    head_blocks: int = Field(2, ge=0)
    head_frame: Literal["squeeze", "world"] = "squeeze"
    smooth_l1_beta: float = Field(1.0, gt=0)
    clamp_joints: bool = True
    diffusion_train_steps: int = Field(128, ge=2)
    diffusion_sample_steps: int = Field(10, ge=1)
    diffusion_hidden: tuple[int, ...] = (512, 256)
    diffusion_norm_batches: int = Field(2000, ge=0)

    @field_validator("encoder")
    @classmethod
    def _tuples(cls, v: dict[str, Any]) -> dict[str, Any]:
        """Lists (from JSON / YAML) become tuples, so a config equals its JSON round trip."""
        return {k: tuple(x) if isinstance(x, list) else x for k, x in v.items()}

    def encoder_config(self) -> EncoderConfig:
        known = {f.name for f in fields(EncoderConfig)}
        unknown = sorted(set(self.encoder) - known)
        if unknown:
            raise ValueError(f"unknown encoder setting(s) {unknown}; EncoderConfig has {sorted(known)}")
        return EncoderConfig(**self.encoder)

    def version_hash(self) -> str:
        blob = json.dumps(self.model_dump(mode="json"), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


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


def _align(context: Tensor, batch_ndim: int) -> Tensor:
    """Insert singleton axes before the feature axis so context (*c, D) broadcasts over batch_ndim dims."""
    while context.dim() - 1 < batch_ndim:
        context = context.unsqueeze(-2)
    return context


class GraspModelBase(nn.Module):
    """Encoder + type embedding + heads, shared by the nflow model and the diffusion baseline."""

    def __init__(self, cfg: GraspModelConfig):
        super().__init__()
        self.cfg = cfg
        self.encoder = ObjectEncoder(cfg.encoder_config())
        self.type_embedding = GraspTypeEmbedding(cfg.n_types, cfg.type_dim, cfg.type_disabled)
        self.heads = PoseHeads(self.context_dim, cfg.head_hidden, cfg.head_blocks, cfg.head_frame,
                               smooth_l1_beta=cfg.smooth_l1_beta, clamp_joints=cfg.clamp_joints)  # fmt: skip
        self.completion: nn.Module | None = None
        self._exact_cache: tuple[tuple, nn.Module] | None = None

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

    def head_loss(self, context: Tensor, batch: GraspBatch) -> HeadLosses:
        R_s, t_s, _ = pose_to_rt(batch.squeeze.to(context.dtype))
        return self.heads.loss(context, R_s, t_s, batch.pregrasp.to(context.dtype), batch.grasp.to(context.dtype),
                               batch.squeeze.to(context.dtype))  # fmt: skip

    def complete_grasps(self, context: Tensor, R_s: Tensor, t_s: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Heads on generated squeeze wrist poses (..., 3, 3), (..., 3): (pregrasp, grasp, squeeze) (..., 29)."""
        return self.heads.predict(_align(context, R_s.dim() - 2), R_s, t_s)

    # ------------------------------------------------------------------ exact float64 copy

    def _fingerprint(self) -> tuple:
        return tuple((id(t), t._version, t.dtype) for t in list(self.parameters()) + list(self.buffers()))

    def exact_copy(self) -> "GraspModelBase":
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


def _draw_latents(flow: ConditionalSO3R3Flow, n: int, batch: tuple[int, ...], generator: Generators) -> FlowLatent:
    """Base samples (n, *batch); a list of generators draws row b of the first batch axis from generator b."""
    if not isinstance(generator, (list, tuple)):
        return flow.sample_latent((n,) + tuple(batch), generator)
    if len(generator) != batch[0]:
        raise ValueError(f"{len(generator)} generators for {batch[0]} rows")
    parts = [flow.sample_latent((n,) + tuple(batch[1:]), g) for g in generator]
    return FlowLatent(torch.stack([p.rot for p in parts], 1), torch.stack([p.trans for p in parts], 1))


def _topk(log_prob: Tensor, keep: int, *tensors: Tensor) -> tuple[Tensor, list[Tensor]]:
    """Top-`keep` along axis 0 of log_prob (n, *batch); returns values and gathered tensors with the
    sample axis moved to the end of the batch axes: (*batch, keep, ...)."""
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


class GraspFlowModel(GraspModelBase):
    """Encoder + type embedding + conditional Moebius flow on the squeeze wrist pose + heads."""

    def __init__(self, cfg: GraspModelConfig | None = None):
        cfg = cfg or GraspModelConfig()
        if cfg.kind != "nflow":
            raise ValueError(f"GraspFlowModel needs kind='nflow', got {cfg.kind!r} (use build_model)")
        super().__init__(cfg)
        self.flow = ConditionalSO3R3Flow(
            self.context_dim, cfg.flow_layers, cfg.flow_K, cfg.flow_hidden, cfg.flow_blocks,
            context_embed_dim=cfg.flow_context_embed_dim, n_bisect=cfg.flow_n_bisect, n_newton=cfg.flow_n_newton,
        )  # fmt: skip

    # ------------------------------------------------------------------ densities and loss

    def log_prob(self, points, type_ids, R_s: Tensor, t_s: Tensor, *, complete: bool = False) -> Tensor:
        """log p(R_s, t_s | object, type): R_s (B, ..., 3, 3), t_s (B, ..., 3) -> (B, ...)."""
        ctx = self.context(points, type_ids, complete=complete)
        R_s = torch.as_tensor(R_s, dtype=ctx.dtype, device=ctx.device)
        return self.flow.log_prob(R_s, torch.as_tensor(t_s, dtype=ctx.dtype), _align(ctx, R_s.dim() - 2))

    def loss(self, batch: GraspBatch, generator: torch.Generator | None = None) -> tuple[Tensor, dict[str, Tensor]]:
        """(total loss, parts {nll, trans, rot, joint}); ``generator`` is unused (interface of the baseline)."""
        ctx = self.context(batch.points, batch.type_id, complete=self.completion is not None)
        R_s, t_s, _ = pose_to_rt(batch.squeeze.to(ctx.dtype))
        nll = -self.flow.log_prob(R_s, t_s, ctx)
        nll = torch.where(torch.isfinite(nll), nll, torch.zeros_like(nll))
        nll = torch.where(nll > self.cfg.nll_clamp, torch.full_like(nll, self.cfg.nll_clamp), nll)
        heads = self.heads.loss(ctx, R_s, t_s, batch.pregrasp.to(ctx.dtype), batch.grasp.to(ctx.dtype),
                                batch.squeeze.to(ctx.dtype))  # fmt: skip
        nll = nll.mean()
        total = nll + heads.trans + heads.rot + heads.joint
        return total, {"nll": nll, "trans": heads.trans, "rot": heads.rot, "joint": heads.joint}

    # ------------------------------------------------------------------ sampling

    @torch.no_grad()
    def sample(
        self,
        points,
        type_ids,
        n: int = 100,
        keep: int = 10,
        *,
        generator: Generators = None,
        complete: bool = False,
    ) -> GraspSamples:
        """``n`` candidates per (object, type) row, the ``keep`` of highest flow log-likelihood.

        points (B, N, 3), type_ids (B,) or (B, T) -> GraspSamples with poses (B, [T,] keep, 29), sorted
        by decreasing log_prob. ``generator``: one torch.Generator, or a list of B (one per object,
        so an object's samples do not depend on which other objects share the batch).
        """
        was_training = self.training
        self.eval()
        try:
            ctx = self.context(points, type_ids, complete=complete)
            batch = tuple(ctx.shape[:-1])
            latent = _draw_latents(self.flow, n, batch, generator)
            R, t, lp = self.flow.from_latent(latent, ctx, return_log_prob=True)
            lp, (R, t, zr, zt) = _topk(lp, keep, R, t, latent.rot, latent.trans)
            pre, grasp, sq = self.complete_grasps(ctx, R, t)
            return GraspSamples(pre, grasp, sq, lp.to(torch.float64), zr, zt)
        finally:
            self.train(was_training)

    # ------------------------------------------------------------------ re-conditioning (exact)

    @torch.no_grad()
    def latents_of(self, grasps, points, type_ids, *, complete: bool = False) -> FlowLatent:
        """Exact float64 latents of given squeeze wrist poses under (points, type) conditioning.

        grasps: squeeze 29-vectors (B, ..., 29) or a tuple (R (B, ..., 3, 3), t (B, ..., 3)); only the
        wrist pose is used. points (B, N, 3), type_ids (B,). Returns FlowLatent (B, ..., 3, 3), (B, ..., 3).
        """
        model = self.exact_copy()
        if isinstance(grasps, (tuple, list)):
            R, t = (torch.as_tensor(np.asarray(x) if not isinstance(x, Tensor) else x, dtype=torch.float64) for x in grasps)
        else:
            g = torch.as_tensor(np.asarray(grasps) if not isinstance(grasps, Tensor) else grasps, dtype=torch.float64)
            R, t, _ = pose_to_rt(g)
        ctx = model.context(points, type_ids, complete=complete)
        return model.flow.forward_to_latent(R, t, _align(ctx, R.dim() - 2))

    @torch.no_grad()
    def decode(self, latents: FlowLatent | tuple[Tensor, Tensor], points, type_ids, *, complete: bool = False) -> GraspSamples:
        """Full grasps (float64) from latents (B, ..., 3, 3), (B, ..., 3) under (points, type) conditioning,
        via the exact inverse of the flow, no ranking: poses (B, ..., 29), log_prob (B, ...)."""
        model = self.exact_copy()
        zr = torch.as_tensor(latents[0], dtype=torch.float64)
        zt = torch.as_tensor(latents[1], dtype=torch.float64)
        ctx = model.context(points, type_ids, complete=complete)
        ctx = _align(ctx, zr.dim() - 2)
        R, t, lp = model.flow.from_latent((zr, zt), ctx, return_log_prob=True)
        pre, grasp, sq = model.complete_grasps(ctx, R, t)
        return GraspSamples(pre, grasp, sq, lp, zr, zt)


def build_model(cfg: GraspModelConfig) -> GraspModelBase:
    """The model of ``cfg.kind``: GraspFlowModel ("nflow") or GraspDiffusionModel ("diffusion")."""
    if cfg.kind == "diffusion":
        from ragrasp.models.diffusion import GraspDiffusionModel

        return GraspDiffusionModel(cfg)
    return GraspFlowModel(cfg)
