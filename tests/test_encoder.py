"""Object encoder: shapes, permutation invariance, determinism, FPS/kNN, retrieval, SupCon."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ragrasp.models.contrastive import ContrastiveConfig, train_contrastive
from ragrasp.models.nets.encoder import (
    EncoderConfig,
    ObjectEncoder,
    encode_points,
    farthest_point_sample,
    knn_indices,
    nearest_neighbour,
    retrieval_rate,
    squared_l2,
    supcon_loss,
)

SMALL = EncoderConfig(out_dim=32, n_centres=(32, 8), k_neighbours=(8, 4), sa1_widths=(16, 16),
                      sa2_widths=(32,), global_widths=(32,))  # fmt: skip


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _pts(b=3, n=1024, seed=0):
    return torch.rand(b, n, 3, generator=torch.Generator().manual_seed(seed)) * 0.1


def test_default_shapes_and_norm():
    torch.manual_seed(0)
    enc = ObjectEncoder().eval()
    with torch.no_grad():
        f = enc(_pts(2))
    assert f.shape == (2, 256)
    torch.testing.assert_close(f.norm(dim=1), torch.full((2,), 16.0), rtol=1e-2, atol=0)  # sqrt(256)
    with pytest.raises(ValueError):
        enc(torch.zeros(2, 1024))


def test_small_inputs_cap_centres_and_neighbours():
    enc = ObjectEncoder(SMALL).eval()
    with torch.no_grad():
        assert enc(_pts(2, 5)).shape == (2, 32)
        assert enc(_pts(1, 1)).shape == (1, 32)


def test_permutation_invariance():
    torch.manual_seed(0)
    enc = ObjectEncoder().eval()
    x = _pts(3)
    x[:, 500:600] = x[:, :100]  # duplicated points, as resampling with replacement makes
    perm = torch.randperm(1024, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        torch.testing.assert_close(enc(x), enc(x[:, perm]), rtol=0, atol=1e-5)
        centred = ObjectEncoder(EncoderConfig(center=True)).eval()
        torch.testing.assert_close(centred(x), centred(x[:, perm]), rtol=0, atol=1e-4)


def test_determinism_and_batch_independence():
    torch.manual_seed(0)
    a = ObjectEncoder().eval()
    torch.manual_seed(0)
    b = ObjectEncoder().eval()
    x = _pts(4)
    with torch.no_grad():
        assert torch.equal(a(x), b(x))
        assert torch.equal(a(x), a(x))
        torch.testing.assert_close(a(x)[1:2], a(x[1:2]), rtol=0, atol=1e-5)  # no batch statistics


def test_centring_convention():
    enc = ObjectEncoder(SMALL).eval()
    cen = ObjectEncoder(EncoderConfig(**{**SMALL.__dict__, "center": True}))
    cen.load_state_dict(enc.state_dict())
    cen.eval()
    x = _pts(2, 256)
    shift = torch.tensor([0.03, -0.02, 0.05])
    with torch.no_grad():
        assert not torch.allclose(enc(x), enc(x + shift), atol=1e-3)  # default: world frame, position matters
        torch.testing.assert_close(cen(x), cen(x + shift), rtol=0, atol=1e-4)


def test_fps_and_knn():
    x = _pts(2, 200)
    idx = farthest_point_sample(x, 20)
    assert idx.shape == (2, 20)
    assert all(len(set(r.tolist())) == 20 for r in idx)
    # FPS covers the cloud: every point is closer to a centre than the centres' own min spacing
    c = torch.gather(x, 1, idx[..., None].expand(-1, -1, 3))
    d_pts = torch.cdist(x, c).min(-1).values.max(-1).values
    cc = torch.cdist(c, c) + torch.eye(20) * 1e9
    assert (d_pts <= cc.min(-1).values.min(-1).values + 1e-6).all()
    nb = knn_indices(c, x, 5)
    brute = torch.cdist(c, x).argsort(-1)[..., :5]
    assert torch.equal(torch.sort(nb, -1).values, torch.sort(brute, -1).values)
    with pytest.raises(ValueError):
        farthest_point_sample(x, 201)


def test_retrieval_helpers():
    f = np.array([[0.0, 0.0], [0.1, 0.0], [5.0, 5.0], [5.0, 5.2], [0.08, 0.3]])
    labels = np.array([0, 0, 1, 1, 2])
    assert np.allclose(squared_l2(f[:1], f[1:2]), [[0.01]])
    assert nearest_neighbour(f, np.array([0, 2, 4])).tolist() == [1, 3, 1]
    assert retrieval_rate(f, labels, np.array([0, 2, 4])) == pytest.approx(2 / 3)


def test_supcon_loss_prefers_grouped_features():
    labels = torch.tensor([0, 0, 1, 1])
    good = torch.tensor([[1.0, 0], [1.0, 0.01], [0, 1.0], [0.01, 1.0]])
    bad = torch.tensor([[1.0, 0], [0, 1.0], [1.0, 0.01], [0.01, 1.0]])
    assert supcon_loss(good, labels) < supcon_loss(bad, labels)
    with pytest.raises(ValueError):
        supcon_loss(good, torch.tensor([0, 0, 1, 2]))


def test_contrastive_training_is_seeded_and_learns():
    rng = np.random.default_rng(0)
    shapes = [rng.normal(size=(1, 128, 3)) * s for s in ([0.05, 0.01, 0.01], [0.01, 0.05, 0.01], [0.03, 0.03, 0.03])]
    clouds = np.concatenate([s + rng.normal(scale=0.002, size=(4, 128, 3)) for s in shapes]).astype(np.float32)
    labels = np.repeat([0, 1, 2], 4)
    cfg = ContrastiveConfig(steps=25, scenes_per_batch=3, views_per_scene=2, lr=3e-3)
    torch.manual_seed(0)
    a = ObjectEncoder(SMALL)
    la = train_contrastive(a, clouds, labels, cfg)
    torch.manual_seed(0)
    b = ObjectEncoder(SMALL)
    lb = train_contrastive(b, clouds, labels, cfg)
    assert la == lb
    assert np.mean(la[-5:]) < np.mean(la[:5])
    feats = encode_points(a, clouds)
    assert feats.shape == (12, 32)
    assert retrieval_rate(feats, labels, np.arange(12)) == 1.0
