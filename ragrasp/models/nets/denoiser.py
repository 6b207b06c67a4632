"""The diffusion baseline's network pieces: the v-prediction denoiser MLP with its exact Jacobian
trace, the ``squaredcos_cap_v2`` noise schedule and the sinusoidal time embedding (spec
``learning_models.md`` §4.1; the sampler that uses them is `ragrasp.models.generators.diffusion`).

Plain torch modules and functions; must not import the generators or the training loop.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

__all__ = ["X_DIM", "Denoiser", "cosine_betas", "sinusoidal_embedding"]

X_DIM = 12


def cosine_betas(T: int, max_beta: float = 0.999) -> Tensor:
    """``squaredcos_cap_v2`` betas (T,) float64."""
    def ab(s: float) -> float:
        return math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2

    return torch.tensor([min(1 - ab((i + 1) / T) / ab(i / T), max_beta) for i in range(T)], dtype=torch.float64)


def sinusoidal_embedding(tau: Tensor, dim: int) -> Tensor:
    """(…,) -> (…, dim): [sin, cos] of tau * f_j * 1e4 with f_j = exp(-j ln(1e4)/(dim/2 - 1))."""
    half = dim // 2
    j = torch.arange(half, dtype=tau.dtype, device=tau.device)
    freqs = torch.exp(-j * math.log(1e4) / max(half - 1, 1))
    arg = tau[..., None] * freqs * 1e4
    emb = torch.cat((torch.sin(arg), torch.cos(arg)), dim=-1)
    if dim % 2:
        emb = F.pad(emb, (0, 1))
    return emb


def _mish_and_grad(a: Tensor) -> tuple[Tensor, Tensor]:
    sp = F.softplus(a)
    th = torch.tanh(sp)
    return a * th, th + a * torch.sigmoid(a) * (1 - th * th)


class Denoiser(nn.Module):
    """v-prediction MLP on [x_t (12), conditioning (D)]; the first layer is stored as its x and
    conditioning blocks so the conditioning part runs once per context row and step."""

    def __init__(self, context_dim: int, hidden: tuple[int, ...] = (512, 256), x_dim: int = X_DIM):
        super().__init__()
        if not hidden:
            raise ValueError("the denoiser needs at least one hidden layer")
        first = nn.Linear(x_dim + context_dim, hidden[0])
        nn.init.xavier_normal_(first.weight)
        nn.init.zeros_(first.bias)
        self.first_x = nn.Parameter(first.weight[:, :x_dim].detach().clone())
        self.first_c = nn.Parameter(first.weight[:, x_dim:].detach().clone())
        self.first_bias = nn.Parameter(first.bias.detach().clone())
        self.layers = nn.ModuleList()
        for a, b in zip(hidden[:-1], hidden[1:]):
            self.layers.append(nn.Linear(a, b))
        self.out = nn.Linear(hidden[-1], x_dim)
        for lin in list(self.layers) + [self.out]:
            nn.init.xavier_normal_(lin.weight)
            nn.init.zeros_(lin.bias)

    def cond(self, c: Tensor) -> Tensor:
        """The conditioning block of the first layer (incl. bias): (…, D) -> (…, h0)."""
        return c @ self.first_c.T + self.first_bias

    def forward(self, x: Tensor, h_c: Tensor) -> Tensor:
        h = F.mish(x @ self.first_x.T + h_c)
        for lin in self.layers:
            h = F.mish(lin(h))
        return self.out(h)

    def value_and_trace(self, x: Tensor, h_c: Tensor) -> tuple[Tensor, Tensor]:
        """v(x) (…, 12) and the exact trace of dv/dx (…,)."""
        a = x @ self.first_x.T + h_c
        z, d = _mish_and_grad(a)
        derivs = [d]
        for lin in self.layers:
            a = lin(z)
            z, d = _mish_and_grad(a)
            derivs.append(d)
        v = self.out(z)
        if len(self.layers) == 1:
            # tr(W3 D2 W2 D1 W1x) = d2^T G d1 with G = W2 * (W1x W3)^T
            G = self.layers[0].weight * (self.first_x @ self.out.weight).T
            tr = ((derivs[1] @ G) * derivs[0]).sum(-1)
            return v, tr
        # generic: propagate the Jacobian (…, h, 12) forward
        J = derivs[0][..., None] * self.first_x
        for lin, d in zip(self.layers, derivs[1:]):
            J = d[..., None] * (lin.weight @ J)
        J = self.out.weight @ J
        return v, J.diagonal(dim1=-2, dim2=-1).sum(-1)
