"""Training loop: configs and presets, data batches, loss decreasing on a tiny overfit set, exact
resume from checkpoints, loss curves (Parquet + PNG), refusal of a changed config."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from ragrasp.errors import ConfigError
from ragrasp.models.checkpoints import load_checkpoint, load_model
from ragrasp.models.data import TrajectoryDataset, batch_indices, split_scenes, training_cache_key
from ragrasp.models.generators import GraspFlowModel
from ragrasp.models.train_config import TrainConfig
from ragrasp.models.training import list_snapshots, train_model
from ragrasp.perception.store import read_views
from ragrasp.testing.fixtures import synthetic_fixture

TINY = dict(batch_size=8, n_points=64, val_every=3, val_batches=1, ckpt_every=4,
            model={"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
                   "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                               "sa2_widths": (16,), "global_widths": (16,)}, "diffusion_hidden": (16, 16)})  # fmt: skip


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    scenes = synthetic_fixture(root / "ds", root / "pc", n_objects=4, grasps_per_type=6, n_views=2, n_points_view=128)
    return root / "ds", root / "pc", scenes


def cfg(**kw) -> TrainConfig:
    return TrainConfig.preset_config("tiny", **{**TINY, **kw})


def test_presets_and_strict_keys():
    for name in ("tiny", "demo", "full"):
        c = TrainConfig.preset_config(name)
        assert c.preset == name and c.lr == 1e-3 and c.lr_min == 1e-4 and c.grad_clip == 10.0
    full = TrainConfig.preset_config("full")
    assert (full.batch_size, full.max_iter, full.model.flow_layers, full.model.flow_K) == (256, 50000, 24, 32)
    assert TrainConfig.preset_config("tiny", model={"kind": "diffusion"}).model.kind == "diffusion"
    with pytest.raises(ConfigError, match="unknown key"):
        TrainConfig.preset_config("tiny", batchsize=3)
    with pytest.raises(ConfigError):
        TrainConfig.preset_config("tiny", model={"flow_layer": 3})
    with pytest.raises(ValueError):
        TrainConfig.preset_config("huge")
    assert cfg().version_hash() != cfg(seed=1).version_hash()


def test_dataset_batches(store):
    ds, pc, scenes = store
    train, held = split_scenes(ds, 0.25, 0)
    assert held and not set(train) & set(held) and sorted(train + held) == sorted(scenes)
    data = TrajectoryDataset(ds, lambda s: read_views(pc, s), n_points=64, scene_ids=train)
    assert len(data) == len(train) * 12 and sorted(data.groups) == [1, 2]
    item = data[0]
    assert item["points"].shape == (64, 3) and item["squeeze"].shape == (29,)
    rng = np.random.default_rng([0, 5])
    idx = batch_indices(data, 16, rng)
    b = data.batch(idx, rng)
    assert b.points.shape == (16, 64, 3) and b.pregrasp.shape == (16, 29) and b.type_id.dtype == torch.int64
    rng2 = np.random.default_rng([0, 5])
    b2 = data.batch(batch_indices(data, 16, rng2), rng2)
    assert torch.equal(b.points, b2.points)  # a batch is a pure function of its key
    assert data.fingerprint() == TrajectoryDataset(ds, lambda s: read_views(pc, s), scene_ids=train).fingerprint()
    key = training_cache_key(cfg(), ds)
    assert key == training_cache_key(cfg(), ds) != training_cache_key(cfg(seed=1), ds)
    assert key != training_cache_key(cfg(), ds, scene_ids=train)


def test_loss_decreases_on_a_tiny_overfit_set(store, tmp_path):
    ds, pc, scenes = store
    c = cfg(max_iter=40, val_every=100, ckpt_every=100, batch_size=16, lr=3e-3)
    path = train_model(c, ds, pc, tmp_path / "run", train_scenes=scenes[:1], val_scenes=[], progress=False)
    hist = pq.read_table(tmp_path / "run" / "losses.parquet").to_pylist()
    train = [r["loss"] for r in hist if r["split"] == "train"]
    assert len(train) == 40
    assert np.mean(train[-5:]) < np.mean(train[:5]) - 0.5
    assert (tmp_path / "run" / "losses.png").stat().st_size > 1000
    assert hist[0]["grad_norm"] != hist[0]["grad_norm"]  # iteration 0: ActNorm init, no optimiser step
    model, tc = load_model(path)
    assert isinstance(model, GraspFlowModel) and not model.training and tc == c
    assert all(bool(m.initialized) for m in model.flow.actnorm)


@pytest.mark.parametrize("kind", ["nflow", "diffusion"])
def test_resume_gives_identical_losses(store, tmp_path, kind):
    ds, pc, _ = store
    c = cfg(max_iter=9, model={**TINY["model"], "kind": kind})
    a = train_model(c, ds, pc, tmp_path / "a", progress=False)
    b_dir = tmp_path / "b"
    train_model(c, ds, pc, b_dir, stop_after=5, progress=False)
    assert load_checkpoint(b_dir / "checkpoint.pt")["step"] == 5
    b = train_model(c, ds, pc, b_dir, progress=False)
    ha, hb = load_checkpoint(a)["history"], load_checkpoint(b)["history"]
    assert [r["split"] for r in ha] == [r["split"] for r in hb]
    for ra, rb in zip(ha, hb):
        assert ra["step"] == rb["step"] and ra["loss"] == rb["loss"] and ra["lr"] == rb["lr"]
    assert any(r["split"] == "val" for r in ha)
    sa, sb = load_checkpoint(a)["model"], load_checkpoint(b)["model"]
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    # finished: a further call returns at once; another config on the same directory is refused
    assert train_model(c, ds, pc, b_dir, progress=False) == b
    with pytest.raises(ValueError, match="another config"):
        train_model(cfg(max_iter=10, model={**TINY["model"], "kind": kind}), ds, pc, b_dir, progress=False)
    table = pq.read_table(b_dir / "losses.parquet")
    assert {"step", "split", "loss", "trans", "rot", "joint", "lr", "grad_norm"} <= set(table.column_names)


def test_snapshots_are_immutable_and_identical_after_resume(store, tmp_path):
    ds, pc, _ = store
    c = cfg(max_iter=9)  # ckpt_every=4: snapshots at 4, 8 and the end, 9
    train_model(c, ds, pc, tmp_path / "a", progress=False)
    b_dir = tmp_path / "b"
    train_model(c, ds, pc, b_dir, stop_after=5, progress=False)
    assert [s for s, _ in list_snapshots(b_dir)] == [4]  # the stop at 5 is not a snapshot
    first = list_snapshots(b_dir)[0][1].read_bytes()
    train_model(c, ds, pc, b_dir, progress=False)
    snaps_a, snaps_b = list_snapshots(tmp_path / "a"), list_snapshots(b_dir)
    assert [s for s, _ in snaps_a] == [s for s, _ in snaps_b] == [4, 8, 9]
    assert snaps_b[0][1].read_bytes() == first  # not rewritten by the later checkpoints
    for (step, pa_), (_, pb) in zip(snaps_a, snaps_b):
        sa, sb = load_checkpoint(pa_), load_checkpoint(pb)
        assert sa["step"] == sb["step"] == step
        assert all(torch.equal(sa["model"][k], sb["model"][k]) for k in sa["model"])
        model, tc = load_model(pb)
        assert tc == c and not model.training
    # the snapshots differ from each other (training moved the weights) and the last is the final model
    s4, s9 = load_checkpoint(snaps_b[0][1])["model"], load_checkpoint(snaps_b[-1][1])["model"]
    assert any(not torch.equal(s4[k], s9[k]) for k in s4)
    final = load_checkpoint(b_dir / "checkpoint.pt")["model"]
    assert all(torch.equal(final[k], s9[k]) for k in final)
    assert list_snapshots(tmp_path / "nothing") == []


def test_flat_pre_split_checkpoints_still_load_and_resume(store, tmp_path):
    """Checkpoints written before the configs were split per kind (flow_* and diffusion_* in one
    flat model dict, another config hash) load and resume with the same losses."""
    ds, pc, _ = store
    c = cfg(max_iter=7)
    ref = load_checkpoint(train_model(c, ds, pc, tmp_path / "ref", progress=False))["history"]
    run = tmp_path / "old"
    path = train_model(c, ds, pc, run, stop_after=4, progress=False)
    state = torch.load(path, weights_only=False)
    flat = {"diffusion_train_steps": 128, "diffusion_sample_steps": 10, "diffusion_hidden": [16, 16],
            "diffusion_norm_batches": 2000}  # fmt: skip
    state["model_config"] = {**state["model_config"], **flat}
    state["train_config"]["model"] = {**state["train_config"]["model"], **flat}
    state["config_hash"] = "0123456789abcdef"
    torch.save(state, path)
    model, tc = load_model(path)
    assert isinstance(model, GraspFlowModel) and tc == c
    hist = load_checkpoint(train_model(c, ds, pc, run, progress=False))["history"]
    assert [r["loss"] for r in hist] == [r["loss"] for r in ref]


class _LineFit(torch.nn.Module):
    """A trainable that is not a grasp model: least squares on a seeded line."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.zeros(2))

    def loss(self, batch, generator=None):
        x, y = batch
        err = ((self.w[0] * x + self.w[1] - y) ** 2).mean()
        return err, {"mse": err.detach()}


class _LineData:
    def __init__(self, seed):
        self.seed = seed

    def batch(self, step):
        g = torch.Generator().manual_seed(self.seed * 100_003 + step)
        x = torch.rand(16, generator=g)
        return x, 3 * x - 1 + 0.01 * torch.randn(16, generator=g)


def test_fit_is_generic_resumes_and_snapshots(tmp_path):
    from ragrasp.models.fit import FitConfig, fit
    from ragrasp.models.fit import list_snapshots as snaps

    fc = FitConfig(max_iter=30, lr=0.3, lr_min=0.01, ckpt_every=10, init_batch=False, schedule="cosine",
                   save_rng=False, val_every=10, val_batches=2)  # fmt: skip
    torch.manual_seed(0)
    a = fit(_LineFit(), _LineData(0), fc, val=_LineData(1), checkpoint_path=tmp_path / "a.pt", snapshot_dir=tmp_path / "sa")
    assert a.step == 30 and not a.stopped_early and len(a.losses) == 30 and a.losses[-1] < 0.2 * a.losses[0]
    assert [r["step"] for r in a.history if r["split"] == "val"] == [10, 20, 30]
    torch.manual_seed(0)
    part = fit(_LineFit(), _LineData(0), fc, checkpoint_path=tmp_path / "b.pt", snapshot_dir=tmp_path / "sb",
               val=_LineData(1), stop_after=13)  # fmt: skip
    assert part.stopped_early and part.step == 13
    b = fit(_LineFit(), _LineData(0), fc, val=_LineData(1), checkpoint_path=tmp_path / "b.pt", snapshot_dir=tmp_path / "sb")
    assert b.resumed_from == 13 and b.losses == a.losses
    assert [s for s, _ in snaps(tmp_path / "sa")] == [s for s, _ in snaps(tmp_path / "sb")] == [10, 20, 30]
    with pytest.raises(ValueError, match="refused"):
        def refuse(state):
            raise ValueError("refused")

        fit(_LineFit(), _LineData(0), fc, checkpoint_path=tmp_path / "b.pt", accept=refuse)


def test_a_run_trains_on_its_own_thread_count_reproducibly_and_restores_the_callers(store, tmp_path):
    """`TrainSettings.threads` is a setting of the run (issue #23 item 5: the lone +Comp training gets
    both cores): two runs on 2 threads give the same weights, the caller's thread count is restored,
    and the setting is part of the run's identity (a 1-thread checkpoint is not resumed on 2)."""
    ds, pc, _ = store
    c = cfg(max_iter=6, threads=2)
    before = torch.get_num_threads()
    a = load_checkpoint(train_model(c, ds, pc, tmp_path / "a", progress=False))
    assert torch.get_num_threads() == before
    b = load_checkpoint(train_model(c, ds, pc, tmp_path / "b", progress=False))
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    assert cfg(max_iter=6).version_hash() != c.version_hash()
    with pytest.raises(ValueError, match="another config"):
        train_model(cfg(max_iter=6), ds, pc, tmp_path / "a", progress=False)
