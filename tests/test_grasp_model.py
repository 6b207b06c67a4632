"""The nflow grasp model, its heads and the diffusion baseline: shapes, losses, top-k, exact
re-conditioning, valid 29-vectors. Small networks, one thread, float64 where exactness is tested."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ragrasp.hand.kinematics import within_limits
from ragrasp.models.generators import GraspBatch, GraspDiffusionModel, GraspFlowModel, build_model, model_config
from ragrasp.models.nets.denoiser import Denoiser, cosine_betas
from ragrasp.models.nets.flow.so3 import geodesic_angle, random_quaternion, random_rotation
from ragrasp.models.nets.heads import PoseHeads, pose_to_rt, proper_svd
from ragrasp.sim.grasp_set import GraspSet

SMALL = dict(encoder={"out_dim": 32, "n_centres": (16, 4), "k_neighbours": (8, 4), "sa1_widths": (16, 16),
                      "sa2_widths": (32, 32), "global_widths": (32,)},
             type_dim=8, flow_layers=3, flow_K=6, flow_hidden=24, head_hidden=32, diffusion_hidden=(32, 16),
             diffusion_norm_batches=3)  # fmt: skip


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def make_model(kind="nflow", seed=0, perturb=True, **kw) -> torch.nn.Module:
    torch.manual_seed(seed)
    model = build_model(model_config(kind=kind, **{**SMALL, **kw}))
    if perturb and kind == "nflow":
        model.flow.perturb_(0.3, torch.Generator().manual_seed(seed))
    return model.eval()


def clouds(B=3, N=128, seed=0) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return (torch.rand(B, N, 3, generator=g) - 0.5) * 0.1


def poses(B, seed=0, dtype=torch.float32) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    q = random_quaternion(B, g, dtype)
    t = 0.1 * torch.randn(B, 3, generator=g, dtype=dtype)
    j = 0.3 * torch.rand(B, 22, generator=g, dtype=dtype)
    return torch.cat((t, q, j), -1)


def batch(B=4, seed=0) -> GraspBatch:
    sq = poses(B, seed)
    pre = sq.clone()
    pre[:, :3] -= 0.02
    return GraspBatch(clouds(B, seed=seed), pre, sq.clone(), sq, torch.arange(B) % 3 + 1)


def test_shapes_and_loss_parts():
    model = make_model(perturb=False).train()
    loss, parts = model.loss(batch())
    assert loss.shape == () and torch.isfinite(loss)
    assert set(parts) == {"nll", "trans", "rot", "joint"}
    assert torch.allclose(loss, sum(parts.values()))
    loss.backward()
    assert all(p.grad is not None for p in model.encoder.parameters())  # end to end, no stop-gradient

    model.eval()
    out = model.sample(clouds(3), torch.tensor([[1, 2]] * 3), n=12, keep=4, generator=torch.Generator().manual_seed(0))
    assert out.pregrasp.shape == out.grasp.shape == out.squeeze.shape == (3, 2, 4, 29)
    assert out.log_prob.shape == (3, 2, 4) and out.latent_rot.shape == (3, 2, 4, 3, 3)
    assert bool((out.log_prob[..., :-1] >= out.log_prob[..., 1:]).all())  # sorted, best first
    single = model.sample(clouds(3), torch.tensor([1, 2, 3]), n=5, keep=2)
    assert single.grasp.shape == (3, 2, 29)


def test_nll_clamp():
    model = make_model(perturb=False, nll_clamp=-1e9).train()  # every NLL is above the clamp
    loss, parts = model.loss(batch())
    assert parts["nll"].item() == pytest.approx(-1e9)


def test_topk_is_the_k_highest_flow_log_likelihoods():
    model = make_model()
    pts, types = clouds(2), torch.tensor([[1, 5]] * 2)
    gens = lambda: [torch.Generator().manual_seed(10 + b) for b in range(2)]  # noqa: E731
    everything = model.sample(pts, types, n=30, keep=30, generator=gens())
    top = model.sample(pts, types, n=30, keep=7, generator=gens())
    expected = everything.log_prob.sort(dim=-1, descending=True).values[..., :7]
    assert torch.equal(top.log_prob, expected)
    # the ranking score is the flow's log p of the squeeze wrist pose (R_s, t_s), nothing else
    R, t, _ = pose_to_rt(top.squeeze)
    with torch.no_grad():
        lp = model.exact_copy().log_prob(pts, types, R, t)
    assert torch.allclose(lp, top.log_prob, atol=2e-3, rtol=1e-4)
    # per-object generators: an object's samples do not depend on its batch neighbours
    alone = model.sample(pts[1:], types[1:], n=30, keep=7, generator=gens()[1:])
    assert torch.allclose(alone.log_prob[0], top.log_prob[1], atol=1e-5)


def test_reconditioning_round_trip_float64():
    model = make_model(seed=3)
    pts, types = clouds(2, seed=1), torch.tensor([2, 7])
    g = torch.Generator().manual_seed(5)
    R = random_rotation((2, 50), g, torch.float64)
    t = 0.1 * torch.randn(2, 50, 3, generator=g, dtype=torch.float64)
    lat = model.latents_of((R, t), pts, types)
    assert lat.rot.dtype == torch.float64 and lat.rot.shape == (2, 50, 3, 3)
    dec = model.decode(lat, pts, types)
    R2, t2, _ = pose_to_rt(dec.squeeze)
    assert float(geodesic_angle(R, R2).max()) < 1e-5
    assert float((t - t2).abs().max()) < 1e-6
    # the same through 29-vectors sampled by the model
    s = model.sample(pts, types, n=20, keep=5)
    lat = model.latents_of(s.squeeze, pts, types)
    back = model.decode(lat, pts, types)
    R0, t0, _ = pose_to_rt(s.squeeze)
    R1, t1, _ = pose_to_rt(back.squeeze)
    assert float(geodesic_angle(R0, R1).max()) < 1e-5 and float((t0 - t1).abs().max()) < 1e-6
    # re-conditioning: latents of object A decoded under object B are B's grasps of those latents
    other = clouds(2, seed=9)
    moved = model.decode(lat, other, types)
    assert float((moved.squeeze - back.squeeze).abs().max()) > 1e-4
    again = model.latents_of(moved.squeeze, other, types)
    assert float(geodesic_angle(again.rot, lat.rot).max()) < 1e-5
    assert float((again.trans - lat.trans).abs().max()) < 1e-6


def test_exact_copy_follows_the_parameters():
    model = make_model(perturb=False).train()
    first = model.exact_copy()
    assert model.exact_copy() is first and first.dtype == torch.float64
    opt = torch.optim.SGD(model.trainable_parameters(), lr=0.1)
    loss, _ = model.loss(batch())
    loss.backward()
    opt.step()
    second = model.exact_copy()
    assert second is not first
    assert torch.allclose(second.heads.net.last.weight, model.heads.net.last.weight.double())


@pytest.mark.parametrize("kind", ["nflow", "diffusion"])
def test_samples_are_valid_29_vectors(kind):
    model = make_model(kind)
    out = model.sample(clouds(2), torch.tensor([[1, 3]] * 2), n=8, keep=3)
    for key in ("pregrasp", "grasp", "squeeze"):
        arr = getattr(out, key).reshape(-1, 29).numpy()
        assert arr.dtype == np.float64 and np.isfinite(arr).all()
        np.testing.assert_allclose(np.linalg.norm(arr[:, 3:7], axis=1), 1.0, atol=1e-12)
        assert (arr[:, 3] >= 0).all()
        assert within_limits(arr).all()
    flat = lambda k: getattr(out, k).reshape(-1, 29).numpy()  # noqa: E731
    GraspSet(["obj"] * 12, [0.08] * 12, flat("pregrasp"), flat("grasp"), flat("squeeze"))


@pytest.mark.parametrize("frame", ["squeeze", "world"])
def test_heads_layout_inverts(frame):
    """If the MLP output equals the targets, predict() reproduces the trajectory poses."""
    heads = PoseHeads(5, frame=frame, clamp_joints=False).double()
    sq = poses(6, seed=2, dtype=torch.float64)
    pre, grasp = poses(6, seed=3, dtype=torch.float64), poses(6, seed=4, dtype=torch.float64)
    R_s, t_s, _ = pose_to_rt(sq)
    target = heads.targets(R_s, t_s, pre, grasp, sq)
    assert target.shape == (6, 90)
    heads.raw = lambda c, R, t: target  # type: ignore[method-assign]
    out = heads.predict(torch.zeros(6, 5, dtype=torch.float64), R_s, t_s)
    for got, want in zip(out, (pre, grasp, sq)):
        np.testing.assert_allclose(got[:, :3], want[:, :3], atol=1e-12)
        assert float(geodesic_angle(quat(got), quat(want)).max()) < 1e-7
        np.testing.assert_allclose(got[:, 7:], want[:, 7:], atol=1e-12)
    if frame == "squeeze":  # a zero output means "same wrist as the squeeze pose"
        heads.raw = lambda c, R, t: torch.zeros(6, 90, dtype=torch.float64)  # type: ignore[method-assign]
        p, _, _ = heads.predict(torch.zeros(6, 5, dtype=torch.float64), R_s, t_s)
        np.testing.assert_allclose(p[:, :3], sq[:, :3], atol=1e-12)


def quat(pose):
    return pose_to_rt(pose)[0]


def test_proper_svd_projects_to_so3():
    A = torch.randn(100, 3, 3, generator=torch.Generator().manual_seed(0))
    R = proper_svd(A)
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.allclose(R.transpose(-1, -2) @ R, eye.expand_as(R), atol=1e-12)
    assert torch.allclose(torch.linalg.det(R), torch.ones(100, dtype=torch.float64))
    Q = random_rotation(10, torch.Generator().manual_seed(1), torch.float64)
    assert torch.allclose(proper_svd(Q), Q, atol=1e-12)


def test_diffusion_denoiser_trace_is_exact():
    for hidden in ((16, 8), (16, 8, 8)):
        d = Denoiser(6, hidden).double()
        x = torch.randn(7, 12, dtype=torch.float64)
        h = d.cond(torch.randn(7, 6, dtype=torch.float64))
        v, tr = d.value_and_trace(x, h)
        J = torch.func.vmap(torch.func.jacrev(d))(x, h)
        assert torch.allclose(v, d(x, h))
        assert torch.allclose(tr, J.diagonal(dim1=-2, dim2=-1).sum(-1), atol=1e-10)
    betas = cosine_betas(128)
    assert betas.shape == (128,) and float(betas.max()) <= 0.999 and bool((betas > 0).all())


def test_diffusion_trains_a_few_steps_and_samples():
    torch.manual_seed(0)
    model = make_model("diffusion").train()
    assert isinstance(model, GraspDiffusionModel) and not hasattr(model, "latents_of")
    opt = torch.optim.AdamW(model.trainable_parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(0)
    b = batch(8)
    losses = []
    for _ in range(25):
        loss, parts = model.loss(b, gen)
        assert set(parts) == {"diffusion", "trans", "rot", "joint"}
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert int(model.norm_updates) == 3  # frozen after diffusion_norm_batches
    assert np.mean(losses[-5:]) < np.mean(losses[:5])
    out = model.sample(clouds(2), torch.tensor([1, 2]), n=10, keep=4, generator=torch.Generator().manual_seed(1))
    assert out.squeeze.shape == (2, 4, 29) and out.latent_rot is None
    assert bool((out.log_prob[..., :-1] >= out.log_prob[..., 1:]).all())
    assert model.timesteps() == [108, 96, 84, 72, 60, 48, 36, 24, 12, 0]


def test_flow_model_rejects_wrong_kind_and_bad_encoder_keys():
    with pytest.raises(ValueError):
        GraspFlowModel(model_config(kind="diffusion"))
    with pytest.raises(ValueError, match="unknown encoder"):
        model_config(encoder={"bogus": 1}).encoder_config()


def test_registry_and_per_kind_configs():
    from ragrasp.errors import ConfigError
    from ragrasp.models.generators import DiffusionConfig, NFlowConfig, registered_kinds

    assert registered_kinds() == ["diffusion", "nflow"]
    with pytest.raises(ValueError, match=r"registered kinds: \['diffusion', 'nflow'\]"):
        model_config(kind="selector")
    # a flat dict keeps the fields of its kind; the class itself refuses another kind's field
    flow_cfg = model_config(kind="nflow", flow_layers=3, diffusion_hidden=(8,))
    diff_cfg = model_config(kind="diffusion", flow_layers=3, diffusion_hidden=(8,))
    assert isinstance(flow_cfg, NFlowConfig) and flow_cfg.flow_layers == 3 and not hasattr(flow_cfg, "diffusion_hidden")
    assert isinstance(diff_cfg, DiffusionConfig) and diff_cfg.diffusion_hidden == (8,) and not hasattr(diff_cfg, "flow_layers")
    with pytest.raises(Exception, match="diffusion_hidden"):
        NFlowConfig(diffusion_hidden=(8,))
    with pytest.raises(ConfigError, match="unknown key 'flow_layer'"):
        model_config(kind="nflow", flow_layer=3)
    assert type(build_model(diff_cfg)) is GraspDiffusionModel and build_model({"kind": "nflow", **SMALL}).kind == "nflow"


def test_conditioned_distribution_matches_the_model_calls():
    model = make_model(seed=4)
    pts, types = clouds(2, seed=2), torch.tensor([1, 3])
    dist = model.condition(pts, types)
    a = dist.sample(12, 4, [torch.Generator().manual_seed(i) for i in range(2)])
    b = model.sample(pts, types, n=12, keep=4, generator=[torch.Generator().manual_seed(i) for i in range(2)])
    assert torch.equal(a.squeeze, b.squeeze) and torch.equal(a.log_prob, b.log_prob)
    R, t, _ = pose_to_rt(b.squeeze.float())
    assert torch.allclose(dist.log_prob((R, t)), model.log_prob(pts, types, R, t))
    exact = model.condition(pts, types, exact=True)
    lat = exact.latents(b.squeeze)
    ref = model.latents_of(b.squeeze, pts, types)
    assert torch.equal(lat.rot, ref.rot) and torch.equal(lat.trans, ref.trans)
    back = exact.decode(lat)
    assert float((back.squeeze[..., :3] - b.squeeze[..., :3]).abs().max()) < 1e-5
    diff = make_model("diffusion")
    assert not diff.condition(pts, types).has_inverse
    with pytest.raises(NotImplementedError, match="no exact inverse"):
        diff.condition(pts, types).latents(b.squeeze)


def test_sampler_bench_round_trip_reports_nan_as_a_failure():
    from ragrasp.bench.sampler import roundtrip, worst

    value, bad = worst([torch.tensor([1e-3, float("nan")]), torch.tensor([5.0])])
    assert bad == 1 and value != value  # NaN stays NaN (max(x, nan) would have kept 5.0)
    assert worst([torch.tensor([1e-3, 2e-3], dtype=torch.float64)]) == (2e-3, 0)
    model = make_model(seed=6)
    res = roundtrip(model, clouds(2, seed=3), torch.tensor([[1, 2], [3, 4]]), n=16, keep=4, seed=0)
    assert res["inverse_roundtrip_rad_nonfinite"] == 0 and res["float32_roundtrip_rad_nonfinite"] == 0
    assert res["inverse_roundtrip_max_rad"] < 1e-9 and res["inverse_roundtrip_max_m"] < 1e-10
    assert 0 < res["float32_roundtrip_max_rad"] < 1e-2 and 0 < res["float32_latent_roundtrip_max_rad"] < 1e-1
