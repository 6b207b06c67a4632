"""The nflow grasp generator (DexLearn "nflow", spec ``learning_models.md`` §3).

    points (B, N, 3) --[optional frozen CompletionNet]--> ObjectEncoder --> f (B, F)
    type id          --> GraspTypeEmbedding                              --> e (B, E)
    c = [f, e]  (B, D = F + E)
    flow:  p(R_s, t_s | c) on SO(3) x R^3   -- the squeeze wrist pose (ConditionalSO3R3Flow)
    heads: [c, vec R_s, t_s] -> pre-grasp / grasp wrist poses + joints of all three poses (PoseHeads)

Loss = mean clamped NLL of (R_s, t_s) (entries > ``nll_clamp`` replaced by the constant, NaN rows
set to 0, as DexLearn) + SmoothL1 trans + rot + joint of the heads (teacher-forced on the true
squeeze pose). The encoder is trained end to end with the flow and heads (no stop-gradient).

Sampling (`sample`): for every (object, type) row draw ``n`` latents (Haar rotation, N(0, I)
translation), push them through the inverse of the flow, keep the ``keep`` samples of highest flow
log-likelihood (the log p of (R_s, t_s) only, spec §3.7), then run the heads on the kept ones.
Batched over objects and types; the context-only parts run once per row.

Re-conditioning (RAGrasp eq. 12-13): `latents_of` maps given squeeze wrist poses to their exact
latents under one object's conditioning, `decode` maps latents to full grasps under another's.
Both run on a float64 deep copy of the whole model (encoder included, so the context is float64
too), cached until a parameter changes. Every Moebius inverse is solved to a checked tolerance
(`ragrasp.models.nets.flow.transforms.MobiusCoupling`: the last Newton correction of every angle
below 1e-12 rad in float64, 2e-5 rad in float32, or the call fails); the sampler benchmark
(`python -m ragrasp.bench.sampler`) measures the round trip on a trained model. "Base" nflow, the
paper's baseline, is `sample` on raw partial views (``complete=False``) with random latents.

Frames: points and poses in the object frame (the object's AABB centre at the origin), metres, not
centred (DexLearn floating scenes). Pose vectors are ragrasp's 29-vectors [wrist xyz, quat wxyz, 22
joints]; returned poses are float64 with unit, w >= 0 quaternions and joints inside the limits.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor

from ragrasp.models.generators.base import GraspBatch, GraspGenerator, GraspSamples, Generators, align, draw_per_row, topk
from ragrasp.models.generators.config import NFlowConfig, model_config
from ragrasp.models.nets.flow import ConditionalSO3R3Flow, FlowLatent
from ragrasp.models.nets.heads import pose_to_rt

__all__ = ["GraspFlowModel"]


class GraspFlowModel(GraspGenerator):
    """Encoder + type embedding + conditional Moebius flow on the squeeze wrist pose + heads."""

    kind = "nflow"
    has_inverse = True

    def __init__(self, cfg: NFlowConfig | None = None):
        cfg = cfg or NFlowConfig()
        if cfg.kind != "nflow":
            raise ValueError(f"GraspFlowModel needs kind='nflow', got {cfg.kind!r} (use build_model)")
        cfg = model_config(cfg)
        super().__init__(cfg)
        self.flow = ConditionalSO3R3Flow(
            self.context_dim, cfg.flow_layers, cfg.flow_K, cfg.flow_hidden, cfg.flow_blocks,
            context_embed_dim=cfg.flow_context_embed_dim, n_bisect=cfg.flow_n_bisect, n_newton=cfg.flow_n_newton,
            inverse_tol=cfg.flow_inverse_tol,
        )  # fmt: skip

    # ------------------------------------------------------------------ densities and loss

    def log_prob_context(self, ctx: Tensor, R_s: Tensor, t_s: Tensor) -> Tensor:
        R_s = torch.as_tensor(R_s, dtype=ctx.dtype, device=ctx.device)
        return self.flow.log_prob(R_s, torch.as_tensor(t_s, dtype=ctx.dtype, device=ctx.device), align(ctx, R_s.dim() - 2))

    def log_prob(self, points, type_ids, R_s: Tensor, t_s: Tensor, *, complete: bool = False) -> Tensor:
        """log p(R_s, t_s | object, type): R_s (B, ..., 3, 3), t_s (B, ..., 3) -> (B, ...)."""
        return self.log_prob_context(self.context(points, type_ids, complete=complete), R_s, t_s)

    def loss(self, batch: GraspBatch, generator: torch.Generator | None = None) -> tuple[Tensor, dict[str, Tensor]]:
        """(total loss, parts {nll, trans, rot, joint}); ``generator`` is unused (interface of the baseline)."""
        ctx = self.context(batch.points, batch.type_id, complete=self.completion is not None)
        R_s, t_s, _ = pose_to_rt(batch.squeeze.to(ctx.dtype))
        nll = -self.flow.log_prob(R_s, t_s, ctx)
        nll = torch.where(torch.isfinite(nll), nll, torch.zeros_like(nll))
        nll = torch.where(nll > self.cfg.nll_clamp, torch.full_like(nll, self.cfg.nll_clamp), nll)
        heads = self.head_loss(ctx, batch, R_s, t_s)
        nll = nll.mean()
        total = nll + heads.trans + heads.rot + heads.joint
        return total, {"nll": nll, "trans": heads.trans, "rot": heads.rot, "joint": heads.joint}

    # ------------------------------------------------------------------ sampling

    def sample_context(self, ctx: Tensor, n: int, keep: int, generator: Generators = None) -> GraspSamples:
        latent = draw_per_row(self.flow.sample_latent, n, tuple(ctx.shape[:-1]), generator)
        R, t, lp = self.flow.from_latent(latent, ctx, return_log_prob=True)
        lp, (R, t, zr, zt) = topk(lp, keep, R, t, latent.rot, latent.trans)
        pre, grasp, sq = self.complete_grasps(ctx, R, t)
        return GraspSamples(pre, grasp, sq, lp.to(torch.float64), zr, zt)

    # ------------------------------------------------------------------ re-conditioning (exact)

    def latents_context(self, ctx: Tensor, R_s: Tensor, t_s: Tensor) -> FlowLatent:
        return self.flow.forward_to_latent(R_s, t_s, align(ctx, R_s.dim() - 2))

    def decode_context(self, ctx: Tensor, latents: FlowLatent | tuple[Tensor, Tensor]) -> GraspSamples:
        zr = torch.as_tensor(latents[0], dtype=ctx.dtype, device=ctx.device)
        zt = torch.as_tensor(latents[1], dtype=ctx.dtype, device=ctx.device)
        ctx = align(ctx, zr.dim() - 2)
        R, t, lp = self.flow.from_latent((zr, zt), ctx, return_log_prob=True)
        pre, grasp, sq = self.complete_grasps(ctx, R, t)
        return GraspSamples(pre, grasp, sq, lp, zr, zt)

    @torch.no_grad()
    def latents_of(self, grasps, points, type_ids, *, complete: bool = False) -> FlowLatent:
        """Exact float64 latents of given squeeze wrist poses under (points, type) conditioning.

        grasps: squeeze 29-vectors (B, ..., 29) or a tuple (R (B, ..., 3, 3), t (B, ..., 3)); only the
        wrist pose is used. points (B, N, 3), type_ids (B,). Returns FlowLatent (B, ..., 3, 3), (B, ..., 3).
        """
        if isinstance(grasps, (tuple, list)):
            R, t = (torch.as_tensor(np.asarray(x) if not isinstance(x, Tensor) else x, dtype=torch.float64) for x in grasps)
        else:
            g = torch.as_tensor(np.asarray(grasps) if not isinstance(grasps, Tensor) else grasps, dtype=torch.float64)
            R, t, _ = pose_to_rt(g)
        model = self.exact_copy()
        R, t = R.to(model.device), t.to(model.device)
        return model.latents_context(model.context(points, type_ids, complete=complete), R, t)

    @torch.no_grad()
    def decode(self, latents: FlowLatent | tuple[Tensor, Tensor], points, type_ids, *, complete: bool = False) -> GraspSamples:
        """Full grasps (float64) from latents (B, ..., 3, 3), (B, ..., 3) under (points, type) conditioning,
        via the exact inverse of the flow, no ranking: poses (B, ..., 29), log_prob (B, ...)."""
        model = self.exact_copy()
        return model.decode_context(model.context(points, type_ids, complete=complete), latents)
