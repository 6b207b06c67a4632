"""Diffusion baseline (DexLearn ``DiffusionRT_MLPRTJ``, spec ``learning_models.md`` §4.1).

Same object encoder, grasp-type embedding, context c = [f, e], pose heads, loss weights and
optimiser as the nflow model (`ragrasp.models.generators.nflow`); only the generator of the squeeze
wrist pose differs:

* x0 = [vec R_s row-major (9), t_s (3)] in R^12, standardised by a running mean / std buffer that
  is updated on the first ``diffusion_norm_batches`` training batches, then frozen
  (std = sqrt(M2 / n), M2 starting at 1e-4).
* Denoiser: [x_t, c + SinEmb(tau)] -> Linear -> Mish -> Linear -> Mish -> Linear -> 12 (widths
  ``diffusion_hidden``, spec 512, 256), Xavier-normal weights, tau = t / T, and the sinusoidal
  embedding (dim D, D/2 frequencies f_j = exp(-j ln(1e4) / (D/2 - 1)), argument tau * f_j * 1e4)
  *added* to c.
* Noise schedule: ``squaredcos_cap_v2`` (alpha_bar(s) = cos^2((s + 0.008)/1.008 pi/2), beta <= 0.999),
  T = ``diffusion_train_steps`` (128). Training: t ~ U{0..T-1}, x_t = sqrt(ab) x0 + sqrt(1-ab) eps,
  v-prediction target v = sqrt(ab) eps - sqrt(1-ab) x0, SmoothL1 (mean).
* Sampling: the probability-flow ODE dx/ds = -1/2 beta(s) (x + score), beta(s) = T beta_t,
  score = -(sqrt(ab) v + sqrt(1-ab) x)/sqrt(1-ab), integrated with Euler steps evaluated at the
  DDIM "leading" timesteps [T - T//S, ..., T//S, 0] (S = ``diffusion_sample_steps``; dt = (t_prev -
  t)/T, the first from t_prev = T). log p starts at log N(x_T; 0, I) and adds tr(df/dx) dt per step,
  with the exact trace of the 12 x 12 Jacobian (closed form for the MLP: for two hidden layers it
  is a bilinear form d2^T G d1 of the Mish derivatives, G = W2 * (W1x W3)^T, so it costs one
  matrix-vector product per sample). The log p is in standardised space (a constant shift from
  the data space), used only for ranking.
* Then un-standardise, project R to SO(3) with the proper SVD, run the heads, and keep the top
  ``keep`` of ``n`` by this log p (the same selection rule as the flow).

The baseline has no exact inverse, so it offers no ``latents_of`` / ``decode``.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from ragrasp.models.device import randint, randn
from ragrasp.models.generators.base import GraspBatch, GraspGenerator, GraspSamples, Generators, draw_per_row, topk
from ragrasp.models.generators.config import DiffusionConfig, model_config
from ragrasp.models.nets.denoiser import X_DIM, Denoiser, cosine_betas, sinusoidal_embedding
from ragrasp.models.nets.heads import pose_to_rt, proper_svd

__all__ = ["GraspDiffusionModel"]

_LOG_2PI = math.log(2 * math.pi)


class GraspDiffusionModel(GraspGenerator):
    """Encoder + type embedding + DDIM/probability-flow diffusion on [vec R_s, t_s] + heads."""

    kind = "diffusion"

    def __init__(self, cfg: DiffusionConfig | None = None):
        cfg = cfg or DiffusionConfig()
        if cfg.kind != "diffusion":
            raise ValueError(f"GraspDiffusionModel needs kind='diffusion', got {cfg.kind!r} (use build_model)")
        cfg = model_config(cfg)
        super().__init__(cfg)
        self.T = cfg.diffusion_train_steps
        self.denoiser = Denoiser(self.context_dim, tuple(cfg.diffusion_hidden))
        betas = cosine_betas(self.T)
        self.register_buffer("betas", betas.float())
        self.register_buffer("alphas_cumprod", torch.cumprod(1 - betas, 0).float())
        self.register_buffer("norm_mean", torch.zeros(X_DIM))
        self.register_buffer("norm_m2", torch.full((X_DIM,), 1e-4))
        self.register_buffer("norm_count", torch.zeros(()))
        self.register_buffer("norm_updates", torch.zeros((), dtype=torch.long))

    # ------------------------------------------------------------------ normaliser

    @property
    def norm_std(self) -> Tensor:
        return torch.sqrt(self.norm_m2 / self.norm_count.clamp_min(1.0)).clamp_min(1e-6)

    @torch.no_grad()
    def _update_norm(self, x0: Tensor) -> None:
        x = x0.reshape(-1, X_DIM).to(self.norm_mean.dtype)
        n_b = float(x.shape[0])
        mean_b = x.mean(0)
        m2_b = ((x - mean_b) ** 2).sum(0)
        n_a = float(self.norm_count)
        delta = mean_b - self.norm_mean
        n = n_a + n_b
        self.norm_mean.add_(delta * n_b / n)
        self.norm_m2.add_(m2_b + delta * delta * n_a * n_b / n)
        self.norm_count.fill_(n)
        self.norm_updates.add_(1)

    def _x0(self, squeeze: Tensor) -> Tensor:
        R, t, _ = pose_to_rt(squeeze)
        return torch.cat((R.flatten(-2), t), dim=-1)

    # ------------------------------------------------------------------ training

    def _cond(self, ctx: Tensor, t: Tensor) -> Tensor:
        return self.denoiser.cond(ctx + sinusoidal_embedding(t.to(ctx.dtype) / self.T, ctx.shape[-1]))

    def loss(self, batch: GraspBatch, generator: torch.Generator | None = None) -> tuple[Tensor, dict[str, Tensor]]:
        """(total, parts {diffusion, trans, rot, joint}); t and noise drawn from ``generator``."""
        ctx = self.context(batch.points, batch.type_id, complete=self.completion is not None)
        squeeze = batch.squeeze.to(ctx.dtype)
        x0 = self._x0(squeeze)
        if self.training and int(self.norm_updates) < self.cfg.diffusion_norm_batches:
            self._update_norm(x0)
        x0n = (x0 - self.norm_mean) / self.norm_std
        B = x0n.shape[0]
        t = randint(self.T, (B,), generator, ctx.device)
        eps = randn(x0n.shape, generator, ctx.dtype, ctx.device)
        ab = self.alphas_cumprod[t].to(ctx.dtype)[:, None]
        xt = ab.sqrt() * x0n + (1 - ab).sqrt() * eps
        v_target = ab.sqrt() * eps - (1 - ab).sqrt() * x0n
        v = self.denoiser(xt, self._cond(ctx, t))
        diff = F.smooth_l1_loss(v, v_target)
        heads = self.head_loss(ctx, batch)
        total = diff + heads.trans + heads.rot + heads.joint
        return total, {"diffusion": diff, "trans": heads.trans, "rot": heads.rot, "joint": heads.joint}

    # ------------------------------------------------------------------ sampling

    def timesteps(self) -> list[int]:
        """Leading DDIM timesteps, highest first: [T - T//S, ..., T//S, 0]... (S values)."""
        S = self.cfg.diffusion_sample_steps
        ratio = max(self.T // S, 1)
        return sorted({min(k * ratio, self.T - 1) for k in range(S)}, reverse=True)

    def _noise(self, shape: tuple[int, ...], generator: torch.Generator | None, dtype: torch.dtype) -> Tensor:
        return randn(tuple(shape) + (X_DIM,), generator, dtype, self.device)

    @torch.no_grad()
    def ode_sample(self, ctx: Tensor, n: int, generator: Generators = None) -> tuple[Tensor, Tensor]:
        """(x0 standardised (n, *batch, 12), log p (n, *batch)) by the probability-flow ODE."""
        batch = tuple(ctx.shape[:-1])
        x = draw_per_row(lambda shape, g: self._noise(shape, g, ctx.dtype), n, batch, generator)
        logp = -0.5 * (x * x).sum(-1) - 0.5 * X_DIM * _LOG_2PI
        t_prev = self.T
        for t in self.timesteps():
            dt = (t_prev - t) / self.T
            ab = float(self.alphas_cumprod[t])
            beta = self.T * float(self.betas[t])
            h_c = self._cond(ctx, torch.full(batch, t, device=ctx.device))
            v, tr = self.denoiser.value_and_trace(x, h_c)
            coef = 0.5 * beta * math.sqrt(ab) / math.sqrt(max(1 - ab, 1e-12))
            # f = -1/2 beta (x + score) = coef * v ; x <- x - f dt ; log p <- log p + tr(df/dx) dt
            x = x - coef * v * dt
            logp = logp + coef * tr * dt
            t_prev = t
        return x, logp

    def sample_context(self, ctx: Tensor, n: int, keep: int, generator: Generators = None) -> GraspSamples:
        """Same shapes as `GraspFlowModel.sample` (no latents): top ``keep`` of ``n`` by the ODE log p."""
        xn, lp = self.ode_sample(ctx, n, generator)
        lp, (xn,) = topk(lp, keep, xn)
        x = xn.to(torch.float64) * self.norm_std.to(torch.float64) + self.norm_mean.to(torch.float64)
        R = proper_svd(x[..., :9].unflatten(-1, (3, 3)))
        t = x[..., 9:]
        pre, grasp, sq = self.complete_grasps(ctx, R, t)
        return GraspSamples(pre, grasp, sq, lp.to(torch.float64))
