"""PCN completion: Chamfer distance, shapes, overfitting, exact checkpoint resume, pairs split."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ragrasp.models.checkpoints import load_completion_checkpoint
from ragrasp.models.completion import CompletionTrainConfig, train_completion
from ragrasp.models.nets.completion import (
    CompletionConfig,
    CompletionNet,
    chamfer_distance,
    complete_points,
    nearest_sq_dist,
)
from ragrasp.models.pairs import PairConfig, build_pairs, sample_complete_surface, split_object_ids
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.library import build_object_set

TINY = CompletionConfig(n_coarse=32, fold_grid=2, feat_dim=64, fold_dim=32)


pytestmark = pytest.mark.usefixtures("torch_one_thread")


def _clouds(b=3, n=50, m=70, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(b, n, 3, generator=g), torch.rand(b, m, 3, generator=g)


# ---------------------------------------------------------------------------------------------
# Chamfer distance


def test_chamfer_zero_for_identical_and_permuted_sets():
    a, _ = _clouds()
    assert chamfer_distance(a, a).item() == 0.0
    assert chamfer_distance(a, a[:, torch.randperm(a.shape[1])], squared=True).item() == 0.0
    # a set and the same set with duplicated points: still zero
    assert chamfer_distance(a, torch.cat([a, a[:, :10]], 1)).item() == 0.0


def test_chamfer_symmetric_and_positive():
    a, b = _clouds()
    for sq in (False, True):
        ab = chamfer_distance(a, b, squared=sq, reduction="none")
        ba = chamfer_distance(b, a, squared=sq, reduction="none")
        torch.testing.assert_close(ab, ba, rtol=0, atol=1e-7)
        assert (ab > 0).all()


def test_chamfer_known_value():
    a = torch.tensor([[0.0, 0.0, 0.0]])
    b = torch.tensor([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    # a->b: 1; b->a: mean(1, 2) = 1.5; average of both directions = 1.25
    assert chamfer_distance(a, b).item() == pytest.approx(1.25)
    # squared: a->b 1; b->a mean(1, 4) = 2.5 -> 1.75
    assert chamfer_distance(a, b, squared=True).item() == pytest.approx(1.75)
    assert chamfer_distance(a[None], b[None], reduction="none").shape == (1,)


def test_nearest_sq_dist_matches_brute_force_and_chunks():
    a, b = _clouds(2, 37, 53, seed=1)
    brute = ((a[:, :, None] - b[:, None]) ** 2).sum(-1).min(-1).values
    torch.testing.assert_close(nearest_sq_dist(a, b), brute, rtol=0, atol=1e-6)
    torch.testing.assert_close(nearest_sq_dist(a, b, chunk=5), brute, rtol=0, atol=1e-6)


def test_chamfer_gradient_flows_and_is_finite_at_zero():
    a, b = _clouds()
    a.requires_grad_(True)
    b.requires_grad_(True)
    chamfer_distance(a, b).backward()
    assert a.grad is not None and b.grad is not None
    assert torch.isfinite(a.grad).all() and a.grad.abs().sum() > 0 and b.grad.abs().sum() > 0
    c = a.detach().clone().requires_grad_(True)
    chamfer_distance(c, a.detach()).backward()  # distance exactly 0: sqrt must not give NaN
    assert torch.isfinite(c.grad).all()
    # moving points toward their targets lowers the distance
    x = (b.detach() + 0.05).requires_grad_(True)
    loss = chamfer_distance(x, b.detach())
    loss.backward()
    with torch.no_grad():
        assert chamfer_distance(x - 0.1 * x.grad / x.grad.norm(), b) < loss


def test_chamfer_bad_shapes():
    with pytest.raises(ValueError):
        chamfer_distance(torch.zeros(2, 5, 3), torch.zeros(3, 5, 3))
    with pytest.raises(ValueError):
        chamfer_distance(torch.zeros(1, 5, 3), torch.zeros(1, 5, 3), reduction="max")


# ---------------------------------------------------------------------------------------------
# network and training


def test_shapes_and_default_dense_size():
    torch.manual_seed(0)
    net = CompletionNet(TINY)
    out = net(torch.rand(2, 100, 3) * 0.1)
    assert out.coarse.shape == (2, 32, 3)
    assert out.dense.shape == (2, TINY.n_dense, 3) == (2, 128, 3)
    assert out.feature.shape == (2, 64)
    assert CompletionConfig().n_dense == 1024
    dense = complete_points(net, np.random.rand(5, 100, 3).astype(np.float32), batch_size=2)
    assert dense.shape == (5, 128, 3) and dense.dtype == np.float32
    with pytest.raises(ValueError):
        net(torch.zeros(2, 100))


def _tiny_data():
    rng = np.random.default_rng(0)
    complete = (rng.normal(size=(2, 200, 3)) * [0.05, 0.03, 0.02]).astype(np.float32)
    partial = np.stack([c[c[:, 0] > 0][:60] for c in complete for _ in range(2)])
    return partial, complete, np.array([0, 0, 1, 1])


def test_training_reduces_loss_on_tiny_overfit_set():
    partial, complete, index = _tiny_data()
    torch.manual_seed(0)
    net = CompletionNet(TINY)
    cfg = CompletionTrainConfig(steps=40, batch_size=4, lr=3e-3, target_points=None)
    res = train_completion(net, partial, complete, cfg, target_index=index)
    assert len(res.history) == res.step == 40
    # the total loss weights the dense term by a ramp (0.1 -> 1), so compare the Chamfer terms
    dense = [h["cd_dense_mm"] for h in res.history]
    coarse = [h["cd_coarse_mm"] for h in res.history]
    assert np.mean(dense[-5:]) < 0.6 * np.mean(dense[:5])
    assert np.mean(coarse[-5:]) < 0.6 * np.mean(coarse[:5])
    assert not net.training


def test_checkpoint_resume_is_bitwise_identical(tmp_path):
    partial, complete, index = _tiny_data()
    cfg = CompletionTrainConfig(steps=8, batch_size=3, lr=3e-3, target_points=100, checkpoint_every=2)

    torch.manual_seed(0)
    full = train_completion(CompletionNet(TINY), partial, complete, cfg, target_index=index)

    ckpt = tmp_path / "ckpt.pt"
    torch.manual_seed(0)
    first = train_completion(CompletionNet(TINY), partial, complete, cfg, target_index=index,
                             checkpoint_path=ckpt, stop_after=5)  # fmt: skip
    assert first.step == 5 and first.stopped_early and ckpt.exists()
    torch.manual_seed(123)  # a different init: everything must come from the checkpoint
    resumed_net = CompletionNet(TINY)
    second = train_completion(resumed_net, partial, complete, cfg, target_index=index, checkpoint_path=ckpt)
    assert second.resumed_from == 5 and second.step == 8
    assert second.losses == full.losses  # bitwise: float equality of every step's loss

    loaded, state = load_completion_checkpoint(ckpt)
    assert state["step"] == 8
    x = torch.as_tensor(partial)
    with torch.no_grad():
        assert torch.equal(loaded(x).dense, resumed_net(x).dense)


def test_checkpoint_model_config_mismatch(tmp_path):
    partial, complete, index = _tiny_data()
    ckpt = tmp_path / "c.pt"
    cfg = CompletionTrainConfig(steps=1, batch_size=2)
    train_completion(CompletionNet(TINY), partial, complete, cfg, target_index=index, checkpoint_path=ckpt)
    other = CompletionNet(CompletionConfig(n_coarse=16, fold_grid=2, feat_dim=64, fold_dim=32))
    with pytest.raises(ValueError, match="model config"):
        train_completion(other, partial, complete, cfg, target_index=index, checkpoint_path=ckpt)


# ---------------------------------------------------------------------------------------------
# pairs


def test_split_by_object_id_is_disjoint_stratified_and_deterministic():
    ids = [f"{k}_{i:03d}" for k in ("box", "sphere", "mallet") for i in range(5)]
    tr, ho = split_object_ids(ids, 0.4, seed=3)
    assert set(tr).isdisjoint(ho) and set(tr) | set(ho) == set(ids)
    assert {o.rsplit("_", 1)[0] for o in ho} == {"box", "sphere", "mallet"}
    assert len(ho) == 6
    assert split_object_ids(list(reversed(ids)), 0.4, seed=3) == (tr, ho)
    assert split_object_ids(ids, 0.4, seed=4) != (tr, ho)


@pytest.fixture(scope="module")
def small_set():
    return build_object_set(ObjectSetConfig(n_objects=6, seed=0, kinds=("box", "cylinder", "mallet"),
                                            scales=(0.06, 0.10)))  # fmt: skip


def test_build_pairs_split_and_shapes(small_set):
    cfg = PairConfig(n_views=2, n_view_points=512, n_partial=256, n_complete=300, held_out_fraction=0.5)
    train, held = build_pairs(small_set, cfg)
    assert set(train.object_ids).isdisjoint(held.object_ids)
    assert set(train.object_ids) | set(held.object_ids) == set(small_set.object_ids)
    assert len(set(held.object_ids)) == 3  # one of the two objects of each kind
    for p in (train, held):
        assert p.partial.shape == (len(p.scene_ids) * 2, 256, 3) and p.partial.dtype == np.float32
        assert p.complete.shape == (len(p.scene_ids), 300, 3)
        assert p.targets.shape == (len(p), 300, 3)
        assert all(s.startswith(o + "/") for s, o in zip(p.pair_scene_ids, p.pair_object_ids))
    again_train, again_held = build_pairs(small_set, cfg)
    assert np.array_equal(again_train.partial, train.partial) and np.array_equal(again_held.complete, held.complete)


def test_complete_surface_excludes_interior_faces(small_set):
    mallet = next(a for a in small_set if a.object_id.startswith("mallet"))
    pts = sample_complete_surface(mallet, 1000, seed=1)
    assert pts.shape == (1000, 3)
    assert np.array_equal(pts, sample_complete_surface(mallet, 1000, seed=1))
    from scipy.spatial import ConvexHull

    for part in mallet.parts:
        eq = ConvexHull(part.vertices).equations
        depth = (pts @ eq[:, :3].T + eq[:, 3]).max(axis=1)
        assert (depth < -1e-3).sum() == 0  # no sample deep inside any part


def test_bench_smoke(capsys):
    import json

    from ragrasp.bench.completion import main

    assert main(["--n-objects", "18", "--views", "2", "--completion-steps", "3", "--encoder-steps", "2",
                 "--no-extras"]) == 0  # fmt: skip
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # a partial view misses the unseen side: its Chamfer distance to the complete surface is millimetres,
    # not 0 (a bug comparing a cloud with itself) and not metres (a units bug)
    assert 1.0 < summary["baseline_partial_chamfer_mm"] < 50.0
    assert 0.0 < summary["held_out_chamfer_mm"] < 200.0
    # 18 procedural objects of which one sphere (a source yields every normalised sphere once: 17), half held out
    assert summary["n_held_out_objects"] == 8 and summary["n_queries"] == 8 * 2 * 2
    n = summary["n_queries"]
    for key in ("retrieval_same_object_rate_with_completion", "retrieval_same_object_rate_without"):
        assert 0.0 <= summary[key] <= 1.0  # a rate over the queries (printed to 4 decimals)
        assert min(abs(summary[key] - k / n) for k in range(n + 1)) < 1e-4


def test_train_completion_model_uses_exactly_the_given_scenes_and_resumes(small_set, tmp_path):
    from ragrasp.models.completion import CompletionRunConfig, train_completion_model

    scenes = sorted(a.scene_id for a in small_set)
    train_ids = [s for s in scenes if s.startswith(("box", "cylinder"))][:3]
    cfg = CompletionRunConfig(net=TINY, pairs=PairConfig(n_views=2, n_view_points=512, n_partial=128, n_complete=200),
                              train=CompletionTrainConfig(steps=6, batch_size=2, target_points=64, checkpoint_every=2))
    full = train_completion_model(cfg, small_set, tmp_path / "a", scene_ids=train_ids)
    state = load_completion_checkpoint(full)[1]
    assert state["data"]["scene_ids"] == sorted(train_ids) and state["data"]["n_pairs"] == 3 * 2
    assert state["step"] == 6 and len(state["history"]) == 6
    part = train_completion_model(cfg, small_set, tmp_path / "b", scene_ids=train_ids, stop_after=3)
    assert load_completion_checkpoint(part)[1]["step"] == 3
    resumed = train_completion_model(cfg, small_set, tmp_path / "b", scene_ids=train_ids)
    la = [h["loss"] for h in load_completion_checkpoint(full)[1]["history"]]
    lb = [h["loss"] for h in load_completion_checkpoint(resumed)[1]["history"]]
    assert la == lb  # bitwise
    with pytest.raises(ValueError, match="other scenes"):
        train_completion_model(cfg, small_set, tmp_path / "b", scene_ids=train_ids[:2])
    with pytest.raises(ValueError, match="not in the object set"):
        train_completion_model(cfg, small_set, tmp_path / "c", scene_ids=["nothing_000/scale060"])
    # the checkpoint is the one a grasp model attaches (TrainConfig.completion_checkpoint)
    net, _ = load_completion_checkpoint(resumed)
    assert net.cfg == TINY and not net.training
