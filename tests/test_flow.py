"""Conditional Moebius flow on SO(3) x R^3: bijections, exact inverse, densities, shapes, gradients.

Densities are w.r.t. Haar measure on SO(3) normalised to mass 1 times Lebesgue measure on R^3.
Networks are perturbed (`ConditionalSO3R3Flow.perturb_`) so that every layer is far from the
identity; float64 unless a test says otherwise.
"""

from __future__ import annotations

import copy
import functools
import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ragrasp.models.nets.flow import (
    LOG_SO3_VOLUME,
    ActNorm,
    ConditionalLULinear,
    ConditionalSO3R3Flow,
    FlowLatent,
    GraspTypeEmbedding,
    InverseNotConverged,
    MobiusCoupling,
    QuaternionAffine,
    TranslationCoupling,
    exp_map,
    geodesic_angle,
    log_map,
    matrix_to_quat,
    quat_to_matrix,
    random_rotation,
    uniform_log_prob,
)
from ragrasp.models.nets.flow.so3 import orthonormality_error, rotation_angle

F64 = torch.float64
CTX = 6  # context width of the test flows
HYP = settings(max_examples=25, deadline=None, derandomize=True)


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@functools.lru_cache(maxsize=None)
def make_flow(n_layers=6, K=8, scale=0.3, seed=0, dtype=F64, affine=False, embed=None, hidden=32):
    """A perturbed (far from identity) flow in eval mode, built once per argument set."""
    with torch.random.fork_rng():
        torch.manual_seed(seed)
        flow = ConditionalSO3R3Flow(
            CTX, n_layers, K, hidden, affine_translation_coupling=affine, context_embed_dim=embed, seed=seed
        )
    flow = flow.to(dtype).perturb_(scale, torch.Generator().manual_seed(seed + 1000))
    return flow.eval()


def gen(seed):
    return torch.Generator().manual_seed(seed)


def rand_batch(B, seed, dtype=F64, t_scale=0.3):
    g = gen(seed)
    return (
        random_rotation(B, g, dtype),
        torch.randn(B, 3, generator=g, dtype=dtype) * t_scale,
        torch.randn(B, CTX, generator=g, dtype=dtype),
    )


quats = arrays(np.float64, (6, 4), elements=st.floats(-1, 1)).filter(lambda a: (np.linalg.norm(a, axis=1) > 0.1).all())
trans = arrays(np.float64, (6, 3), elements=st.floats(-0.5, 0.5))
ctxs = arrays(np.float64, (6, CTX), elements=st.floats(-2, 2))


def _t(a):
    return torch.as_tensor(a, dtype=F64)


# ------------------------------------------------------------------ finite-difference helpers


def fd_logdet(fn, R, t, h=1e-5):
    """log|det| of the Jacobian of fn: (R, t) -> (R', t') in the charts R exp(w^) and t (per point)."""
    B, n = R.shape[0], t.shape[-1]
    d = 3 + n
    eye = torch.eye(d, dtype=R.dtype)
    steps = torch.cat((eye * h, -eye * h))  # (2d, d)
    Rp = (R[:, None] @ exp_map(steps[None, :, :3].expand(B, -1, -1))).reshape(-1, 3, 3)
    tp = (t[:, None] + steps[None, :, 3:]).reshape(-1, n)
    R0, t0 = fn(R, t)
    R1, t1 = fn(Rp, tp)
    R1, t1 = R1.reshape(B, 2 * d, 3, 3), t1.reshape(B, 2 * d, n)
    out = torch.cat((log_map(R0[:, None].transpose(-1, -2) @ R1), t1 - t0[:, None]), dim=-1)  # (B, 2d, d)
    J = (out[:, :d] - out[:, d:]).transpose(1, 2) / (2 * h)  # J[:, i, j] = d out_i / d in_j
    return torch.linalg.slogdet(J)[1]


def fd_logdet_rot(fn, R, h=1e-5):
    """Same for a map of rotations only (3x3 Jacobian)."""
    B = R.shape[0]
    eye = torch.eye(3, dtype=R.dtype)
    steps = torch.cat((eye * h, -eye * h))
    Rp = (R[:, None] @ exp_map(steps[None].expand(B, -1, -1))).reshape(-1, 3, 3)
    R0, R1 = fn(R), fn(Rp).reshape(B, 6, 3, 3)
    out = log_map(R0[:, None].transpose(-1, -2) @ R1)
    J = (out[:, :3] - out[:, 3:]).transpose(1, 2) / (2 * h)
    return torch.linalg.slogdet(J)[1]


# ------------------------------------------------------------------ SO(3) helpers


@HYP
@given(quats)
def test_quaternion_matrix_roundtrip(q):
    q = _t(q)
    q = q / q.norm(dim=-1, keepdim=True)
    R = quat_to_matrix(q)
    assert orthonormality_error(R).max() < 1e-14 and torch.allclose(torch.linalg.det(R), torch.ones(6, dtype=F64))
    q2 = matrix_to_quat(R)
    sign = torch.sign((q * q2).sum(-1, keepdim=True))
    assert (q2 * sign - q).abs().max() < 1e-12
    assert geodesic_angle(R, quat_to_matrix(q2)).max() < 1e-12


def test_so3_edge_cases_and_charts():
    half_turns = torch.tensor([[0.0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 1, 1, 1e-9], [1, 0, 0, 0]], dtype=F64)
    R = quat_to_matrix(half_turns)
    assert geodesic_angle(R, quat_to_matrix(matrix_to_quat(R))).max() < 1e-12
    assert torch.allclose(rotation_angle(R[:3]), torch.full((3,), math.pi, dtype=F64))
    w = torch.randn(50, 3, generator=gen(0), dtype=F64)
    w = w / w.norm(dim=-1, keepdim=True) * torch.rand(50, 1, generator=gen(1), dtype=F64) * 3.0
    assert (log_map(exp_map(w)) - w).abs().max() < 1e-12
    tiny = torch.tensor([[1e-9, 0, 0]], dtype=F64)
    angle = geodesic_angle(torch.eye(3, dtype=F64)[None], exp_map(tiny))
    assert torch.allclose(angle, torch.tensor([1e-9], dtype=F64), rtol=1e-6)
    # matrix_to_quat is differentiable everywhere (no NaN through the unused branches)
    Rg = R.clone().requires_grad_(True)
    matrix_to_quat(Rg).sum().backward()
    assert torch.isfinite(Rg.grad).all()


def test_uniform_rotations_are_haar():
    """Haar: the angle has density (1 - cos a)/pi, so E[a] = pi/2 + 2/pi and E[R] = 0."""
    R = random_rotation(40000, gen(3), F64)
    a = rotation_angle(R)
    assert abs(a.mean().item() - (math.pi / 2 + 2 / math.pi)) < 0.01
    assert R.mean(0).abs().max() < 0.015
    assert uniform_log_prob(R[:3]).eq(0).all()
    riemann = uniform_log_prob(R[:3], normalized=False)
    assert torch.allclose(riemann, torch.full((3,), -math.log(8 * math.pi**2), dtype=F64))
    assert LOG_SO3_VOLUME == pytest.approx(math.log(8 * math.pi**2))


# ------------------------------------------------------------------ single bijections


def _rot_transforms():
    torch.manual_seed(5)
    out = [QuaternionAffine(CTX, hidden=32)] + [MobiusCoupling(i, CTX, 1, K=8, hidden=32) for i in range(3)]
    return [m.double() for m in out]


def _perturb(module, scale, seed):
    g = gen(seed)
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn(p.shape, generator=g, dtype=p.dtype) * scale)
    return module


@pytest.mark.parametrize("k", range(4))
def test_rotation_transform_roundtrip_and_fd_logdet(k):
    m = _perturb(_rot_transforms()[k], 0.3, k)
    R, t, c = rand_batch(64, 10 + k)
    aux = t[:, :1] if isinstance(m, MobiusCoupling) else None
    z, ld = m(R, c, aux)
    x, ld_inv = m.inverse(z, c, aux)
    assert geodesic_angle(R, x).max() < 1e-12
    assert (ld + ld_inv).abs().max() < 1e-12
    assert torch.equal(m.log_abs_det_jacobian(R, c, aux), ld)
    assert geodesic_angle(R, z).mean() > 0.05  # non-trivial
    def fn(Rr):  # the FD helper evaluates 6 perturbations per point, point-major
        rep = Rr.shape[0] // 64
        return m(Rr, c.repeat_interleave(rep, 0), None if aux is None else aux.repeat_interleave(rep, 0))[0]

    fd = fd_logdet_rot(fn, R)
    assert (fd - ld).abs().max() < 1e-6


def test_mobius_inverse_at_the_saturation_limit():
    """|w_k| -> 0.7 and a peaked mixture: the bracket and Newton still give an exact inverse."""
    torch.manual_seed(0)
    m = MobiusCoupling(1, CTX, 1, K=4, hidden=16).double()
    with torch.no_grad():
        m.net.last.weight.normal_(0, 30.0)
        m.net.last.bias.normal_(0, 30.0)
    R, t, c = rand_batch(2000, 7)
    k = m.fixed_column  # perm 1: moves column 1, keeps column 2
    rho, w = m._params(R[:, :, k], c, t[:, :1])
    assert w.norm(dim=-1).max() > 0.69
    z, ld = m(R, c, t[:, :1])
    x, ld_inv = m.inverse(z, c, t[:, :1])
    assert geodesic_angle(R, x).max() < 1e-11 and (ld + ld_inv).abs().max() < 1e-10
    # the rotation is about the kept column, and the kept column is unchanged
    assert k == 2 and torch.equal(z[:, :, k], R[:, :, k])
    assert geodesic_angle(R, z).max() < 2 * math.asin(0.7) + 1e-9


def _saturated_mobius(dtype=F64, **kw):
    torch.manual_seed(0)
    m = MobiusCoupling(1, CTX, 1, K=4, hidden=16, **kw).to(dtype)
    with torch.no_grad():
        m.net.last.weight.normal_(0, 30.0)
        m.net.last.bias.normal_(0, 30.0)
    return m


@pytest.mark.parametrize("dtype,tol", [(F64, 1e-12), (torch.float32, 2e-5)])
def test_mobius_inverse_iterates_to_its_tolerance(dtype, tol):
    """A starved first budget (1 bisection, no Newton) still ends within the default tolerance,
    because the inverse keeps iterating until the residual is below it; a budget that cannot get
    there fails loudly instead of returning an inexact rotation."""
    R, t, c = (x.to(dtype) for x in rand_batch(2000, 7))
    exact = _saturated_mobius(dtype)
    z, _ = exact(R, c, t[:, :1])
    x_ref = exact.inverse(z, c, t[:, :1])[0].detach()
    starved = _saturated_mobius(dtype, n_bisect=1, n_newton=0)
    x, _ = starved.inverse(z, c, t[:, :1])
    x = x.detach()
    assert float(geodesic_angle(R.double(), x.double()).max()) < (1e-11 if dtype == F64 else 1e-4)
    assert float(geodesic_angle(x_ref.double(), x.double()).max()) < 10 * tol
    with pytest.raises(InverseNotConverged, match="did not converge"):
        _saturated_mobius(dtype, n_bisect=1, n_newton=0, max_extra_steps=0).inverse(z, c, t[:, :1])
    with pytest.raises(InverseNotConverged, match="did not converge"):  # a tolerance below float64 rounding
        _saturated_mobius(dtype, inverse_tol=1e-30, max_extra_steps=3).inverse(z, c, t[:, :1])
    bad = c.clone()
    bad[0, 0] = float("nan")  # a NaN context is reported, not ranked last
    with pytest.raises(InverseNotConverged):
        exact.inverse(z, bad, t[:, :1])


def test_default_budget_already_meets_the_tolerance():
    """The default budget (12 bisections + 4 Newton steps) converges on a perturbed 24-layer flow in
    both dtypes, so the checked inverse returns exactly what the fixed-budget one returned."""
    for dtype in (F64, torch.float32):
        flow = make_flow(n_layers=24, K=32, dtype=dtype)
        z = flow.sample_latent((500,), gen(3))
        c = torch.randn(500, CTX, generator=gen(4), dtype=dtype)
        for m in flow.mobius:
            m.max_extra_steps = 0  # any angle above the tolerance after the first budget now raises
        try:
            flow.from_latent(z, c)
        finally:
            for m in flow.mobius:
                m.max_extra_steps = 60


@pytest.mark.parametrize("kind", ["lu", "actnorm", "additive", "affine"])
def test_translation_transform_roundtrip_and_fd_logdet(kind):
    torch.manual_seed(1)
    m = {
        "lu": lambda: ConditionalLULinear(CTX, 3, hidden=32),
        "actnorm": lambda: ActNorm(3),
        "additive": lambda: TranslationCoupling(CTX, 3, 1, aux_dim=3, hidden=32),
        "affine": lambda: TranslationCoupling(CTX, 3, 1, aux_dim=3, affine=True, hidden=32),
    }[kind]()
    m = _perturb(m.double(), 0.1, 2).eval()
    R, t, c = rand_batch(32, 20)
    aux = R[:, :, 0]
    z, ld = m(t, c, aux)
    x, ld_inv = m.inverse(z, c, aux)
    assert (x - t).abs().max() < 1e-13 and (ld + ld_inv).abs().max() < 1e-13
    J = torch.func.vmap(torch.func.jacrev(lambda v, cc, a: m(v[None], cc[None], a[None])[0][0]))(t, c, aux)
    assert (torch.linalg.slogdet(J)[1] - ld).abs().max() < 1e-12


# ------------------------------------------------------------------ the full flow


@HYP
@given(quats, trans, ctxs)
def test_roundtrip_float64(q, t, c):
    flow = make_flow()
    R = quat_to_matrix(_t(q))
    t, c = _t(t), _t(c)
    with torch.no_grad():
        lat = flow.forward_to_latent(R, t, c)
        R2, t2 = flow.from_latent(lat, c)
    assert geodesic_angle(R, R2).max() < 1e-5 and (t - t2).abs().max() < 1e-6
    assert geodesic_angle(R, R2).max() < 1e-8 and (t - t2).abs().max() < 1e-9  # typical: ~1e-13


def test_roundtrip_spec_size_float64():
    """24 layers, K = 32, hidden 64 (the spec's size), 400 random grasps and contexts."""
    flow = make_flow(n_layers=24, K=32, scale=0.1, hidden=64)
    R, t, c = rand_batch(400, 30)
    with torch.no_grad():
        lat = flow.forward_to_latent(R, t, c)
        R2, t2 = flow.from_latent(lat, c)
    assert geodesic_angle(R, lat.rot).mean() > 1.0  # the network is far from the identity
    assert geodesic_angle(R, R2).max() < 1e-10 and (t - t2).abs().max() < 1e-11


def test_roundtrip_float32():
    """The training dtype: the inverse stays within ~1e-4 rad (float32 round-off times the conditioning)."""
    flow = make_flow(n_layers=24, K=32, scale=0.1, hidden=64, dtype=torch.float32)
    R, t, c = rand_batch(400, 31, torch.float32)
    with torch.no_grad():
        lat = flow.forward_to_latent(R, t, c)
        R2, t2 = flow.from_latent(lat, c)
        lp32 = flow.log_prob(R, t, c)
        lp64 = make_flow(n_layers=24, K=32, scale=0.1, hidden=64).log_prob(R.double(), t.double(), c.double())
    assert R2.dtype == torch.float32
    assert geodesic_angle(R, R2).max() < 1e-4 and (t - t2).abs().max() < 1e-4
    assert (lp32.double() - lp64).abs().max() < 1e-2


@pytest.mark.parametrize("variant", [{}, {"affine": True}, {"embed": 4}])
def test_log_density_matches_finite_difference_change_of_variables(variant):
    flow = make_flow(n_layers=4, K=8, **variant)
    R, t, c = rand_batch(24, 40)
    with torch.no_grad():
        _, _, ldj = flow._forward(*flow._prepare(R, t, c)[:3])
        fd = fd_logdet(lambda Rr, tt: flow.forward_to_latent(Rr, tt, c.repeat_interleave(Rr.shape[0] // 24, 0)), R, t)
        lp = flow.log_prob(R, t, c)
        zt = flow.forward_to_latent(R, t, c).trans
    assert ldj.abs().mean() > 0.3  # the Jacobian is far from volume-preserving
    assert (fd - ldj).abs().max() < 1e-5
    expected = fd - 0.5 * (zt * zt).sum(-1) - 1.5 * math.log(2 * math.pi)
    assert (lp - expected).abs().max() < 1e-5


def _student_t_logpdf(x, mu, L, nu):
    d = x.shape[-1]
    z = torch.linalg.solve_triangular(L, (x - mu)[..., None], upper=False)[..., 0]
    return (
        math.lgamma((nu + d) / 2) - math.lgamma(nu / 2) - d / 2 * math.log(nu * math.pi)
        - torch.log(torch.diagonal(L)).sum() - (nu + d) / 2 * torch.log1p((z * z).sum(-1) / nu)
    )  # fmt: skip


@pytest.mark.parametrize("ctx_seed", [0, 1])
def test_density_integrates_to_one(ctx_seed):
    """Importance sampling with N = 200 000: R ~ Haar (q_R = 1) x t ~ multivariate Student-t (3 dof,
    location/scale from the flow's samples, heavier-tailed than any Gaussian-tailed target):
    mean of p/q = 1 within 5 % (measured 1.001 and 1.003, standard errors 0.007 and 0.004)."""
    flow = make_flow(n_layers=2, K=4, scale=0.2, seed=3)
    c = torch.randn(CTX, generator=gen(50 + ctx_seed), dtype=F64)
    with torch.no_grad():
        _, ts, _ = flow.sample(4000, c, gen(60))
        mu, L, nu = ts.mean(0), torch.linalg.cholesky(torch.cov(ts.T)), 3.0
        N = 200_000
        g = gen(70 + ctx_seed)
        R = random_rotation(N, g, F64)
        chi2 = (torch.randn(N, 3, generator=g, dtype=F64) ** 2).sum(-1)  # chi^2 with nu = 3 dof
        t = mu + (torch.randn(N, 3, generator=g, dtype=F64) @ L.T) / torch.sqrt(chi2 / nu)[:, None]
        w = torch.exp(flow.log_prob(R, t, c) - _student_t_logpdf(t, mu, L, nu))
    mean, stderr = w.mean().item(), (w.std() / math.sqrt(N)).item()
    assert abs(mean - 1) < 0.05, (mean, stderr)
    assert stderr < 0.02


def test_sample_then_log_prob_is_consistent():
    flow = make_flow()
    c = torch.randn(2, 3, CTX, generator=gen(80), dtype=F64)
    with torch.no_grad():
        R, t, lp = flow.sample(7, c, gen(81))
        assert R.shape == (7, 2, 3, 3, 3) and t.shape == (7, 2, 3, 3) and lp.shape == (7, 2, 3)
        assert (flow.log_prob(R, t, c) - lp).abs().max() < 1e-9
        # the same generator state gives the same latents, which the forward pass recovers exactly
        lat = flow.sample_latent((7, 2, 3), gen(81))
        lat2 = flow.forward_to_latent(R, t, c)
        assert geodesic_angle(lat.rot, lat2.rot).max() < 1e-10 and (lat.trans - lat2.trans).abs().max() < 1e-10
        # reproducible with a seeded generator
        assert torch.equal(flow.sample(7, c, gen(81))[0], R)


def test_batch_shapes_broadcast():
    flow = make_flow(n_layers=3, K=4)
    R, t, c = rand_batch(6, 90)
    R, t = R.reshape(2, 3, 3, 3), t.reshape(2, 3, 3)
    c = c[:3]  # (3, D) broadcasts against the (2, 3) batch
    with torch.no_grad():
        lp = flow.log_prob(R, t, c)
        assert lp.shape == (2, 3)
        ref = flow.log_prob(R.reshape(6, 3, 3), t.reshape(6, 3), c.repeat(2, 1)).reshape(2, 3)
        assert (lp - ref).abs().max() < 1e-12
        lat = flow.forward_to_latent(R, t, c)
        assert lat.rot.shape == (2, 3, 3, 3) and lat.trans.shape == (2, 3, 3)
        R2, t2 = flow.from_latent(lat, c)
        assert R2.shape == (2, 3, 3, 3) and geodesic_angle(R, R2).max() < 1e-10
        # a single (D,) context for all grasps, and unbatched inputs
        assert flow.log_prob(R, t, c[0]).shape == (2, 3)
        assert flow.log_prob(R[0, 0], t[0, 0], c[0]).shape == ()
        Rs, ts, lps = flow.sample(4, c[0], gen(1))
        assert Rs.shape == (4, 3, 3) and ts.shape == (4, 3) and lps.shape == (4,)
    with pytest.raises(ValueError):
        flow.log_prob(R, t, torch.zeros(3, CTX + 1, dtype=F64))


def test_reconditioning_on_another_context():
    """RAGrasp eq. 12-13: encode under the training object's context, decode under the test object's."""
    flow = make_flow(n_layers=8, K=8)
    R, t, c1 = rand_batch(50, 100)
    c2 = torch.randn(50, CTX, generator=gen(101), dtype=F64)
    with torch.no_grad():
        lat = flow.forward_to_latent(R, t, c1)
        Ra, ta = flow.from_latent(lat, c1)
        Rb, tb = flow.from_latent(lat, c2)
        lat_b = flow.forward_to_latent(Rb, tb, c2)
    assert geodesic_angle(R, Ra).max() < 1e-8 and (t - ta).abs().max() < 1e-9
    assert geodesic_angle(R, Rb).min() > 1e-3 and geodesic_angle(R, Rb).mean() > 0.1
    assert (t - tb).norm(dim=-1).min() > 1e-4
    assert geodesic_angle(lat.rot, lat_b.rot).max() < 1e-8 and (lat.trans - lat_b.trans).abs().max() < 1e-9


def test_gradients_reach_all_parameters_and_the_context():
    flow = copy.deepcopy(make_flow(n_layers=3, K=4, embed=5, affine=True)).train()
    emb = GraspTypeEmbedding(40, 4).double()
    R, t, c = rand_batch(16, 110)
    f = c[:, :2].clone().requires_grad_(True)
    ctx = torch.cat((f, emb(torch.arange(16) % 7)), dim=-1)
    flow.log_prob(R, t, ctx).mean().backward()
    for name, p in flow.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().max() > 0, name
    assert f.grad.abs().max() > 0
    assert emb.embedding.weight.grad[:7].abs().sum(-1).min() > 0 and emb.embedding.weight.grad[7:].abs().max() == 0


def test_inverse_gradients_are_exact():
    """Gradients through the numerical inverse (implicit-function step) match finite differences."""
    flow = make_flow(n_layers=2, K=4, hidden=16)
    lat = flow.sample_latent((3,), gen(120))
    c = torch.randn(3, CTX, generator=gen(121), dtype=F64, requires_grad=True)

    def decode(cc):
        R, t = flow.from_latent(lat, cc)
        return torch.cat((R.reshape(3, 9), t), dim=-1)

    assert torch.autograd.gradcheck(decode, (c,), eps=1e-6, atol=1e-6)
    # and the sampled log-likelihood is differentiable w.r.t. the parameters
    _, _, lp = flow.sample(5, c.detach(), gen(122))
    (g,) = torch.autograd.grad(lp.sum(), flow.mobius[0].net.last.weight)
    assert torch.isfinite(g).all() and g.abs().max() > 0


def test_actnorm_data_init_and_state_dict():
    with torch.random.fork_rng():
        torch.manual_seed(0)
        flow = ConditionalSO3R3Flow(CTX, n_layers=2, K=4, hidden=16).double()
    R, t, c = rand_batch(500, 130, t_scale=0.05)
    t = t + torch.tensor([0.3, -0.1, 0.2], dtype=F64)
    flow.train()
    flow.log_prob(R, t, c)  # first training call initialises every ActNorm
    assert all(bool(m.initialized) for m in flow.actnorm)
    with torch.no_grad():
        t1 = flow.trans_linear[0](t, c)[0]
        z = flow.actnorm[0](t1)[0]
    assert z.mean(0).abs().max() < 1e-9 and (z.std(0) - 1).abs().max() < 1e-3  # std + 1e-6 in the init
    clone = ConditionalSO3R3Flow(CTX, n_layers=2, K=4, hidden=16, seed=99).double()
    clone.load_state_dict(flow.state_dict())
    flow.eval(), clone.eval()
    with torch.no_grad():
        assert torch.equal(flow.log_prob(R, t, c), clone.log_prob(R, t, c))
    flow.initialize_actnorm(R, t * 2, c)
    assert all(bool(m.initialized) for m in flow.actnorm) and not flow.training


def test_grasp_type_embedding():
    emb = GraspTypeEmbedding(n_types=40, dim=8)
    ids = torch.tensor([[1, 2], [33, 1]])
    out = emb(ids)
    assert out.shape == (2, 2, 8) and torch.equal(out[0, 0], out[1, 1])
    off = GraspTypeEmbedding(40, 8, disabled=True)
    assert torch.equal(off(ids), off.embedding.weight[0].expand(2, 2, 8))
    with pytest.raises(ValueError):
        emb(torch.tensor([40]))
