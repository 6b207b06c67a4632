"""DAS library: ledger pivot, leave-self-out training rows, targets, selection rule and τ semantics,
seeded training with exact resume, a learnable task where DAS beats random, Table 2 / Fig. 6 writers."""

from __future__ import annotations

import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from ragrasp.das import (
    DasSelector,
    OracleSelector,
    RandomSelector,
    SelectorConfig,
    SingleLabelSelector,
    SuccessTable,
    TABLE2_TAUS,
    build_training_data,
    candidate_mask,
    load_selector,
    retrieved_inputs,
    retrieved_rates,
    saturation_logit,
    select_types,
    standard_selectors,
    train_selector,
    types_per_object,
    write_fig6,
    write_table2,
)
from ragrasp.das.data import LEDGER_SCHEMA
from ragrasp.das.train import LOSSES_NAME, PLOT_NAME, selector_targets
from ragrasp.retrieval.index import RetrievalIndex
from ragrasp.studies.das_experiment import held_out_metrics
from ragrasp.studies.das_synthetic import synthetic_type_data

FAST = {"hidden": 64, "head_hidden": 32, "n_blocks": 1, "batch_size": 32, "max_iter": 250, "val_every": 100,
        "ckpt_every": 1000, "val_fraction": 0.2}  # fmt: skip


@pytest.fixture(scope="module", autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def data():
    return synthetic_type_data(n_train_objects=40, n_test_objects=20, seed=3)


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    root = tmp_path_factory.mktemp("das")
    table = data.table
    das = load_selector(train_selector(SelectorConfig(**FAST), data.index, table, root / "das"))
    single = load_selector(train_selector(SelectorConfig(kind="single", **FAST), data.index, table, root / "single"))
    s_test = retrieved_inputs(das, data.index, table, data.test_features)
    np.testing.assert_array_equal(s_test, retrieved_rates(data.index, table, data.test_features)[0])
    with pytest.raises(ValueError, match="type axis"):
        retrieved_inputs(das, data.index, SuccessTable.from_ledger(data.ledger, (*data.type_ids, 33)), data.test_features)
    return {"das": das, "single": single, "s_test": s_test, "root": root}


def _ledger(rows: list[tuple]) -> pa.Table:
    cols = list(LEDGER_SCHEMA)
    return pa.table({c: pa.array([r[k] for r in rows], type=LEDGER_SCHEMA[c]) for k, c in enumerate(cols)})


# ------------------------------------------------------------------------------------------------ ledger


def test_ledger_pivot_rates_and_nan():
    t = SuccessTable.from_ledger(_ledger([
        ("a/scale060", "a", 0.06, 1, 10, 10, 7), ("a/scale060", "a", 0.06, 14, 10, 0, 0),
        ("b/scale060", "b", 0.06, 14, 10, 8, 2),
    ]))  # fmt: skip
    assert t.scene_ids == ("a/scale060", "b/scale060") and t.type_ids == (1, 14)
    r = t.rates
    assert r[0, 0] == pytest.approx(0.7) and np.isnan(r[0, 1])  # evaluated 0 -> NaN
    assert np.isnan(r[1, 0]) and r[1, 1] == pytest.approx(0.25)  # type absent for b -> NaN
    with pytest.raises(KeyError, match="'c/scale060'"):
        t.rows(["c/scale060"])


@pytest.mark.parametrize(
    "rows, match",
    [
        ([("a/scale060", "a", 0.06, 1, 10, 5, 6)], "n_success <= n_evaluated"),
        ([("a/scale060", "a", 0.06, 1, 4, 5, 1)], "n_generated"),
        ([("a/scale060", "a", 0.06, 0, 10, 5, 1)], "taxonomy id"),
        ([("a/scale060", "b", 0.06, 1, 10, 5, 1)], "object_id 'b'"),
        ([("a/scale060", "a", 0.06, 1, 10, 5, 1)] * 2, "duplicate row"),
    ],
)
def test_ledger_rejects_bad_rows(rows, match):
    with pytest.raises(ValueError, match=match):
        SuccessTable.from_ledger(_ledger(rows))


def test_ledger_missing_column_is_named(tmp_path):
    path = tmp_path / "ledger.parquet"
    pq.write_table(_ledger([("a/scale060", "a", 0.06, 1, 10, 5, 1)]).drop_columns(["n_success"]), path)
    with pytest.raises(ValueError, match=r"ledger.parquet: missing ledger column\(s\) \['n_success'\]"):
        SuccessTable.from_ledger(path)


# ------------------------------------------------------------------------------------------------ training rows


def test_training_rows_leave_self_out(data):
    table = data.table
    td = build_training_data(data.index, table)
    n, t, f = len(data.index), len(data.type_ids), data.index.dim
    assert len(td) == n and td.features.shape == (n, f) and td.s_retrieved.shape == (n, t) and td.rates.shape == (n, t)
    objs = np.asarray(data.index.object_ids)
    own = table.rates[table.rows(td.scene_ids)]
    np.testing.assert_array_equal(np.isnan(td.rates), np.isnan(own))
    for i in range(n):
        j = td.neighbours[i, 0]
        assert objs[j] != td.object_ids[i]  # never its own object, at any scale
        # k = 1: s is exactly the neighbour's rates, and that neighbour is the nearest other-object scene
        np.testing.assert_array_equal(td.s_retrieved[i], table.rates[table.rows([data.index.scene_ids[j]])[0]])
        d = data.index.distances(data.index.features[i])
        assert d[j] == pytest.approx(d[objs != td.object_ids[i]].min())


def test_own_object_stats_never_reach_own_input(data):
    """Rewrite every row of object 0 in the ledger: its scenes' inputs must not change at all."""
    led = data.ledger
    target = data.index.object_ids[0]
    ok = np.asarray(led.column("n_success").to_pylist())
    ev = np.asarray(led.column("n_evaluated").to_pylist())
    is_t = np.asarray(led.column("object_id").to_pylist()) == target
    altered = led.set_column(led.column_names.index("n_success"), "n_success", pa.array(np.where(is_t, ev - ok, ok)))
    base = build_training_data(data.index, SuccessTable.from_ledger(led, data.type_ids), k=3)
    alt = build_training_data(data.index, SuccessTable.from_ledger(altered, data.type_ids), k=3)
    mine = np.asarray(base.object_ids) == target
    assert mine.sum() == 3
    np.testing.assert_array_equal(base.s_retrieved[mine], alt.s_retrieved[mine])
    assert not np.array_equal(base.rates[mine], alt.rates[mine], equal_nan=True)  # the targets did change


def test_k_neighbours_weighted_mean_skips_nan():
    idx = RetrievalIndex(("q/scale060", "a/scale060", "b/scale060"), ("q", "a", "b"),
                         np.array([[0.0], [1.0], [2.0]], np.float32))  # fmt: skip
    t = SuccessTable.from_ledger(_ledger([
        ("q/scale060", "q", 0.06, 1, 4, 4, 4), ("q/scale060", "q", 0.06, 2, 4, 4, 4),
        ("a/scale060", "a", 0.06, 1, 4, 4, 1), ("a/scale060", "a", 0.06, 2, 4, 0, 0),
        ("b/scale060", "b", 0.06, 1, 4, 4, 3), ("b/scale060", "b", 0.06, 2, 4, 4, 2),
    ]))  # fmt: skip
    s, nb, nd = retrieved_rates(idx, t, np.array([[0.0]]), k=2, exclude_objects=[("q",)])
    assert nb.tolist() == [[1, 2]] and nd.tolist() == [[1.0, 4.0]]
    w = np.array([1.0, 0.25])
    assert s[0, 0] == pytest.approx((w @ [0.25, 0.75]) / w.sum())  # 1/d weights
    assert s[0, 1] == pytest.approx(0.5)  # a never evaluated type 2: b alone
    s_u, _, _ = retrieved_rates(idx, t, np.array([[0.0]]), k=2, weighting="uniform", exclude_objects=[("q",)])
    assert s_u[0, 0] == pytest.approx(0.5)


def test_targets_soft_threshold_and_ties():
    r = np.array([[0.8, 0.8, 0.1, np.nan], [0.0, 0.0, np.nan, 0.0]])
    soft = selector_targets(r, SelectorConfig(head1_targets="soft"))
    np.testing.assert_allclose(soft["y1"], [[0.8, 0.8, 0.1, 0.0], [0, 0, 0, 0]])
    np.testing.assert_array_equal(soft["m1"], [[1, 1, 1, 0], [1, 1, 0, 1]])
    np.testing.assert_allclose(soft["y2"][0], [0.5, 0.5, 0, 0])  # tie -> uniform over the tied best
    assert soft["w2"].tolist() == [1.0, 0.0]  # nothing succeeded -> no most-probable type
    thr = selector_targets(r, SelectorConfig(head1_targets="threshold", head1_bar=0.5))
    np.testing.assert_array_equal(thr["y1"][0], [1, 1, 0, 0])
    rel = selector_targets(np.array([[0.2, 0.1, 0.05, np.nan], [0.0, 0.0, np.nan, 0.0]]), SelectorConfig())
    assert SelectorConfig().head1_targets == "relative"  # the default: rates over the object's best
    np.testing.assert_allclose(rel["y1"], [[1.0, 0.5, 0.25, 0.0], [0, 0, 0, 0]])  # nothing succeeded -> all 0
    np.testing.assert_allclose(rel["y2"], [[1, 0, 0, 0], [1 / 3, 1 / 3, 0, 1 / 3]])
    rthr = selector_targets(np.array([[0.2, 0.1, 0.15, np.nan], [0.0, 0.0, np.nan, 0.0]]),
                            SelectorConfig(head1_targets="relative_threshold", head1_bar=0.7))  # fmt: skip
    np.testing.assert_array_equal(rthr["y1"], [[1, 0, 1, 0], [0, 0, 0, 0]])  # 0.15 >= 0.7 x 0.2; none when best is 0


# ------------------------------------------------------------------------------------------------ τ semantics


def test_candidate_mask_saturation_and_tau_one():
    z = np.array([[40.0, 17.0, 16.0, 0.0, -3.0]], np.float32)
    assert 16.0 < saturation_logit() < 17.5
    assert not candidate_mask(z, 1.0).any() and not candidate_mask(z, 1.1).any()  # exact: τ >= 1 admits nothing
    assert candidate_mask(z, 1.0, "float32").tolist() == [[True, True, False, False, False]]  # float32 rounds to 1
    assert not candidate_mask(z, 1.1, "float32").any()
    assert candidate_mask(z, 0.5).tolist() == [[True, True, True, True, False]]
    assert candidate_mask(z, 0.0).all()
    with pytest.raises(ValueError, match="tau mode"):
        candidate_mask(z, 0.5, "float16")


def test_tau_above_one_is_exactly_single_label(data, trained):
    net, s = trained["das"], trained["s_test"]
    want = SingleLabelSelector(net).select(data.test_features, s, 7, seed=0)
    _, head2 = net.logits(data.test_features, s)
    np.testing.assert_array_equal(want[:, 0], np.asarray(net.type_ids)[head2.argmax(1)])
    for tau, mode in ((1.1, "exact"), (1.1, "float32"), (1.0, "exact"), (5.0, "exact")):
        for seed in (0, 1):
            got = select_types(net, data.test_features, s, 7, tau, seed, mode=mode)
            np.testing.assert_array_equal(got, want)


def test_select_draws_only_candidates_and_is_seeded(data, trained):
    net, s = trained["das"], trained["s_test"]
    multi, single = net.logits(data.test_features, s)
    # a τ below some scenes' best head-1 probability and above others' (relative targets put every
    # scene's best type near 1), so both branches are exercised
    tau = float(np.quantile(1.0 / (1.0 + np.exp(-multi.astype(np.float64).max(1))), 0.3))
    cand = candidate_mask(multi, tau)
    assert cand.any(1).sum() >= 3 and (~cand.any(1)).sum() >= 1 and (cand.sum(1) >= 2).any()
    a = select_types(net, data.test_features, s, 50, tau, seed=4, scene_ids=list(data.test_scene_ids))
    ids = np.asarray(net.type_ids)
    for i in range(len(a)):
        allowed = set(ids[cand[i]]) if cand[i].any() else {ids[single[i].argmax()]}
        assert set(a[i].tolist()) <= allowed
        if cand[i].sum() >= 2:
            assert len(set(a[i].tolist())) >= 2  # drawn per grasp, not per scene
    np.testing.assert_array_equal(a, select_types(net, data.test_features, s, 50, tau, seed=4,
                                                  scene_ids=list(data.test_scene_ids)))  # fmt: skip
    assert not np.array_equal(a, select_types(net, data.test_features, s, 50, tau, seed=5,
                                              scene_ids=list(data.test_scene_ids)))  # fmt: skip
    rev = select_types(net, data.test_features[::-1], s[::-1], 50, tau, seed=4, scene_ids=list(data.test_scene_ids)[::-1])
    np.testing.assert_array_equal(rev[::-1], a)  # keyed by scene id: batch order does not matter
    with pytest.raises(ValueError, match="s_retrieved must be"):
        select_types(net, data.test_features, s[:, :2], 5, 0.5, 0)
    with pytest.raises(ValueError, match="no head 1"):
        select_types(trained["single"], data.test_features, s, 5, 0.5, 0)


# ------------------------------------------------------------------------------------------------ training


def test_training_is_seeded_and_resume_is_exact(data, tmp_path):
    cfg = SelectorConfig(**{**FAST, "max_iter": 40, "ckpt_every": 30, "val_every": 20})
    table = data.table
    full = train_selector(cfg, data.index, table, tmp_path / "full")
    again = train_selector(cfg, data.index, table, tmp_path / "again")
    part = tmp_path / "part"
    train_selector(cfg, data.index, table, part, stop_after=25)
    assert torch.load(part / "checkpoint.pt", weights_only=False)["step"] == 25
    resumed = train_selector(cfg, data.index, table, part)
    sd = [load_selector(p).state_dict() for p in (full, again, resumed)]
    for k in sd[0]:
        assert torch.equal(sd[0][k], sd[1][k]), k
        assert torch.equal(sd[0][k], sd[2][k]), k
    hist = pq.read_table(part / LOSSES_NAME).to_pydict()
    assert hist["step"].count(39) == 1 and "val" in hist["split"]
    assert (part / PLOT_NAME).read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="another selector config"):
        train_selector(cfg.model_copy(update={"lr": 2e-3}), data.index, table, part)
    net = load_selector(resumed)
    assert net.type_ids == data.type_ids and net.cfg == cfg
    assert np.all(net.feat_std.numpy() > 0) and np.isfinite(net.rate_fill.numpy()).all()


def test_das_beats_random_on_a_learnable_task(data, trained):
    s = trained["s_test"]
    das = held_out_metrics(DasSelector(trained["das"], 0.7), data, s)
    rnd = held_out_metrics(RandomSelector(data.type_ids), data, s)
    single = held_out_metrics(SingleLabelSelector(trained["single"]), data, s)
    assert das["mean_success"] > rnd["mean_success"] + 0.2, (das, rnd)
    assert single["top_type_acc"] > rnd["top_type_acc"] + 0.2, (single, rnd)
    assert das["types_per_object"] > held_out_metrics(DasSelector(trained["das"], 1.1), data, s)["types_per_object"]


def test_standard_selectors_share_one_call_shape(data, trained):
    oracle_table = SuccessTable.from_ledger(data.test_ledger, data.type_ids)
    sels = standard_selectors(trained["das"], trained["single"], oracle_table)
    assert list(sels) == ["single", "random", "oracle", *[f"das_tau{t:g}" for t in TABLE2_TAUS]]
    for name, sel in sels.items():
        out = sel.select(data.test_features, trained["s_test"], 4, 0, scene_ids=list(data.test_scene_ids))
        assert out.shape == (len(data.test_features), 4) and out.dtype == np.int64, name
        assert set(out.ravel().tolist()) <= set(data.type_ids), name
    with pytest.raises(ValueError, match="kind 'single'"):
        standard_selectors(trained["das"], trained["das"])


def test_oracle_takes_best_observed_type(data):
    oracle = OracleSelector(SuccessTable.from_ledger(data.test_ledger, data.type_ids))
    picks = oracle.select(data.test_features, None, 3, 0, scene_ids=list(data.test_scene_ids))
    rates = oracle.table.rates[oracle.table.rows(data.test_scene_ids)]
    best = np.nanmax(rates, axis=1)
    col = {t: j for j, t in enumerate(data.type_ids)}
    for i, row in enumerate(picks):
        assert len(set(row.tolist())) == 1 and rates[i, col[int(row[0])]] == best[i]
    with pytest.raises(ValueError, match="needs scene_ids"):
        oracle.select(data.test_features, None, 3, 0)


# ------------------------------------------------------------------------------------------------ tables


def _results(n_objects: int, types_per_obj: int, gsr: float, seed: int) -> pa.Table:
    rng = np.random.default_rng(seed)
    rows = []
    for o in range(n_objects):
        for g in range(12):
            q = rng.normal(size=4)
            pose = np.concatenate([rng.normal(scale=0.05, size=3), q / np.linalg.norm(q), rng.uniform(0, 1, 22)])
            rows.append({"scene_id": f"obj{o}/scale060", "object_id": f"obj{o}", "scale": 0.06,
                         "success": bool(rng.random() < gsr), "grasp": pose.tolist(), "type_id": 1 + g % types_per_obj,
                         "pd": 0.002, "spd": 0.0, "contact_num": 3, "contact_dist": 0.001, "cdc": 0.01,
                         "delta_pos": 0.0, "delta_angle": 0.0})  # fmt: skip
    return pa.Table.from_pylist(rows)


def test_table2_and_fig6_writers(tmp_path):
    res = {"single": _results(6, 1, 0.7, 0), "random": _results(6, 4, 0.3, 1), "das_tau0.9": _results(6, 2, 0.65, 2)}
    assert types_per_object(res["random"]) == 4.0
    pq_path, md_path = write_table2(res, tmp_path, n_boot=10)
    t = pq.read_table(pq_path).to_pydict()
    assert t["method"] == ["single", "random", "das_tau0.9"] and t["types_per_object"] == [1.0, 4.0, 2.0]
    assert all(lo <= v <= hi for v, lo, hi in zip(t["gsr"], t["gsr_lo"], t["gsr_hi"]))
    assert t["cdc_mm"][0] == pytest.approx(10.0)
    md = md_path.read_text()
    assert "| Method | GSR ↑ | OSR ↑ | CDC ↓ | PD ↓ | SPD ↓ | D ↓ |" in md and md.count("\n| ") == 4
    sweep = {tau: _results(6, k, 0.6, 10 + k) for k, tau in enumerate((0.5, 0.8, 1.1), start=1)}
    f_pq, f_png = write_fig6(sweep, tmp_path, references={"single": res["single"]}, n_boot=10)
    ft = pq.read_table(f_pq).to_pydict()
    assert ft["tau"] == [0.5, 0.8, 1.1] and len(ft["d"]) == 3 and ft["types_per_object"] == [1.0, 2.0, 3.0]
    assert f_png.read_bytes()[:4] == b"\x89PNG" and f_png.stat().st_size > 5000
    with pytest.raises(ValueError, match=r"missing column\(s\) \['type_id'\]"):
        write_table2({"x": res["single"].drop_columns(["type_id"])}, tmp_path)


def test_tau_diagnostics_count_admissions_feasible_types_and_the_target(tmp_path):
    """The report's τ section: admission per τ in both modes (a saturated logit is admitted by float32
    τ = 1.0 only), feasible types per scene, and the τ = 1.0 target rule checked against Table 2."""
    from ragrasp.reports.das_tau import admission_table, feasible_types, tau_target_rows, write_tau_diagnostics

    logits = np.array([[20.0, 0.0, -3.0], [2.0, 1.0, -20.0]], np.float32)  # p: [1.0(f32), .5, .05], [.88, .73, 0]
    adm = {(r["mode"], r["tau"]): r for r in admission_table(logits, (0.5, 0.8, 1.0, 1.1)).to_pylist()}
    assert adm[("exact", 0.5)]["mean_types_admitted"] == 2.0  # 20, 0 (p = 0.5 exactly), then 2, 1
    assert adm[("exact", 0.8)]["mean_types_admitted"] == 1.0 and adm[("exact", 0.8)]["fallback_share"] == 0.0
    assert adm[("exact", 1.0)]["mean_types_admitted"] == 0.0 and adm[("exact", 1.0)]["fallback_share"] == 1.0
    assert adm[("float32", 1.0)]["mean_types_admitted"] == 0.5 and adm[("float32", 1.1)]["mean_types_admitted"] == 0.0
    rates = np.array([[0.8, 0.5, 0.1], [0.0, 0.0, np.nan], [0.2, 0.15, 0.6]])
    f = feasible_types(rates)
    assert f["scenes"] == 3 and f["relative"] == pytest.approx((2 + 0 + 1) / 3) and f["absolute"] == pytest.approx(3 / 3)
    t2 = pa.Table.from_pylist([{"method": "single", "gsr": 66.0, "d": 47.0, "types_per_object": 1.7},
                               {"method": "das_tau0.5", "gsr": 65.0, "d": 41.0, "types_per_object": 3.5},
                               {"method": "das_tau1", "gsr": 66.0, "d": 46.5, "types_per_object": 1.8}])  # fmt: skip
    rows = {r["tau"]: r for r in tau_target_rows(t2, (0.5, 0.8, 1.0))}
    assert sorted(rows) == [0.5, 1.0] and rows[0.5]["meets"] and not rows[1.0]["meets"]
    assert rows[0.5]["delta_d"] == pytest.approx(-6.0) and rows[1.0]["delta_gsr"] == 0.0
    pq_path, md_path = write_tau_diagnostics(logits, (0.5, 1.0), rates, rates[:2], t2, tmp_path)
    md = md_path.read_text()
    assert "largest logit **20.00**" in md and "only float32 rounding would admit a type (0.50 per scene)" in md
    assert "the target does not hold" in md and "meeting the target's rule: 0.5." in md
    diag = {(r["mode"], r["tau"]): r for r in pq.read_table(pq_path).to_pylist()}
    assert len(diag) == 4  # head 1 vs the held-out feasible types [[T, T, F], [F, F, F]]
    assert diag[("exact", 0.5)]["admitted_feasible_share"] == 0.5 and diag[("exact", 0.5)]["feasible_admitted_share"] == 1.0
    assert math.isnan(diag[("exact", 1.0)]["admitted_feasible_share"]) and diag[("exact", 1.0)]["feasible_admitted_share"] == 0.0
    assert "| 0.5 | 2.00 | 0 % | 50 % | 100 % | 2.00 |" in md
    with pytest.raises(ValueError, match="held-out rates have shape"):
        admission_table(logits, (0.5,), rates)
    with pytest.raises(ValueError, match="no 'single' row"):
        tau_target_rows(t2.filter(pa.compute.not_equal(t2["method"], "single")), (0.5,))


def test_package_imports_stay_inside_its_contract():
    """ragrasp.das must not import Prefect, the flows/tasks packages, or the grasp-model code."""
    import ast
    from pathlib import Path

    import ragrasp.das

    forbidden = ("prefect", "flows", "tasks", "ragrasp.models")
    for path in Path(ragrasp.das.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
                [node.module or ""] if isinstance(node, ast.ImportFrom) else [])  # fmt: skip
            for name in names:
                assert not any(name == f or name.startswith(f + ".") for f in forbidden), (path.name, name)


# ------------------------------------------------------------------------------------------------ validation split


def test_validate_variants_trains_without_validation_objects_and_picks_by_the_declared_rule(tmp_path):
    from ragrasp.das.validate import pick, subset_index, validate_variants

    data = synthetic_type_data(n_train_objects=16, n_test_objects=2, seed=5)
    base = SelectorConfig(hidden=32, head_hidden=16, max_iter=60, val_fraction=0.0, ckpt_every=10_000)
    variants = {"relative": {}, "thr": {"head1_targets": "relative_threshold", "head1_bar": 0.5, "weight_decay": 0.0,
                                        "max_iter_factor": 2}}  # fmt: skip
    table = validate_variants(data.index, data.table, base, tmp_path, variants=variants, val_fraction=0.25, keep=10)
    rows = table.to_pylist()
    n_val = rows[0]["n_val_objects"]
    assert n_val == 4 and all(r["n_val_objects"] == n_val for r in rows)
    # every selector was trained on the other 12 objects' scenes only
    for name in ("single", "relative", "thr"):
        state = torch.load(tmp_path / name / "checkpoint.pt", weights_only=False)
        assert state["data"]["n_train"] == len(data.index) - rows[0]["n_val_scenes"]
    thr_state = torch.load(tmp_path / "thr" / "checkpoint.pt", weights_only=False)
    assert thr_state["step"] == 120 and thr_state["config"]["weight_decay"] == 0.0
    by = {(r["selector"], r["mode"], r["tau"]): r for r in rows if r["selector"].startswith(("relative", "thr"))}
    # exact τ >= 1.0 admits no head-1 type, so the plan is head 2's argmax: scored here by hand from the saved
    # net (SingleLabelSelector on it, not the τ path), on V's scenes with s^retr from the training objects only
    from ragrasp.das.train import split_objects
    from ragrasp.das.validate import plan_scores

    val = split_objects(data.index.object_ids, 0.25, 0)
    train_index = subset_index(data.index, set(data.index.object_ids) - val)
    vrows = [i for i, o in enumerate(data.index.object_ids) if o in val]
    v_scenes = [data.index.scene_ids[i] for i in vrows]
    net = load_selector(tmp_path / "relative" / "checkpoint.pt")
    s = retrieved_rates(train_index, data.table, data.index.features[vrows], k=net.cfg.k_retrieved,
                        weighting=net.cfg.weighting)[0]  # fmt: skip
    picks = SingleLabelSelector(net).select(data.index.features[vrows], s, 10, 0, scene_ids=v_scenes)
    head2 = plan_scores(picks, data.table.rates[data.table.rows(v_scenes)], net.type_ids,
                        [data.index.object_ids[i] for i in vrows])  # fmt: skip
    for tau in (1.0, 1.1):
        row = by[("relative", "exact", tau)]
        assert {k: row[k] for k in head2} == pytest.approx(head2), tau
    assert by[("relative", "exact", 0.5)]["types_per_object"] != head2["types_per_object"]  # τ < 1 is another plan
    oracle = next(r for r in rows if r["selector"] == "oracle")
    assert all(oracle["expected_success"] >= r["expected_success"] - 1e-9 for r in rows)  # the upper bound
    choice = pick(table, tolerance=100.0)  # every reading qualifies: the most types per object wins
    assert choice["types_per_object"] == max(r["types_per_object"] for r in rows if r["tau"] == 1.0)
    assert pick(table, tolerance=-100.0)["selector"] is None
    assert subset_index(data.index, {data.index.object_ids[0]}).object_ids == (data.index.object_ids[0],) * \
        data.index.object_ids.count(data.index.object_ids[0])


def test_operating_points_task_chooses_tau_on_training_objects_only(tmp_path):
    """The Stage II task behind Table 2's div / succ rows: τ from V's ledger, written with its table."""
    from ragrasp.das.validate import can_validate
    from tasks.das import operating_points_task
    from ragrasp.gai.config import Stage2Config

    data = synthetic_type_data(n_train_objects=12, n_test_objects=2, seed=6)
    index_dir = data.index.save(tmp_path / "index")
    ledger = tmp_path / "ledger.parquet"
    pq.write_table(data.ledger, ledger)
    cfg = SelectorConfig(hidden=32, head_hidden=16, max_iter=40, val_fraction=0.0, ckpt_every=10_000)
    stage2 = Stage2Config(taus=(0.5, 0.9, 1.1))
    points = operating_points_task.fn(cfg, index_dir, ledger, tmp_path / "validate", stage2, 10)
    table = pq.read_table(tmp_path / "validate" / "validation.parquet")
    assert points["succ"] in stage2.taus and (points["div"] is None or points["div"] in stage2.taus)
    # the declared rule, read off the written validation table by hand (not by calling operating_points again)
    das_rows = {r["tau"]: r for r in table.to_pylist() if r["selector"] == "das" and r["mode"] == "exact"}
    assert sorted(das_rows) == sorted(stage2.taus)
    assert das_rows[points["succ"]]["expected_success"] == max(r["expected_success"] for r in das_rows.values())
    single = next(r for r in table.to_pylist() if r["selector"] == "single")["expected_success"]
    within = [r for r in das_rows.values() if r["expected_success"] >= single - stage2.tolerance]
    if within:
        assert points["div"] is not None
        assert das_rows[points["div"]]["types_per_object"] == max(r["types_per_object"] for r in within)
        assert das_rows[points["div"]]["expected_success"] >= single - stage2.tolerance
    else:
        assert points["div"] is None
    assert "operating_points" in (tmp_path / "validate" / "validation.md").read_text()
    assert not can_validate(["a", "a", "b"], 0.25) and can_validate(["a", "b", "c"], 0.25)


def test_validate_cli_on_a_synthetic_ledger(tmp_path, capsys):
    import json

    from ragrasp.studies.das_validate import main

    assert main(["--synthetic", "0.35", "--out", str(tmp_path), "--set", "max_iter=5", "hidden=8", "head_hidden=4",
                 "weight_decay=0", "--variants", "relative", "relative_threshold0.8"]) == 0  # fmt: skip
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {r["selector"] for r in last["rows"]} == {"single", "random", "oracle", "relative", "relative_threshold0.8"}
    state = torch.load(tmp_path / "relative_threshold0.8" / "checkpoint.pt", weights_only=False)
    assert state["config"]["max_iter"] == 5 and state["config"]["weight_decay"] == 0.0
    assert state["config"]["head1_targets"] == "relative_threshold" and (tmp_path / "validation.md").exists()
    with pytest.raises(SystemExit):
        main(["--synthetic", "0.35"])  # no --out
