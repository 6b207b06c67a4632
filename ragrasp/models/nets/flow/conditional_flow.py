"""Conditional normalizing flow on SO(3) x R^n (n = 3: the squeeze wrist pose) with an exact inverse.

Layout (spec `learning_models.md` sections 1-2). For i = 1..n_layers the data -> latent pass runs
  A_i: QuaternionAffine(R | c),  ConditionalLULinear(t | c) then ActNorm(t)
  M_i: MobiusCoupling(R | [c, t_0]) with the cyclic column table (layer i moves column i mod 3,
       keeps column (i+1) mod 3) and TranslationCoupling(t_1: | [c, y_i]) where y_i is the column
       the Moebius layer keeps fixed, so the translation is conditioned on the rotation.
Base distribution: uniform on SO(3) (log-density 0) x N(0, I_n).

**Measure.** `log_prob` is the log-density w.r.t. (Haar measure on SO(3) normalised to total mass 1)
x (Lebesgue measure on R^n in the units of t, metres for the wrist translation). Subtract
`so3.LOG_SO3_VOLUME` = log(8 pi^2) for a density w.r.t. the Riemannian volume.

The context c is (*, context_dim); the caller passes [global object feature f, GraspTypeEmbedding].
Batch dimensions broadcast: R (*, 3, 3), t (*, n), context (*, D) -> results over the broadcast shape.
The context is never expanded: the context-only parts of the network (the quaternion-affine and LU
matrices, and the context half of every conditioner's first layer) are evaluated once per context
row, so scoring or decoding many grasps under one object's context costs little more than the
per-sample part. With ``context_embed_dim = E`` a shared Linear(D, E) projects the context first
(a low-rank factorisation of every conditioner's first layer; fewer parameters and FLOPs).

The data -> latent direction (`forward_to_latent`, `log_prob`) is closed form. The latent -> data
direction (`from_latent`, `sample`) inverts each Moebius layer by bisection + Newton, iterated
until every angle's last Newton correction is below a tolerance (1e-12 rad in float64, 2e-5 rad in
float32 by default) or failing loudly (`InverseNotConverged`). The module computes in its parameter dtype (inputs are cast): float32 for training and
sampling speed, float64 for exact inversion.

Precision of a round trip data -> latent -> data is machine epsilon times how strongly the flow
compresses the neighbourhood of that grasp (the inverse re-expands the latent's rounding error).
Measured on perturbed random networks (5000 grasps): 24 layers, K = 32, moderate weights: 1e-13 rad
in float64, 3e-5 rad in float32; a deliberately ill-conditioned 6-layer net (a quaternion-affine
matrix with condition number ~170, densities up to e^12): 2e-10 rad in float64 but up to 0.16 rad
in float32. A trained flow concentrates mass through exactly these matrices, so for RAGrasp's
re-conditioning (encode under one context, decode under another) run the two calls on a float64
copy, ``copy.deepcopy(flow).double()`` -- the latent itself must be float64 to be exact.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import Tensor, nn

from ragrasp.models.device import randn
from ragrasp.models.nets.flow.so3 import random_rotation
from ragrasp.models.nets.flow.transforms import (
    ActNorm,
    ConditionalLULinear,
    ConditionerMLP,
    MobiusCoupling,
    QuaternionAffine,
    TranslationCoupling,
)

_LOG_2PI = math.log(2 * math.pi)


class FlowLatent(NamedTuple):
    """A point of the latent space: rot (*, 3, 3) in SO(3) and trans (*, n) in R^n."""

    rot: Tensor
    trans: Tensor


class GraspTypeEmbedding(nn.Module):
    """Learnable grasp-type codebook: ids (*,) int -> (*, dim). ``disabled`` maps every id to 0."""

    def __init__(self, n_types: int = 40, dim: int = 128, disabled: bool = False):
        super().__init__()
        self.n_types, self.dim, self.disabled = n_types, dim, disabled
        self.embedding = nn.Embedding(n_types, dim)

    def forward(self, type_ids: Tensor) -> Tensor:
        type_ids = torch.as_tensor(type_ids, dtype=torch.long, device=self.embedding.weight.device)
        if self.disabled:
            type_ids = torch.zeros_like(type_ids)
        if type_ids.numel() and (int(type_ids.min()) < 0 or int(type_ids.max()) >= self.n_types):
            raise ValueError(f"grasp type id out of range [0, {self.n_types}): {type_ids.min()}..{type_ids.max()}")
        return self.embedding(type_ids)


class ConditionalSO3R3Flow(nn.Module):
    """p(R, t | c) on SO(3) x R^n; see the module docstring for layout, measure and shapes.

    Args:
        context_dim: D, size of the condition vector.
        n_layers: number of (A_i, M_i) pairs (spec: 24).
        K: Moebius mixture components per layer (spec: 32).
        hidden, n_blocks: width / residual blocks of every conditioner MLP (spec: 64, 2).
        translation_dim: n (3).
        max_mobius_norm: bound on the Moebius centres (< sqrt(2)/2; spec: 0.7).
        affine_translation_coupling: bounded scale in the translation coupling (spec: additive).
        n_bisect, n_newton: first root-finding budget of each Moebius inverse; it then iterates
            until every angle is within ``inverse_tol`` rad (None: 1e-12 in float64, 2e-5 in
            float32) or raises `InverseNotConverged` (`MobiusCoupling`).
        context_embed_dim: optional width E of a shared linear context projection (None: the
            spec's layout, every conditioner reads the full context).
        seed: seeds the fixed random permutations of the LU layers (not the weights).
    """

    def __init__(
        self,
        context_dim: int,
        n_layers: int = 24,
        K: int = 32,
        hidden: int = 64,
        n_blocks: int = 2,
        translation_dim: int = 3,
        max_mobius_norm: float = 0.7,
        affine_translation_coupling: bool = False,
        n_bisect: int = 12,
        n_newton: int = 4,
        context_embed_dim: int | None = None,
        seed: int = 0,
        inverse_tol: float | None = None,
    ):
        super().__init__()
        if translation_dim < 2:
            raise ValueError("translation_dim must be >= 2 (the coupling splits [0 | 1:])")
        self.context_dim, self.n_layers, self.K, self.translation_dim = context_dim, n_layers, K, translation_dim
        gen = torch.Generator().manual_seed(seed)
        n = translation_dim
        self.context_proj = nn.Linear(context_dim, context_embed_dim) if context_embed_dim else None
        D = context_embed_dim if context_embed_dim else context_dim
        self.rot_affine = nn.ModuleList(QuaternionAffine(D, hidden, n_blocks) for _ in range(n_layers))
        self.trans_linear = nn.ModuleList(ConditionalLULinear(D, n, hidden, n_blocks, gen) for _ in range(n_layers))
        self.actnorm = nn.ModuleList(ActNorm(n) for _ in range(n_layers))
        self.mobius = nn.ModuleList(
            MobiusCoupling(i, D, 1, K, hidden, n_blocks, max_mobius_norm, n_bisect, n_newton, inverse_tol)
            for i in range(n_layers)
        )
        self.trans_coupling = nn.ModuleList(
            TranslationCoupling(D, n, 1, 3, affine_translation_coupling, hidden, n_blocks) for _ in range(n_layers)
        )

    # ---------------------------------------------------------------- helpers

    @property
    def dtype(self) -> torch.dtype:
        return self.actnorm[0].shift.dtype if self.n_layers else torch.get_default_dtype()

    @property
    def device(self) -> torch.device:
        return self.actnorm[0].shift.device if self.n_layers else torch.device("cpu")

    def _prepare(self, R: Tensor, t: Tensor, context: Tensor):
        """Cast, check and broadcast: R, t expanded to the batch shape; context only left-padded."""
        R = torch.as_tensor(R, dtype=self.dtype, device=self.device)
        t = torch.as_tensor(t, dtype=self.dtype, device=self.device)
        context = torch.as_tensor(context, dtype=self.dtype, device=self.device)
        if R.shape[-2:] != (3, 3) or t.shape[-1] != self.translation_dim or context.shape[-1] != self.context_dim:
            raise ValueError(
                f"expected R (*, 3, 3), t (*, {self.translation_dim}), context (*, {self.context_dim}); "
                f"got {tuple(R.shape)}, {tuple(t.shape)}, {tuple(context.shape)}"
            )
        # numpy's broadcast: torch.broadcast_shapes imports sympy on first use (~0.7 s of `ragrasp grasp`)
        batch = torch.Size(np.broadcast_shapes(R.shape[:-2], t.shape[:-1], context.shape[:-1]))
        R, t = R.expand(batch + (3, 3)), t.expand(batch + t.shape[-1:])
        context = context.reshape((1,) * (len(batch) - context.dim() + 1) + context.shape)
        if self.context_proj is not None:
            context = self.context_proj(context)
        return R, t, context, batch

    def _forward(self, R: Tensor, t: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Data -> latent on prepared inputs: (Rz, zt, sum of forward logdets (batch,))."""
        ldj = R.new_zeros(R.shape[:-2])
        for i in range(self.n_layers):
            R, l1 = self.rot_affine[i](R, c)
            t, l2 = self.trans_linear[i](t, c)
            t, l3 = self.actnorm[i](t)
            y = R[..., self.mobius[i].fixed_column]  # kept by the Moebius layer
            R, l4 = self.mobius[i](R, c, t[..., :1])  # t[..., :1] is kept by the coupling
            t, l5 = self.trans_coupling[i](t, c, y)
            ldj = ldj + l1 + l2 + l3 + l4 + l5
        return R, t, ldj

    def _inverse(self, Rz: Tensor, zt: Tensor, c: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Latent -> data on prepared inputs: (R, t, sum of *forward* logdets at the output (batch,))."""
        R, t = Rz, zt
        ldj = R.new_zeros(R.shape[:-2])
        for i in reversed(range(self.n_layers)):
            y = R[..., self.mobius[i].fixed_column]
            R, l4 = self.mobius[i].inverse(R, c, t[..., :1])
            t, l5 = self.trans_coupling[i].inverse(t, c, y)
            t, l3 = self.actnorm[i].inverse(t)
            t, l2 = self.trans_linear[i].inverse(t, c)
            R, l1 = self.rot_affine[i].inverse(R, c)
            ldj = ldj - (l1 + l2 + l3 + l4 + l5)
        return R, t, ldj

    def base_log_prob(self, latent: FlowLatent | tuple[Tensor, Tensor]) -> Tensor:
        """log of the base density (*,): 0 (uniform, normalised Haar) + sum log N(z_t; 0, I)."""
        zt = latent[1]
        return -0.5 * (zt * zt).sum(-1) - 0.5 * self.translation_dim * _LOG_2PI

    # ---------------------------------------------------------------- public API

    def log_prob(self, R: Tensor, t: Tensor, context: Tensor) -> Tensor:
        """log p(R, t | context) (*,) w.r.t. normalised Haar x Lebesgue; closed form, differentiable."""
        Rz, zt, ldj = self._forward(*self._prepare(R, t, context)[:3])
        return self.base_log_prob((Rz, zt)) + ldj

    def forward_to_latent(self, R: Tensor, t: Tensor, context: Tensor) -> FlowLatent:
        """Data -> latent (closed form): FlowLatent(rot (*, 3, 3), trans (*, n))."""
        Rz, zt, _ = self._forward(*self._prepare(R, t, context)[:3])
        return FlowLatent(Rz, zt)

    def from_latent(self, latent: FlowLatent | tuple[Tensor, Tensor], context: Tensor, return_log_prob: bool = False):
        """Latent -> data, the exact inverse of `forward_to_latent` -> (R (*, 3, 3), t (*, n)).

        Decode latents from one context under another context to re-generate a grasp (RAGrasp
        eq. 12-13). With ``return_log_prob`` also returns log p(R, t | context) (*,).
        """
        Rz, zt, c, _ = self._prepare(latent[0], latent[1], context)
        R, t, ldj = self._inverse(Rz, zt, c)
        if return_log_prob:
            return R, t, self.base_log_prob((Rz, zt)) + ldj
        return R, t

    def sample_latent(self, shape: tuple[int, ...], generator: torch.Generator | None = None) -> FlowLatent:
        """Base samples: Haar-uniform rotations (*shape, 3, 3) and N(0, I) translations (*shape, n)."""
        Rz = random_rotation(shape, generator, self.dtype, self.device)
        shape = tuple(shape) + (self.translation_dim,)
        zt = randn(shape, generator, self.dtype, self.device)
        return FlowLatent(Rz, zt)

    def sample(self, n: int, context: Tensor, generator: torch.Generator | None = None):
        """n samples per context row -> (R (n, *, 3, 3), t (n, *, 3), log_prob (n, *)).

        context is (*, D) (or (D,)); the sample axis comes first, like torch.distributions.
        Not wrapped in no_grad: gradients w.r.t. parameters and context flow through the inverse
        (implicit-function theorem); wrap the call in ``torch.no_grad()`` for pure sampling.
        """
        context = torch.as_tensor(context, dtype=self.dtype, device=self.device)
        batch = context.shape[:-1]
        latent = self.sample_latent((n,) + tuple(batch), generator)
        return self.from_latent(latent, context, return_log_prob=True)

    @torch.no_grad()
    def initialize_actnorm(self, R: Tensor, t: Tensor, context: Tensor) -> None:
        """Data-dependent ActNorm initialisation from one batch (spec: the first training batch).

        Also happens automatically on the first `log_prob` / `forward_to_latent` call in training
        mode with >= 2 rows; calling it explicitly marks every ActNorm as initialised.
        """
        for m in self.actnorm:
            m.initialized.fill_(False)
        was_training = self.training
        self.train()
        try:
            self._forward(*self._prepare(R, t, context)[:3])
        finally:
            self.train(was_training)

    @torch.no_grad()
    def perturb_(self, scale: float = 0.3, generator: torch.Generator | None = None) -> "ConditionalSO3R3Flow":
        """Re-draw every conditioner's output layer and the ActNorm parameters with N(0, scale^2)-sized
        values so the flow is far from the identity (for tests and round-trip benchmarks)."""
        for mod in self.modules():
            if isinstance(mod, ConditionerMLP):
                w = mod.last.weight
                w.copy_(torch.randn(w.shape, generator=generator) * scale / math.sqrt(w.shape[1]))
                mod.last.bias.copy_(torch.randn(mod.last.bias.shape, generator=generator) * scale)
            elif isinstance(mod, ActNorm):
                mod.log_scale.copy_(torch.randn(mod.log_scale.shape, generator=generator) * scale)
                mod.shift.copy_(torch.randn(mod.shift.shape, generator=generator) * scale)
                mod.initialized.fill_(True)
        return self
