"""The encoder's faster FPS / k-NN grouping (issue #34, item 2) computes exactly what the plain
formulas compute: the same indices for every shape, dtype and chunking, so a fixed-seed training
run gives the same checkpoint as before the change."""

from __future__ import annotations

import pytest
import torch

from ragrasp.models.nets import encoder


def _fps_reference(xyz: torch.Tensor, m: int) -> torch.Tensor:
    """The pre-#34 farthest-point sampling: the (B, N, 3) difference squared and summed."""
    b, n, _ = xyz.shape
    w = torch.tensor(encoder._FPS_WEIGHTS, dtype=xyz.dtype)
    cur = (xyz * w).sum(-1).argmax(-1)
    ar = torch.arange(b)
    idx = torch.empty(b, m, dtype=torch.long)
    dist = torch.full((b, n), float("inf"), dtype=xyz.dtype)
    for i in range(m):
        idx[:, i] = cur
        dist = torch.minimum(dist, ((xyz - xyz[ar, cur][:, None, :]) ** 2).sum(-1))
        cur = dist.argmax(-1)
    return idx


def _knn_reference(query: torch.Tensor, points: torch.Tensor, k: int) -> torch.Tensor:
    d = ((query[:, :, None, :] - points[:, None, :, :]) ** 2).sum(-1)
    return d.topk(k, dim=-1, largest=False, sorted=True).indices


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(40, 1024, 64, 16), (3, 100, 32, 8), (5, 7, 7, 7), (1, 300, 16, 4)])
def test_fps_and_knn_match_the_plain_formulas_bitwise(dtype, shape, monkeypatch):
    b, n, m, k = shape
    monkeypatch.setattr(encoder, "_KNN_CHUNK", 3 * m * n)  # chunks of 3 rows: a ragged last chunk too
    g = torch.Generator().manual_seed(b * n + m)
    pts = torch.randn(b, n, 3, generator=g, dtype=dtype) * 0.7
    pts[:, 1] = pts[:, 0]  # duplicated points: ties must break the same way
    fps = encoder.farthest_point_sample(pts, m)
    assert torch.equal(fps, _fps_reference(pts, m))
    centres = encoder.gather_points(pts, fps)
    assert torch.equal(encoder.knn_indices(centres, pts, k), _knn_reference(centres, pts, k))


def test_encoder_gradients_unchanged_by_index_only_no_grad():
    """FPS / k-NN run without autograd; the encoder's output still carries the MLPs' gradients."""
    torch.manual_seed(0)
    enc = encoder.ObjectEncoder(encoder.EncoderConfig(out_dim=8, n_centres=(8, 4), k_neighbours=(4, 2),
                                                      sa1_widths=(8,), sa2_widths=(8,), global_widths=(8,)))  # fmt: skip
    enc(torch.randn(2, 32, 3))[:, 0].sum().backward()
    assert all(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in enc.parameters())
