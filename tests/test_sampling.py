"""Sampling into the store (source 'model'), the sampler modes, and the per-type evaluation tables
shaped like the paper's Table 3 (with the real evaluator on a procedural box)."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from ragrasp.dataset.store import list_shards, read_shard
from ragrasp.models.evaluation import PER_TYPE_COLUMNS, evaluate_model, table3, table3_markdown, write_table3
from ragrasp.models.generators import build_model, model_config
from ragrasp.models.nets.completion import CompletionConfig, CompletionNet
from ragrasp.models.sampling import load_scene_points, parse_scene_id, sample_to_store
from ragrasp.models.train_config import TrainConfig
from ragrasp.models.training import train_model
from ragrasp.perception.partial_cloud import PartialViews
from ragrasp.perception.store import read_views, write_views
from ragrasp.testing.fixtures import synthetic_fixture

SMALL = {"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
         "diffusion_hidden": (16, 16),
         "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                     "sa2_widths": (16,), "global_widths": (16,)}}  # fmt: skip


pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("sampling")
    scenes = synthetic_fixture(root / "ds", root / "pc", n_objects=3, grasps_per_type=4, n_views=2, n_points_view=128)
    return root, scenes


@pytest.fixture(scope="module")
def checkpoint(store):
    root, _ = store
    cfg = TrainConfig.preset_config("tiny", model=SMALL, batch_size=8, n_points=64, max_iter=6, ckpt_every=100,
                                    val_batches=0)  # fmt: skip
    return train_model(cfg, root / "ds", root / "pc", root / "run", progress=False)


def test_sample_to_store_writes_model_shards(store, checkpoint, tmp_path):
    root, scenes = store
    out = tmp_path / "samples"
    rep = sample_to_store(checkpoint, scenes, out, root / "pc", type_ids=(1, 2), n=12, keep=3, seed=4, batch_objects=2)
    assert sorted(rep.scene_ids) == sorted(scenes) and rep.n_grasps == len(scenes) * 6
    assert rep.n_candidates == len(scenes) * 24 and rep.seconds > 0
    assert sorted(list_shards(out)) == sorted(scenes)
    for sid in scenes:
        shard = read_shard(out, sid)
        assert len(shard) == 6 and set(shard.source) == {"model"}
        assert shard.type_id.tolist() == [1, 1, 1, 2, 2, 2]
        assert (shard.object_id, shard.scale) == parse_scene_id(sid)
        np.testing.assert_allclose(np.linalg.norm(shard.grasp[:, 3:7], axis=1), 1.0, atol=1e-12)
        assert shard.attrs["mode"] == "base" and len(shard.attrs["log_prob"]) == 6
        lp = np.asarray(shard.attrs["log_prob"]).reshape(2, 3)
        assert (np.diff(lp, axis=1) <= 0).all()  # kept best first
        assert not shard.evaluated.any()
    again = sample_to_store(checkpoint, scenes, out, root / "pc", type_ids=(1, 2), n=12, keep=3, seed=4)
    assert again.scene_ids == [] and sorted(again.skipped) == sorted(scenes)  # resume: complete shards stay
    # an object's grasps do not depend on the batch it was sampled in
    solo = sample_to_store(checkpoint, scenes[1:2], tmp_path / "solo", root / "pc", type_ids=(1, 2), n=12, keep=3,
                           seed=4, batch_objects=1)  # fmt: skip
    assert solo.n_grasps == 6
    np.testing.assert_allclose(read_shard(tmp_path / "solo", scenes[1]).grasp, read_shard(out, scenes[1]).grasp, atol=1e-5)
    # per-scene types
    per = sample_to_store(checkpoint, scenes, tmp_path / "per", root / "pc", type_ids={scenes[0]: [3]}, n=5, keep=2)
    assert per.scene_ids == [scenes[0]] and read_shard(tmp_path / "per", scenes[0]).type_id.tolist() == [3, 3]


def test_sampler_modes(store, tmp_path):
    root, scenes = store
    torch.manual_seed(0)
    model = build_model(model_config(**SMALL)).eval()
    with pytest.raises(ValueError, match="completion"):
        sample_to_store(model, scenes[:1], tmp_path / "c", root / "pc", n=4, keep=2, mode="completion", n_points=64)
    with pytest.raises(ValueError, match="mode"):
        sample_to_store(model, scenes[:1], tmp_path / "c", root / "pc", n=4, keep=2, mode="retrieval", n_points=64)
    model.set_completion(CompletionNet(CompletionConfig(n_coarse=16, fold_grid=2, feat_dim=32, fold_dim=16)))
    rep = sample_to_store(model, scenes[:1], tmp_path / "c", root / "pc", n=4, keep=2, mode="completion", n_points=64)
    assert rep.n_grasps == 2 and read_shard(tmp_path / "c", scenes[0]).attrs["mode"] == "completion"
    assert not any(p.requires_grad for p in model.completion.parameters())
    pts = load_scene_points(read_views(root / "pc", scenes[0]), scenes[0], 64, seed=0)
    assert pts.shape == (64, 3) and pts.dtype == np.float32
    np.testing.assert_array_equal(pts, load_scene_points(read_views(root / "pc", scenes[0]), scenes[0], 64, seed=0))


def test_evaluation_tables_agree_with_the_evaluated_grasps(tmp_path):
    from ragrasp.models.pairs import sample_complete_surface
    from ragrasp.objects.config import ObjectSetConfig
    from ragrasp.objects.library import build_object_set

    objects = build_object_set(ObjectSetConfig(n_objects=1, kinds=("box",), scales=(0.06,)))
    asset = objects.assets[0]
    pts = sample_complete_surface(asset, 256, seed=0).astype(np.float32)[None]
    write_views(tmp_path / "pc", PartialViews(pts, np.eye(4)[None], np.eye(3)[None], np.array([[8, 8]]), "multiray", 0,
                                              np.array([256])), scene_id=asset.scene_id)  # fmt: skip
    tables = {}
    for kind in ("nflow", "diffusion"):
        torch.manual_seed(0)
        model = build_model(model_config(kind=kind, **SMALL)).eval()
        ev = evaluate_model(model, [asset.scene_id], objects, tmp_path / "pc", tmp_path / "eval", type_ids=(1, 2),
                            n=6, keep=1, workers=1)  # fmt: skip
        assert tuple(ev.per_type.column_names) == PER_TYPE_COLUMNS
        assert ev.per_type.column("type_name").to_pylist() == ["Large_Diameter", "Small_Diameter", "all"]
        assert ev.results.num_rows == 2 and ev.results.column("type_id").to_pylist() == [1, 2]
        ok = np.asarray(ev.results.column("success").to_pylist(), dtype=float)
        assert ev.per_type.column("gsr").to_pylist() == [ok[0], ok[1], ok.mean()]  # one grasp per type
        assert ev.per_type.column("n_grasps").to_pylist() == [1, 1, 2]
        pd_mm = 1000 * np.asarray(ev.results.column("pd").to_pylist())
        np.testing.assert_allclose(ev.per_type.column("pd_mm").to_numpy(), [pd_mm[0], pd_mm[1], pd_mm.mean()])
        assert pq.read_table(ev.per_type_path).num_rows == 3 and ev.markdown_path.read_text().startswith("# ")
        shard = read_shard(ev.samples_root, asset.scene_id)
        assert shard.evaluated.all() and set(shard.source) == {"model"}  # verdicts written back
        tables[kind] = ev.per_type
    wide = table3(tables)
    assert wide.column_names == ["method", "avg_success", "Large Diameter", "Small Diameter"]
    assert wide.column("method").to_pylist() == ["nflow", "diffusion"]
    for row, kind in zip(wide.to_pylist(), ("nflow", "diffusion")):
        gsr = tables[kind].column("gsr").to_pylist()[:2]
        assert [row["Large Diameter"], row["Small Diameter"]] == [100 * g for g in gsr]
        assert row["avg_success"] == pytest.approx(50 * (gsr[0] + gsr[1]))
    md = table3_markdown(tables)
    assert "| Method | Avg. Success↑ | Large Diameter | Small Diameter |" in md and "GSR↑ | OSR↑" in md
    pq_path, md_path = write_table3(tables, tmp_path / "eval")
    assert pq.read_table(pq_path).num_rows == 2 and md_path.exists()


def _results(rows):
    """A results table with just the columns the per-type aggregation reads; rows: (type, scene, success, pd)."""
    import pyarrow as pa

    from ragrasp.sim.metrics import MEAN_COLUMNS

    n = len(rows)
    grasp = np.zeros((n, 29))
    grasp[:, 3] = 1.0
    grasp[:, 7:] = np.arange(n)[:, None] * np.linspace(0.1, 1.0, 22)  # distinct poses so D is defined
    cols = {"type_id": pa.array([r[0] for r in rows], pa.int64()), "scene_id": [r[1] for r in rows],
            "success": [r[2] for r in rows], "grasp": grasp.tolist()}  # fmt: skip
    for name in MEAN_COLUMNS:
        cols[name] = [float(r[3]) if name == "pd" else 0.0 for r in rows]
    return pa.table(cols)


def test_table3_known_answer():
    """Hand-made verdicts with known rates: per-type GSR / OSR / PD, the pooled row, Table 3's average
    over types (not over grasps) and a missing type shown as a dash, not 0."""
    from ragrasp.models.evaluation import per_type_table

    a = per_type_table(_results([(1, "s1", True, 0.001), (1, "s1", False, 0.002), (1, "s2", False, 0.003),
                                 (2, "s1", True, 0.004), (2, "s2", True, 0.005), (2, "s2", False, 0.006)]), "A")  # fmt: skip
    assert a.column("type_id").to_pylist() == [1, 2, -1]
    assert a.column("type_name").to_pylist() == ["Large_Diameter", "Small_Diameter", "all"]
    assert a.column("n_grasps").to_pylist() == [3, 3, 6] and a.column("n_scenes").to_pylist() == [2, 2, 2]
    assert a.column("gsr").to_pylist() == pytest.approx([1 / 3, 2 / 3, 1 / 2])
    assert a.column("osr").to_pylist() == pytest.approx([1 / 2, 1.0, 1.0])
    assert a.column("pd_mm").to_pylist() == pytest.approx([2.0, 5.0, 3.5])
    b = per_type_table(_results([(1, "s3", True, 0.0), (1, "s3", True, 0.0), (1, "s4", False, 0.0),
                                 (1, "s4", False, 0.0)]), "B")  # fmt: skip
    wide = table3({"A": a, "B": b}).to_pylist()
    assert wide[0] == pytest.approx({"method": "A", "avg_success": 50.0, "Large Diameter": 100 / 3,
                                     "Small Diameter": 200 / 3})  # fmt: skip
    assert wide[1]["avg_success"] == 50.0 and wide[1]["Large Diameter"] == 50.0 and np.isnan(wide[1]["Small Diameter"])
    md = table3_markdown({"A": a, "B": b})
    assert "| A | 50.0 | 33.3 | 66.7 |" in md and "| B | 50.0 | 50.0 | – |" in md
    assert "| A | 50.0 | 100.0 | 0.00 | 3.50 | 0.00 |" in md  # pooled: GSR, OSR, CDC, PD, SPD
