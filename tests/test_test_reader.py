"""The test reader's added figures (issue #32 item 4) on synthetic verdict tables: the GAI / Base ratio
interval, DAS − single-label per objective, the real / procedural and per-scale breakdowns and the
per-object file beside the ledger. Synthetic tables, so each figure is known exactly."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ragrasp.config import load_profile

OBJECTS = {"test_s1_box_000": "procedural", "test_s1_cylinder_001": "procedural", "test_real_bunny": "real",
           "test_real_duck_vhacd": "real"}  # fmt: skip


def _results(rates: dict[tuple[str, float], float], n: int = 20, seed: int = 0) -> pa.Table:
    """Per-grasp verdicts (the evaluator's columns Table 4 / Table 2 read) with given per-scene GSRs."""
    rng = np.random.default_rng(seed)
    rows = []
    for (obj, scale), rate in rates.items():
        for k in range(n):
            rows.append({"scene_id": f"{obj}/scale{round(scale * 1000):03d}", "object_id": obj, "scale": scale,
                         "type_id": 1 + k % 2, "success": k < round(rate * n), "grasp": rng.normal(size=29).tolist(),
                         "pd": 0.002, "spd": 0.0, "contact_num": 3, "contact_dist": 0.001, "cdc": 0.01,
                         "delta_pos": 0.0, "delta_angle": 0.0})  # fmt: skip
    return pa.Table.from_pylist(rows)


def _rates(real: float, proc: float, bump06: float = 0.0) -> dict:
    return {(o, s): (real if w == "real" else proc) + (bump06 if s == 0.06 else 0.0)
            for o, w in OBJECTS.items() for s in (0.06, 0.10)}  # fmt: skip


@pytest.fixture
def prof(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text(f"name: t\nstorage_root: {tmp_path / 's'}\nobjects: {{n_objects: 2, kinds: [ellipsoid, mallet]}}\n"
                    "stage3: {bootstrap: 50}\n"
                    "test_objects:\n  scales: [0.06, 0.10]\n  sources:\n"
                    "    - {source: procedural, n_objects: 2, seed: 1, kinds: [box, cylinder], id_prefix: test_s1_}\n"
                    "    - {source: pybullet_data_meshes, id_prefix: test_real_, files: [bunny.obj, duck_vhacd.obj]}\n")  # fmt: skip
    return load_profile(path)


def _manifest(tmp_path) -> dict:
    from ragrasp.gai.ablation import BASE, BASE_COMP, GAI, GT_RET, PAPER_GAI

    rows = {BASE: _rates(0.2, 0.4), BASE_COMP: _rates(0.25, 0.4), GT_RET: _rates(0.3, 0.45),
            GAI: _rates(0.3, 0.6, bump06=0.1), PAPER_GAI: _rates(0.25, 0.5)}  # fmt: skip
    sel = {"single": _rates(0.5, 0.5), "random": _rates(0.3, 0.3), "das_div_tau0.9": _rates(0.4, 0.45),
           "das_succ_tau1.1": _rates(0.55, 0.6)}  # fmt: skip
    paths: dict = {"rows": {}, "selectors": {}}
    for group, tables in (("rows", rows), ("selectors", sel)):
        for k, (m, r) in enumerate(tables.items()):
            p = tmp_path / f"{group}_{k}.parquet"
            pq.write_table(_results(r, seed=k), p)
            paths[group][m] = str(p)
    return paths


def test_figures_add_ratio_das_and_world_breakdowns_per_scale(tmp_path, prof):
    from ragrasp.testset.read import figures

    out = tmp_path / "out"
    out.mkdir()
    f = figures(prof, _manifest(tmp_path), out)
    # GAI: real 40 / 30 % (0.06 / 0.10), procedural 70 / 60; Base: real 20, procedural 40
    assert f["gai_gsr"] == pytest.approx(100 * (0.4 + 0.3 + 0.7 + 0.6) / 4)
    assert f["real_gai_gsr"] == pytest.approx(35.0) and f["real_base_gsr"] == pytest.approx(20.0)
    assert f["procedural_gai_gsr"] == pytest.approx(65.0) and f["procedural_base_gsr"] == pytest.approx(40.0)
    assert f["real_paired_diff"] == pytest.approx(15.0) and f["procedural_paired_diff"] == pytest.approx(25.0)
    assert f["real_paired_ci_low"] <= 15.0 <= f["real_paired_ci_high"] and f["real_n_objects"] == 2
    assert f["gain_rel_ci_low"] <= f["gain_rel"] <= f["gain_rel_ci_high"] and f["gain_rel_ci_low"] > 1.0
    # DAS − single-label, per objective: div 40/45 vs 50 -> -7.5; succ 55/60 vs 50 -> +7.5 (paired per object)
    assert f["das_vs_single_div_diff"] == pytest.approx(-7.5) and f["das_vs_single_succ_diff"] == pytest.approx(7.5)
    assert f["das_vs_single_div_ci_high"] < 0 < f["das_vs_single_succ_ci_low"]
    assert f["das_vs_single_div_selector"] == "das_div_tau0.9"
    # per scale: GAI's +10 points at 0.06 show in that scale only
    s06, s10 = f["by_scale"]["0.060"], f["by_scale"]["0.100"]
    assert s06["real_gai_gsr"] == pytest.approx(40.0) and s10["real_gai_gsr"] == pytest.approx(30.0)
    assert s06["gai_gsr"] - s10["gai_gsr"] == pytest.approx(10.0) and s10["real_base_gsr"] == pytest.approx(20.0)
    json.dumps(f)  # the ledger line stays JSON
    # the per-object file: one row per (row or selector, object, scale), enough to recompute any subset
    t = pq.read_table(out / "per_object.parquet").to_pylist()
    assert len(t) == (5 + 4) * 4 * 2
    gai_real = [r for r in t if r["method"] == "Base+Comp+Data+Ret" and r["world"] == "real"]
    assert 100 * sum(r["n_success"] for r in gai_real) / sum(r["n_grasps"] for r in gai_real) == pytest.approx(35.0)
    assert {r["method"] for r in t} >= {"Base", "selector:single", "selector:das_succ_tau1.1"}


def test_ratio_interval_is_paired_and_tight_for_a_constant_ratio():
    """GAI exactly twice Base on every object: every resample has ratio 2 (a paired bootstrap); a ratio
    of two independently resampled GSRs would scatter around 2."""
    from ragrasp.testset.read import gain_ratio_interval

    base = _results({(f"o{k}", 0.06): r for k, r in enumerate((0.1, 0.2, 0.3, 0.4, 0.15))})
    gai = _results({(f"o{k}", 0.06): 2 * r for k, r in enumerate((0.1, 0.2, 0.3, 0.4, 0.15))})
    lo, hi = gain_ratio_interval(gai, base, n_boot=200, seed=0)
    assert lo == pytest.approx(2.0) and hi == pytest.approx(2.0)
    noisy = _results({(f"o{k}", 0.06): r for k, r in enumerate((0.5, 0.2, 0.6, 0.45, 0.2))})
    lo, hi = gain_ratio_interval(noisy, base, n_boot=200, seed=0)
    point = (0.5 + 0.2 + 0.6 + 0.45 + 0.2) / (0.1 + 0.2 + 0.3 + 0.4 + 0.15)
    assert lo < point < hi


def test_per_object_file_goes_beside_the_ledger_and_the_line_names_it(tmp_path):
    import datetime as dt

    from ragrasp.testset.read import write_per_object

    src = tmp_path / "per_object.parquet"
    pq.write_table(pa.table({"method": ["Base"], "n_grasps": [3]}), src)
    ledger = tmp_path / "docs" / "test_ledger.jsonl"
    when = dt.datetime(2026, 12, 25, 14, 0, tzinfo=dt.timezone.utc)
    rel = write_per_object(src, ledger, when, "abcdef1234")
    assert rel == "test_ledger_objects/20261225T140000Z_abcdef1.parquet"
    assert write_per_object(src, ledger, when, "abcdef1234") == "test_ledger_objects/20261225T140000Z_abcdef1_2.parquet"
    assert pq.read_table(ledger.parent / rel).to_pylist() == [{"method": "Base", "n_grasps": 3}]


def test_a_world_without_test_objects_keeps_its_keys_as_none():
    from ragrasp.testset.read import breakdowns

    base = _results({("test_s1_box_000", 0.06): 0.2, ("test_s1_cylinder_001", 0.06): 0.3})
    gai = _results({("test_s1_box_000", 0.06): 0.4, ("test_s1_cylinder_001", 0.06): 0.5})
    b = breakdowns(gai, base, {o: w for o, w in OBJECTS.items()}, n_boot=50, seed=0)
    assert b["real_gai_gsr"] is None and b["real_n_objects"] == 0 and b["procedural_gai_gsr"] == pytest.approx(45.0)
    assert list(b["by_scale"]) == ["0.060"] and b["by_scale"]["0.060"]["paired_diff"] == pytest.approx(20.0)
