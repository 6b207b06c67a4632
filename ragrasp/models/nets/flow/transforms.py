"""Bijections of the conditional SO(3) x R^n flow, one class per transform.

Direction convention (as in the spec): ``forward`` is **data -> latent**, ``inverse`` is
**latent -> data**.

* ``forward(x, context) -> (z, logdet)`` with logdet = log|det dz/dx| at x, shape (B,).
* ``inverse(z, context) -> (x, logdet)`` with logdet = log|det dx/dz| at z, i.e. minus the
  forward logdet at the returned x.
* ``log_abs_det_jacobian(x, context)`` = the forward logdet at x.

Rotation transforms act on matrices (..., 3, 3); their Jacobians are w.r.t. the Haar measure (any
normalisation; it cancels). Translation transforms act on (..., n) and their Jacobians are w.r.t.
Lebesgue measure. Conditioning comes in two parts:

* ``context`` (..., context_dim): the condition vector. Its batch dimensions only need to
  *broadcast* against the state's, so one context row can serve many samples (the part of each
  conditioner that sees only the context is evaluated once per context row).
* ``aux`` (..., aux_dim): per-sample conditioning from the other half of the state (the first
  translation coordinate for a Moebius layer, the fixed rotation column for a translation
  coupling), supplied by `conditional_flow.ConditionalSO3R3Flow`.

All logdets have the state's batch shape.

Every conditioner is a `ConditionerMLP` whose last layer starts near zero, so every transform
starts near the identity (spec section 1.2 / pitfall 3).

One module on purpose (~430 lines): the five bijections share the conditioner, the direction and
logdet conventions above, and are only ever used together by `ConditionalSO3R3Flow`.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from ragrasp.models.nets.flow.so3 import matrix_to_quat, quat_to_matrix

#: The cyclic column table of the Moebius layers: (transformed x, fixed y, recomputed z).
COLUMN_PERMUTATIONS = ((0, 1, 2), (1, 2, 0), (2, 0, 1))


class ConditionerMLP(nn.Module):
    """Residual MLP: Linear(in, h) -> n_blocks x [h += Lin(ReLU(Lin(ReLU(h))))] -> Linear(h, out).

    The input is [context (context_features), extra (extra_features)]; the first layer is stored as
    two blocks (``first_context`` with the bias, ``first_extra``) so that ``context`` may have fewer
    batch rows than ``extra`` (broadcasting) -- mathematically one Linear on the concatenation, both
    blocks initialised U(+-1/sqrt(in)). The residual blocks' second layers start at U(+-1e-3) and the
    output layer at U(+-0.01/sqrt(hidden)), so the output starts at ~0. Either part may be empty.
    """

    def __init__(
        self, context_features: int, extra_features: int, out_features: int, hidden: int = 64, n_blocks: int = 2
    ):
        super().__init__()
        self.context_features, self.extra_features = context_features, extra_features
        bound = 1 / math.sqrt(max(context_features + extra_features, 1))
        self.first_context = nn.Linear(context_features, hidden, bias=False) if context_features else None
        self.first_bias = nn.Parameter(torch.empty(hidden).uniform_(-bound, bound))
        self.first_extra = nn.Linear(extra_features, hidden, bias=False) if extra_features else None
        for lin in (self.first_context, self.first_extra):
            if lin is not None:
                nn.init.uniform_(lin.weight, -bound, bound)
        self.blocks = nn.ModuleList()
        for _ in range(n_blocks):
            lin1, lin2 = nn.Linear(hidden, hidden), nn.Linear(hidden, hidden)
            nn.init.uniform_(lin2.weight, -1e-3, 1e-3)
            nn.init.uniform_(lin2.bias, -1e-3, 1e-3)
            self.blocks.append(nn.ModuleList((lin1, lin2)))
        self.last = nn.Linear(hidden, out_features)
        bound = 0.01 / math.sqrt(hidden)
        nn.init.uniform_(self.last.weight, -bound, bound)
        nn.init.uniform_(self.last.bias, -bound, bound)

    def forward(self, context: Tensor | None, extra: Tensor | None = None) -> Tensor:
        h = self.first_bias
        if self.first_context is not None:
            h = h + self.first_context(context)
        if self.first_extra is not None:
            h = h + self.first_extra(extra)
        for lin1, lin2 in self.blocks:
            h = h + lin2(F.relu(lin1(F.relu(h))))
        return self.last(h)


class Transform(nn.Module):
    """Base class of a (conditional) bijection; see the module docstring for the convention."""

    def forward(self, x: Tensor, context: Tensor | None = None, aux: Tensor | None = None):  # pragma: no cover
        raise NotImplementedError

    def inverse(self, z: Tensor, context: Tensor | None = None, aux: Tensor | None = None):  # pragma: no cover
        raise NotImplementedError

    def log_abs_det_jacobian(self, x: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> Tensor:
        return self.forward(x, context, aux)[1]


# --------------------------------------------------------------------------------------------
# Rotation transforms
# --------------------------------------------------------------------------------------------


class QuaternionAffine(Transform):
    """q -> M q / ||M q|| on unit quaternions, M = I_4 + MLP(context) reshaped row-major (4, 4).

    Well defined on SO(3) because M(-q) = -(M q). logdet = log|det M| - 4 log||M q|| (the Jacobian on
    S^3, equal to the Jacobian on SO(3) w.r.t. Haar since the double cover is a local isometry).
    Inverse: the same map with M^-1 (closed form). M depends on the context only, so it is computed
    once per context row.
    """

    def __init__(self, context_dim: int, hidden: int = 64, n_blocks: int = 2):
        super().__init__()
        self.net = ConditionerMLP(context_dim, 0, 16, hidden, n_blocks)

    def matrix(self, context: Tensor | None) -> Tensor:
        out = self.net(context)
        eye = torch.eye(4, dtype=out.dtype, device=out.device)
        return eye + out.reshape(out.shape[:-1] + (4, 4))

    @staticmethod
    def _map(M: Tensor, logabsdet: Tensor, R: Tensor) -> tuple[Tensor, Tensor]:
        mq = (M @ matrix_to_quat(R)[..., None])[..., 0]
        norm = mq.norm(dim=-1)
        return quat_to_matrix(mq / norm[..., None]), logabsdet - 4 * torch.log(norm)

    def forward(self, R: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        M = self.matrix(context)
        return self._map(M, torch.linalg.slogdet(M)[1], R)

    def inverse(self, Rz: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        M = self.matrix(context)
        return self._map(torch.linalg.inv(M), -torch.linalg.slogdet(M)[1], Rz)


class InverseNotConverged(ArithmeticError):
    """A Moebius inverse whose root-finding stayed above its tolerance (or met non-finite values)."""


def default_inverse_tol(dtype: torch.dtype) -> float:
    """Tolerance on every Moebius inverse angle [rad]: 1e-12 in float64, 2e-5 in float32 (about
    100 ulp of pi in float32: below it the residual is rounding noise, not an unsolved root)."""
    return 1e-12 if dtype == torch.float64 else 2e-5


def _circle_mobius(c: Tensor, s: Tensor, w1: Tensor, w2: Tensor, rho: Tensor) -> tuple[Tensor, Tensor]:
    """Mixture of Moebius circle maps at the point (c, s) of the unit circle (2-D plane coordinates).

    c, s: (...,); w1, w2, rho: (..., K) centres (norm < 1) and mixture weights (summing to 1).
    Returns (Delta, dT): the mixture displacement Delta = sum_k rho_k angle(x -> h_k(x)), which lies
    in (-pi/2, pi/2) for |w_k| < sqrt(2)/2, and dT/dalpha = sum_k rho_k (1 - |w_k|^2)/|x - w_k|^2 > 0,
    the derivative of the circle map T(alpha) = alpha + Delta(alpha).
    """
    c, s = c[..., None], s[..., None]
    d1, d2 = c - w1, s - w2
    scale = (1 - (w1 * w1 + w2 * w2)) / (d1 * d1 + d2 * d2)
    h1, h2 = scale * d1 - w1, scale * d2 - w2
    delta = torch.atan2(c * h2 - s * h1, c * h1 + s * h2)  # signed angle from x to h_k(x)
    return (rho * delta).sum(-1), (rho * scale).sum(-1)


class MobiusCoupling(Transform):
    """Moebius coupling on SO(3): one column is fixed, another moves on the circle orthogonal to it.

    With (p0, p1, p2) = COLUMN_PERMUTATIONS[perm_index]: x = R[..., p0] is transformed,
    y = R[..., p1] is fixed and conditions the layer, z = R[..., p2] = x' x y is recomputed.
    Equivalently R' = Rot(y, Delta) R, a rotation about the fixed column by
    Delta = sum_k rho_k angle(x -> h_k(x)), where h_k is the sphere Moebius map with centre w_k in the
    plane orthogonal to y (|w_k| < max_norm = 0.7, so every displacement is below 2 asin(0.7) < pi/2)
    and rho = softplus(a) / sum softplus(a) are the K mixture weights. The conditioner sees
    [context, y, aux] (aux: the first translation coordinate in the flow).

    logdet = log sum_k rho_k (1 - |w_k|^2)/|x - w_k|^2 (closed form). The forward map is closed form;
    the inverse solves T(alpha) = beta on the bracket |alpha - beta| < pi/2 by bisection (``n_bisect``
    halvings) followed by safeguarded Newton steps (``n_newton``; the derivative is analytic) and one
    final Newton step that carries the autograd graph, which makes the gradients of the inverse exact
    by the implicit-function theorem.

    Convergence is checked, not assumed: the final step's correction |G(theta)| / G'(theta) (the
    distance of theta from the root to first order) must be <= ``inverse_tol`` for every angle
    (default `default_inverse_tol`: 1e-12 rad in float64, 2e-5 rad in float32). Angles above it get
    up to ``max_extra_steps`` more safeguarded Newton steps (each at least halves the bracket, so 60
    reach the float64 resolution of the bracket); if any is still above, or not finite, the inverse
    raises `InverseNotConverged`. Angles already converged after the first budget are not touched,
    so the result equals the fixed-budget one wherever that one was accurate.
    """

    def __init__(
        self,
        perm_index: int,
        context_dim: int,
        aux_dim: int = 0,
        K: int = 32,
        hidden: int = 64,
        n_blocks: int = 2,
        max_norm: float = 0.7,
        n_bisect: int = 12,
        n_newton: int = 4,
        inverse_tol: float | None = None,
        max_extra_steps: int = 60,
    ):
        super().__init__()
        if not 0 < max_norm < math.sqrt(0.5):
            raise ValueError("max_norm must lie in (0, sqrt(2)/2) for the inverse bracket to hold")
        self.p0, self.p1, self.p2 = COLUMN_PERMUTATIONS[perm_index % 3]
        self.K, self.max_norm, self.aux_dim = K, max_norm, aux_dim
        self.n_bisect, self.n_newton = n_bisect, n_newton
        self.inverse_tol, self.max_extra_steps = inverse_tol, max_extra_steps
        self.net = ConditionerMLP(context_dim, 3 + aux_dim, 4 * K, hidden, n_blocks)

    @property
    def fixed_column(self) -> int:
        return self.p1

    def _params(self, y: Tensor, context: Tensor | None, aux: Tensor | None) -> tuple[Tensor, Tensor]:
        extra = y if aux is None else torch.cat((y, aux), dim=-1)
        out = self.net(context, extra)
        rho = F.softplus(out[..., : self.K])
        rho = rho / rho.sum(-1, keepdim=True)
        w = out[..., self.K :].reshape(out.shape[:-1] + (self.K, 3))
        w = w - (w * y[..., None, :]).sum(-1, keepdim=True) * y[..., None, :]
        w = self.max_norm * w / (1 + w.norm(dim=-1, keepdim=True))
        return rho, w

    def _plane(self, x: Tensor, y: Tensor, w: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """u = y x x and the centres' coordinates in the oriented plane basis (x, u)."""
        u = torch.linalg.cross(y, x, dim=-1)
        return u, (w * x[..., None, :]).sum(-1), (w * u[..., None, :]).sum(-1)

    def _assemble(self, x: Tensor, y: Tensor) -> Tensor:
        cols = [None, None, None]
        cols[self.p0], cols[self.p1], cols[self.p2] = x, y, torch.linalg.cross(x, y, dim=-1)
        return torch.stack(cols, dim=-1)

    def forward(self, R: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        x, y = R[..., self.p0], R[..., self.p1]
        rho, w = self._params(y, context, aux)
        u, w1, w2 = self._plane(x, y, w)
        one = torch.ones_like(x[..., 0])
        delta, dT = _circle_mobius(one, torch.zeros_like(one), w1, w2, rho)
        x_new = x * torch.cos(delta)[..., None] + u * torch.sin(delta)[..., None]
        return self._assemble(x_new, y), torch.log(dT)

    def inverse(self, Rz: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        xp, y = Rz[..., self.p0], Rz[..., self.p1]
        rho, w = self._params(y, context, aux)  # y is unchanged by the layer: same parameters as forward
        u, w1, w2 = self._plane(xp, y, w)

        # Unknown theta with x = Rot(y, -theta) x', plane coordinates (cos theta, -sin theta).
        # G(theta) = theta - Delta(x(theta)) is increasing (G' = T' > 0), G(-pi/2) < 0 < G(pi/2).
        def residual(theta, w1, w2, rho):
            delta, dT = _circle_mobius(torch.cos(theta), -torch.sin(theta), w1, w2, rho)
            return theta - delta, dT

        with torch.no_grad():
            w1d, w2d, rhod = w1.detach(), w2.detach(), rho.detach()
            lo = torch.full_like(w1d[..., 0], -0.5 * math.pi)
            hi = torch.full_like(lo, 0.5 * math.pi)
            for _ in range(self.n_bisect):
                mid = 0.5 * (lo + hi)
                neg = residual(mid, w1d, w2d, rhod)[0] < 0
                lo, hi = torch.where(neg, mid, lo), torch.where(neg, hi, mid)
            theta = 0.5 * (lo + hi)
            def newton(theta, lo, hi, w1d, w2d, rhod):
                g, dT = residual(theta, w1d, w2d, rhod)
                neg = g < 0
                lo, hi = torch.where(neg, theta, lo), torch.where(neg, hi, theta)
                step = theta - g / dT
                return torch.where((step >= lo) & (step <= hi), step, 0.5 * (lo + hi)), lo, hi

            for _ in range(self.n_newton):
                theta, lo, hi = newton(theta, lo, hi, w1d, w2d, rhod)
        # Final Newton step with the graph attached: value-wise one more refinement; gradient-wise
        # d theta = -dG / G' (implicit-function theorem), since G(theta*) = 0 and G' is detached.
        g, dT = residual(theta, w1, w2, rho)
        err = (g.detach() / dT.detach()).abs()
        tol = self.inverse_tol if self.inverse_tol is not None else default_inverse_tol(theta.dtype)
        bad = ~(err <= tol)  # NaN counts as not converged
        if bool(bad.any()):
            with torch.no_grad():
                for _ in range(self.max_extra_steps):
                    refined, lo2, hi2 = newton(theta, lo, hi, w1d, w2d, rhod)
                    theta = torch.where(bad, refined, theta)
                    lo, hi = torch.where(bad, lo2, lo), torch.where(bad, hi2, hi)
                    g_d, dT_d = residual(theta, w1d, w2d, rhod)
                    bad = bad & ~((g_d / dT_d).abs() <= tol)
                    if not bool(bad.any()):
                        break
            g, dT = residual(theta, w1, w2, rho)
            err = (g.detach() / dT.detach()).abs()
            if not bool((err <= tol).all()):
                worst = float(err.nan_to_num(float("inf")).max())
                raise InverseNotConverged(
                    f"Moebius inverse did not converge: {int((~(err <= tol)).sum())} of {err.numel()} angles have a "
                    f"Newton correction above {tol:.1e} rad after {self.n_bisect} bisections and "
                    f"{self.n_newton + self.max_extra_steps} Newton steps (worst {worst:.2e}; non-finite inputs or "
                    f"parameters give inf); dtype {theta.dtype}"
                )
        theta = theta - g / dT.detach()
        x = xp * torch.cos(theta)[..., None] - u * torch.sin(theta)[..., None]
        _, dT = _circle_mobius(torch.cos(theta), -torch.sin(theta), w1, w2, rho)
        return self._assemble(x, y), -torch.log(dT)


# --------------------------------------------------------------------------------------------
# Translation transforms
# --------------------------------------------------------------------------------------------


class ConditionalLULinear(Transform):
    """v -> W(context) v with W = P (I + L) (U + diag(sign * exp(s))), strict L / U and s from the MLP.

    P (a permutation) and sign come from the LU factorisation of a random orthogonal matrix made at
    construction (buffers), so at initialisation W is a signed permutation. logdet = sum(s).
    Inverse: W^-1 = U^-1 (I + L)^-1 P^T from triangular solves (closed form), once per context row.
    """

    def __init__(self, context_dim: int, dim: int = 3, hidden: int = 64, n_blocks: int = 2, generator=None):
        super().__init__()
        self.dim = dim
        Q = torch.linalg.qr(torch.randn(dim, dim, generator=generator, dtype=torch.float64))[0]
        P, _, U = torch.linalg.lu(Q)
        self.register_buffer("perm", P.to(torch.get_default_dtype()))
        self.register_buffer("sign", torch.sign(torch.diagonal(U)).to(torch.get_default_dtype()))
        rows, cols = torch.tril_indices(dim, dim, offset=-1)
        self.register_buffer("lower_idx", rows * dim + cols, persistent=False)
        rows, cols = torch.triu_indices(dim, dim, offset=1)
        self.register_buffer("upper_idx", rows * dim + cols, persistent=False)
        self.n_off = dim * (dim - 1) // 2
        self.net = ConditionerMLP(context_dim, 0, 2 * self.n_off + dim, hidden, n_blocks)

    def factors(self, context: Tensor | None) -> tuple[Tensor, Tensor, Tensor]:
        """(I + L, U + diag(sign e^s), s) with shapes (..., n, n), (..., n, n), (..., n)."""
        out = self.net(context)
        n, m = self.dim, self.n_off
        batch = out.shape[:-1]
        eye = torch.eye(n, dtype=out.dtype, device=out.device)
        L = out.new_zeros(batch + (n * n,)).index_copy(-1, self.lower_idx, out[..., :m]).reshape(batch + (n, n))
        U = out.new_zeros(batch + (n * n,)).index_copy(-1, self.upper_idx, out[..., m : 2 * m]).reshape(batch + (n, n))
        s = out[..., 2 * m :]
        return L + eye, U + torch.diag_embed(self.sign * torch.exp(s)), s

    def weight(self, context: Tensor | None) -> Tensor:
        L, U, _ = self.factors(context)
        return self.perm @ L @ U

    def forward(self, v: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        L, U, s = self.factors(context)
        z = ((self.perm @ L @ U) @ v[..., None])[..., 0]
        return z, s.sum(-1).expand(z.shape[:-1])

    def inverse(self, z: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        L, U, s = self.factors(context)
        eye = torch.eye(self.dim, dtype=L.dtype, device=L.device).expand(L.shape)
        L_inv = torch.linalg.solve_triangular(L, eye, upper=False, unitriangular=True)
        U_inv = torch.linalg.solve_triangular(U, eye, upper=True)
        v = ((U_inv @ L_inv @ self.perm.transpose(0, 1)) @ z[..., None])[..., 0]
        return v, (-s.sum(-1)).expand(v.shape[:-1])


class ActNorm(Transform):
    """Unconditional elementwise affine v -> (v + beta) * exp(a); logdet = sum(a).

    Data-dependent initialisation (beta = -mean, a = -log(std + 1e-6), unbiased std) happens on the
    first ``forward`` of a batch of >= 2 rows while the module is in training mode, or explicitly via
    `initialize`. The flag is a buffer, so it is saved in the state dict.
    """

    def __init__(self, dim: int = 3):
        super().__init__()
        self.log_scale = nn.Parameter(torch.zeros(dim))
        self.shift = nn.Parameter(torch.zeros(dim))
        self.register_buffer("initialized", torch.tensor(False))

    @torch.no_grad()
    def initialize(self, v: Tensor) -> None:
        v = v.reshape(-1, v.shape[-1])
        self.shift.copy_(-v.mean(0))
        self.log_scale.copy_(-torch.log(v.std(0) + 1e-6))
        self.initialized.fill_(True)

    def forward(self, v: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        if self.training and not bool(self.initialized) and v.reshape(-1, v.shape[-1]).shape[0] >= 2:
            self.initialize(v)
        z = (v + self.shift) * torch.exp(self.log_scale)
        return z, self.log_scale.sum().expand(v.shape[:-1])

    def inverse(self, z: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        v = z * torch.exp(-self.log_scale) - self.shift
        return v, (-self.log_scale.sum()).expand(z.shape[:-1])


class TranslationCoupling(Transform):
    """Coupling on v = [v_a (split), v_b]: v_b -> v_b * exp(s) + b, (s, b) = MLP([context, v_a, aux]).

    In the flow aux is the fixed rotation column of the paired Moebius layer, so the translation is
    conditioned on the rotation. ``affine=False`` (the spec) fixes s = 0: an additive coupling with
    logdet 0. ``affine=True`` uses a bounded s = 2 tanh(raw / 2), logdet = sum(s). Closed-form inverse.
    """

    def __init__(
        self,
        context_dim: int,
        dim: int = 3,
        split: int = 1,
        aux_dim: int = 0,
        affine: bool = False,
        hidden: int = 64,
        n_blocks: int = 2,
    ):
        super().__init__()
        if not 0 < split < dim:
            raise ValueError("split must be in (0, dim)")
        self.dim, self.split, self.affine, self.aux_dim = dim, split, affine, aux_dim
        n_out = (dim - split) * (2 if affine else 1)
        self.net = ConditionerMLP(context_dim, split + aux_dim, n_out, hidden, n_blocks)

    def _params(self, va: Tensor, context: Tensor | None, aux: Tensor | None) -> tuple[Tensor, Tensor]:
        extra = va if aux is None else torch.cat((va, aux), dim=-1)
        out = self.net(context, extra)
        nb = self.dim - self.split
        if self.affine:
            return 2 * torch.tanh(0.5 * out[..., :nb]), out[..., nb:]
        return torch.zeros_like(out), out

    def forward(self, v: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        va, vb = v[..., : self.split], v[..., self.split :]
        s, b = self._params(va, context, aux)
        return torch.cat((va, vb * torch.exp(s) + b), dim=-1), s.sum(-1)

    def inverse(self, z: Tensor, context: Tensor | None = None, aux: Tensor | None = None) -> tuple[Tensor, Tensor]:
        za, zb = z[..., : self.split], z[..., self.split :]
        s, b = self._params(za, context, aux)
        return torch.cat((za, (zb - b) * torch.exp(-s)), dim=-1), -s.sum(-1)
