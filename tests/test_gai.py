"""GAI library: the retrieval index, retrieval from a grasp bank, exact re-conditioning in GAI
sampling (retrieved latents decoded under the same scene give the retrieved grasps back; across
scenes they are inverted under the retrieved scene and decoded under the test scene), the
budget-filling rule, and the object-level bootstrap intervals."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest
import torch

from ragrasp.dataset.store import list_shards, read_shard
from ragrasp.gai.conditioning import SceneClouds, scene_features
from ragrasp.gai.origin import origin_markdown, origin_table
from ragrasp.gai.retrieve import GraspBank, retrieve
from ragrasp.gai.sampler import gai_candidates, gai_sample_to_store
from ragrasp.models.generators import build_model, model_config
from ragrasp.models.nets.completion import CompletionConfig, CompletionNet
from ragrasp.models.sampling import parse_scene_id
from ragrasp.perception.store import read_views
from ragrasp.retrieval.index import RetrievalIndex
from ragrasp.sim.intervals import metric_intervals, object_bootstrap, paired_difference
from ragrasp.testing.fixtures import synthetic_fixture

SMALL = {"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
         "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                     "sa2_widths": (16,), "global_widths": (16,)}}  # fmt: skip

pytestmark = pytest.mark.usefixtures("torch_one_thread")


# ------------------------------------------------------------------ index


def test_index_distances_rank_and_exclude(tmp_path):
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(6, 4)).astype(np.float32)
    idx = RetrievalIndex(tuple(f"o{i // 2}/scale060" if i % 2 == 0 else f"o{i // 2}/scale080" for i in range(6)),
                         tuple(f"o{i // 2}" for i in range(6)), feats)  # fmt: skip
    q = rng.normal(size=4)
    brute = ((feats.astype(np.float64) - q) ** 2).sum(1)
    np.testing.assert_allclose(idx.distances(q), brute, rtol=1e-10, atol=1e-12)
    assert idx.ranking(q).tolist() == np.argsort(brute, kind="stable").tolist()
    ranked = idx.ranking(q, exclude_objects=("o1",))
    assert len(ranked) == 4 and not {2, 3} & set(ranked.tolist())
    back = RetrievalIndex.load(idx.save(tmp_path / "ix"))
    assert back.scene_ids == idx.scene_ids and np.array_equal(back.features, idx.features)
    with pytest.raises(ValueError, match="dimension"):
        idx.distances(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        RetrievalIndex(("a/scale060",), ("a",), np.array([[np.nan, 0.0]]))


# ------------------------------------------------------------------ a tiny model over a synthetic store


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("gai")
    scenes = synthetic_fixture(root / "ds", root / "pc", n_objects=4, grasps_per_type=5, n_views=2, n_points_view=128)
    torch.manual_seed(0)
    model = build_model(model_config(SMALL))
    model.set_completion(CompletionNet(CompletionConfig(n_coarse=32, fold_grid=2, feat_dim=32, fold_dim=8)))
    model.eval()
    clouds = SceneClouds(model, lambda s: read_views(root / "pc", s), n_points=64)
    train = scenes[:3]
    index = RetrievalIndex(tuple(train), tuple(parse_scene_id(s)[0] for s in train), scene_features(model, clouds, train))
    return root, scenes, model, clouds, index


def test_clouds_are_completed_and_cached(world):
    _, scenes, model, clouds, _ = world
    a = clouds(scenes[:2])
    assert a.shape == (2, 128, 3) and a.dtype == torch.float64  # n_dense = 32 * 2^2
    assert clouds(scenes[:1]) is not None and torch.equal(clouds(scenes[:1])[0], a[0])


def test_retrieve_walks_the_ranking_by_type(world):
    root, scenes, _, _, index = world
    bank = GraspBank(root / "ds", index)
    q = index.features[1]
    got = retrieve(bank, q, 2, n_retr=7)
    assert len(got) == 7 and got.type_id == 2
    assert got.scene_ids[0] == index.scene_ids[1]  # the query's own feature is nearest
    assert (np.diff(got.distances) >= 0).all()
    assert retrieve(bank, q, 2, n_retr=7, exclude_objects=(parse_scene_id(index.scene_ids[1])[0],)).scene_ids[0] != index.scene_ids[1]
    assert len(retrieve(bank, q, 2, n_retr=1000)) == 15  # 3 indexed scenes x 5 grasps of the type
    assert len(retrieve(bank, q, 99, n_retr=5)) == 0


def test_gai_round_trip_under_the_same_scene_returns_the_retrieved_grasps(world):
    """Inverting a grasp under scene s and decoding under s again is the identity on the wrist pose:
    so with the test scene = the retrieved scene, GAI returns the retrieved squeeze wrist poses."""
    root, _, model, clouds, index = world
    bank = GraspBank(root / "ds", index)
    sid = index.scene_ids[0]
    got = retrieve(bank, index.features[0], 1, n_retr=5)
    got = type(got)(got.type_id, got.squeeze[got.scene_ids == sid], got.scene_ids[got.scene_ids == sid],
                    got.distances[got.scene_ids == sid])  # fmt: skip
    arrays, k = gai_candidates(model, clouds, sid, got, n=len(got), keep=len(got))
    assert k == len(got)
    # match each output to a retrieved pose (the order is by likelihood)
    out_t = arrays["squeeze"][:, :3]
    for t in got.squeeze[:, :3]:
        assert np.min(np.linalg.norm(out_t - t, axis=1)) < 1e-8
    assert (np.diff(arrays["log_prob"]) <= 0).all()


def test_gai_inverts_under_the_retrieved_scene_and_decodes_under_the_test_scene(world):
    """Across scenes, GAI's candidates are latents_of(grasp | retrieved scene) decoded under the *test*
    scene, checked against a manual latents_of / decode. The same-scene round trip cannot tell this from
    inverting under the test scene (then decoding gives the retrieved poses back unchanged); here the two
    differ, so conditioning on the wrong scene fails."""
    import copy

    root, scenes, base_model, clouds, index = world
    model = copy.deepcopy(base_model)  # a freshly built flow barely reads its condition: perturb it so the scene matters
    model.flow.perturb_(1.0, torch.Generator().manual_seed(0))
    bank = GraspBank(root / "ds", index)
    test = scenes[3]  # not indexed: every retrieved grasp comes from another scene
    got = retrieve(bank, scene_features(model, clouds, [test])[0], 1, n_retr=4)
    assert len(got) == 4 and test not in set(got.scene_ids.tolist())
    arrays, k = gai_candidates(model, clouds, test, got, n=len(got), keep=len(got))
    assert k == len(got) and arrays["from_retrieval"].all()
    tid = torch.tensor([1])
    want, wrong = [], []
    for i, sid in enumerate(got.scene_ids.tolist()):
        pose = torch.as_tensor(got.squeeze[i : i + 1][None])
        z = model.latents_of(pose, clouds([sid]), tid, complete=False)
        want.append(model.decode(z, clouds([test]), tid, complete=False).squeeze[0, 0].numpy())
        z_test = model.latents_of(pose, clouds([test]), tid, complete=False)  # the bug: inverted under the test scene
        wrong.append(model.decode(z_test, clouds([test]), tid, complete=False).squeeze[0, 0].numpy())
    want, wrong = np.stack(want), np.stack(wrong)
    assert np.abs(wrong[:, :3] - got.squeeze[:, :3]).max() < 1e-8  # wrong conditioning = the retrieved poses back
    assert np.abs(want[:, :3] - wrong[:, :3]).max() > 1e-6  # ... which the right one is not (the check has power)
    for w in want:  # outputs are sorted by likelihood: match each manual pose to one output
        assert np.min(np.abs(arrays["squeeze"] - w).max(axis=1)) < 1e-9


def test_gai_fills_the_budget_with_random_latents_and_records_it(world, tmp_path):
    root, scenes, model, clouds, index = world
    bank = GraspBank(root / "ds", index)
    test = scenes[3]
    feats = dict(zip([test], scene_features(model, clouds, [test])))
    rep = gai_sample_to_store(model, "m", clouds, bank, feats, (1, 2), tmp_path / "s", n=20, keep=4, n_retr=6)
    planned = gai_sample_to_store(model, "m", clouds, bank, feats, {test: {1: 1, 2: 3}}, tmp_path / "p", n=20,
                                  keep=4, n_retr=6)  # a selector kept 1 grasp of type 1, 3 of type 2
    assert planned.n_candidates == 20 and planned.n_from_retrieval == 5 + 6
    assert read_shard(tmp_path / "p", test).type_id.tolist() == [1, 2, 2, 2]
    assert rep.n_candidates == 40 and rep.n_from_retrieval == 12 and rep.retrieved_fraction == pytest.approx(0.3)
    shard = read_shard(tmp_path / "s", test)
    assert len(shard) == 8 and shard.attrs["mode"] == "gai" and shard.attrs["n_from_retrieval"] == {"1": 6, "2": 6}
    assert list_shards(tmp_path / "s") == [test]
    again = gai_sample_to_store(model, "m", clouds, bank, feats, (1, 2), tmp_path / "s", n=20, keep=4, n_retr=6)
    assert again.skipped == [test]
    # 20 retrieved > 15 available: all 15 come from retrieval, 5 random
    arrays, k = gai_candidates(model, clouds, test, retrieve(bank, feats[test], 1, 20), n=20, keep=20)
    assert k == 15 and arrays["squeeze"].shape == (20, 29) and arrays["from_retrieval"].sum() == 15


def test_kept_grasps_record_their_origin_and_the_origin_table_splits_verdicts(world, tmp_path):
    """Every kept grasp says whether it was a retrieved or a random-fill latent; the report's origin
    table joins that with verdicts (here: fake verdicts, success = retrieved, so the split is known)."""
    root, scenes, model, clouds, index = world
    bank = GraspBank(root / "ds", index)
    test = scenes[3]
    feats = dict(zip([test], scene_features(model, clouds, [test])))
    rep = gai_sample_to_store(model, "m", clouds, bank, feats, (1, 2), tmp_path / "s", n=20, keep=10, n_retr=6)
    shard = read_shard(tmp_path / "s", test)
    origin = shard.attrs["origin"]
    assert len(origin) == len(shard) == 20 and set(origin) <= {"retrieved", "random"}
    per_type = shard.attrs["kept_from_retrieval"]
    assert sum(per_type.values()) == origin.count("retrieved") == rep.n_kept_from_retrieval
    assert all(0 <= per_type[t] <= shard.attrs["n_from_retrieval"][t] for t in per_type)
    assert rep.kept_retrieved_fraction == pytest.approx(origin.count("retrieved") / 20)
    results = pa.table({"record_id": [f"{test}#{r}" for r in shard.record_id],
                        "success": [o == "retrieved" for o in origin], "type_id": shard.type_id.astype(np.int64)})
    table = origin_table(tmp_path / "s", results, "GAI")
    pooled = {r["origin"]: r for r in table.to_pylist() if r["type_id"] == -1}
    n_ret = origin.count("retrieved")
    assert pooled["retrieved"]["n_kept"] == n_ret and pooled["random"]["n_kept"] == 20 - n_ret
    assert (pooled["retrieved"]["gsr"] == 100.0 or n_ret == 0) and (pooled["random"]["gsr"] == 0.0 or n_ret == 20)
    assert pooled["all"]["gsr"] == pytest.approx(100.0 * n_ret / 20)
    assert "GAI" in origin_markdown([table])


# ------------------------------------------------------------------ intervals


def _results(success_by_object: dict[str, list[bool]]) -> pa.Table:
    rows = [{"object_id": o, "scene_id": f"{o}/scale060", "success": s, "grasp": [0.0, 0.0, 0.01 * k, 1.0, 0.0, 0.0, 0.0] + [0.1 * k] * 22,
             "cdc": 0.01, "pd": 0.002, "spd": 0.001} for o, ss in success_by_object.items() for k, s in enumerate(ss)]  # fmt: skip
    return pa.Table.from_pylist(rows)


def test_object_bootstrap_interval_brackets_and_is_seeded():
    t = _results({f"o{i}": [True] * i + [False] * (10 - i) for i in range(10)})
    point, lo, hi = object_bootstrap(t, lambda x: 100 * np.mean(x.column("success").to_numpy(zero_copy_only=False)),
                                     n_boot=300, seed=1)  # fmt: skip
    assert point == pytest.approx(45.0) and lo < point < hi and hi - lo > 5
    assert object_bootstrap(t, lambda x: float(x.num_rows), n_boot=50, seed=1) == object_bootstrap(
        t, lambda x: float(x.num_rows), n_boot=50, seed=1)  # fmt: skip
    m = metric_intervals(t, n_boot=100)
    assert m["gsr"] == pytest.approx(45.0) and m["osr"] == pytest.approx(90.0) and m["cdc_mm"] == pytest.approx(10.0)


def test_paired_difference_uses_shared_objects_only():
    a = _results({"o1": [True, True], "o2": [True, False], "o3": [True]})
    b = _results({"o1": [False, False], "o2": [False, False]})
    d = paired_difference(a, b, n_boot=200)
    assert d["n_objects"] == 2 and d["mean"] == pytest.approx(75.0) and d["lo"] <= 75.0 <= d["hi"]
    with pytest.raises(ValueError, match="share no object"):
        paired_difference(a, _results({"zz": [True]}))


def test_jitter_fill_perturbs_retrieved_latents_and_zero_jitter_repeats_them(world):
    """fill='jitter' fills the budget from the retrieved latents: reproducible from the seed, every
    filled candidate labelled 'jittered', and with jitter 0 each filled grasp is an exact copy of a
    retrieved one (so the perturbation is the only difference to the retrieved grasps)."""
    root, scenes, model, clouds, index = world
    bank = GraspBank(root / "ds", index)
    test = scenes[3]
    feat = scene_features(model, clouds, [test])[0]
    got = retrieve(bank, feat, 1, 4)
    assert len(got) == 4
    a, k = gai_candidates(model, clouds, test, got, n=12, keep=12, fill="jitter", jitter=0.3)
    b, _ = gai_candidates(model, clouds, test, got, n=12, keep=12, fill="jitter", jitter=0.3)
    assert k == 4 and np.array_equal(a["squeeze"], b["squeeze"])
    assert sorted(a["origin"].tolist()) == ["jittered"] * 8 + ["retrieved"] * 4
    assert np.isfinite(a["log_prob"]).all()
    exact = a["squeeze"][a["origin"] == "retrieved"]
    for pose in a["squeeze"][a["origin"] == "jittered"]:
        assert np.min(np.abs(exact - pose).max(axis=1)) > 1e-6  # perturbed: no copy of a retrieved grasp
    z, _ = gai_candidates(model, clouds, test, got, n=12, keep=12, fill="jitter", jitter=0.0)
    exact0 = z["squeeze"][z["origin"] == "retrieved"]
    for pose in z["squeeze"][z["origin"] == "jittered"]:
        assert np.min(np.abs(exact0 - pose).max(axis=1)) < 1e-9
    r, _ = gai_candidates(model, clouds, test, got, n=12, keep=12)  # the default: random fill, as before
    assert set(r["origin"].tolist()) == {"retrieved", "random"}
    with pytest.raises(ValueError, match="fill"):
        gai_candidates(model, clouds, test, got, n=12, keep=12, fill="noise")
    # nothing retrieved: jitter has nothing to perturb and falls back to random latents
    empty = type(got)(1, got.squeeze[:0], got.scene_ids[:0], got.distances[:0])
    e, k0 = gai_candidates(model, clouds, test, empty, n=6, keep=6, fill="jitter")
    assert k0 == 0 and set(e["origin"].tolist()) == {"random"}


def test_sampling_excludes_validation_objects_from_retrieval(world, tmp_path):
    root, scenes, model, clouds, index = world
    bank = GraspBank(root / "ds", index)
    test = scenes[3]
    feats = dict(zip([test], scene_features(model, clouds, [test])))
    others = sorted(set(index.object_ids))
    rep = gai_sample_to_store(model, "m", clouds, bank, feats, (1,), tmp_path / "all", n=20, keep=4, n_retr=20)
    none = gai_sample_to_store(model, "m", clouds, bank, feats, (1,), tmp_path / "none", n=20, keep=4, n_retr=20,
                               exclude_objects=others)  # fmt: skip
    assert rep.n_from_retrieval > 0 and none.n_from_retrieval == 0
    assert read_shard(tmp_path / "none", test).attrs["fill"] == "random"


def test_validation_split_and_setting_parser():
    from ragrasp.studies.gai_tune import parse_setting, validation_split

    objs = [f"o{i}" for i in range(12)] * 2  # two scales per object
    v = validation_split(objs, 0.25, seed=0)
    assert len(v) == 3 and v == validation_split(objs, 0.25, seed=0) and set(v) < set(objs)
    assert v != validation_split(objs, 0.25, seed=1)
    assert len(validation_split(["a", "b"], 0.9)) == 1  # never all of them
    with pytest.raises(ValueError, match="at least 2"):
        validation_split(["a"], 0.5)
    s = parse_setting("30:jitter:0.5")
    assert (s.n_retr, s.fill, s.jitter, s.name) == (30, "jitter", 0.5, "retr30_jitter0.5")
    assert parse_setting(s.spec) == s
    assert parse_setting("100").name == "retr100" and parse_setting("100").fill == "random"
    for bad in ("x", "10:noise", "-1", "10:jitter:-1", "1:jitter:1:2"):
        with pytest.raises(ValueError, match="setting"):
            parse_setting(bad)


def test_validation_run_profile_excludes_the_parents_held_out_objects(tmp_path, capsys):
    """`python -m ragrasp.studies.gai_validation_run` writes a loadable profile: the parent's objects minus
    exactly the parent's held-out ones, only the stages Stage III tuning needs, and `tune --unseen`
    refuses a profile that excludes nothing (it would be a run whose held-out objects are real ones)."""
    from ragrasp.config import load_profile
    from ragrasp.objects.library import raw_objects
    from ragrasp.studies import gai_tune as tune
    from ragrasp.studies import gai_validation_run as validation_run

    parent = load_profile("demo")
    out = tmp_path / "demo_val.yaml"
    assert validation_run.main(["--profile", "demo", "--out", str(out)]) == 0
    val = load_profile(out)
    held = validation_run.parent_held_out_objects(parent)
    assert val.name == "demo_val" and list(val.objects.exclude) == held and len(held) == 16  # 49 objects (one sphere)
    parent_ids = {o.object_id for o in raw_objects(parent.objects)}
    assert {o.object_id for o in raw_objects(val.objects)} == parent_ids - set(held)
    assert not set(validation_run.parent_held_out_objects(val)) & set(held)  # its held-out: parent training objects
    assert val.learning.methods == ("nflow",) and not val.stage2.enabled and not val.stage3.fig5
    assert val.synthesis == parent.synthesis and val.learning.train_overrides == parent.learning.train_overrides
    with pytest.raises(SystemExit):
        tune.main(["--profile", "demo", "--unseen"])
    assert "excludes no objects" in capsys.readouterr().err
