"""The static HTML run report, opened in headless Chromium: every image loads, every table has rows,
no console error, nothing fetched from outside the report folder."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pyarrow as pa
import pytest

from ragrasp.atomic import write_parquet
from ragrasp.config import load_profile
from ragrasp.gai.ablation import BASE, GAI, write_ablation
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.library import build_object_set
from ragrasp.objects.manifest import write_manifest
from ragrasp.reports.html_check import check_in_browser, chromium_path
from ragrasp.reports.html_report import report_dir, write_html_report
from ragrasp.reports.run_report import write_run_report
from ragrasp.reports.timings import StageClock
from ragrasp.sim.evaluator import evaluate_grasp_set
from ragrasp.synthesis.heuristic import power_grasps
from ragrasp.sim.grasp_set import GraspSet

needs_chromium = pytest.mark.skipif(chromium_path() is None, reason="chromium not installed (scripts/setup.sh)")


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    """A run directory with real artifacts: object manifest, evaluated grasps as two methods' results
    (heuristic power grasps, typed 1 / 2), the Table 4 writer on them, and a stage clock."""
    run = tmp_path_factory.mktemp("html") / "storage" / "runs" / "small"
    cfg = ObjectSetConfig(source="procedural", n_objects=2, seed=0, kinds=("box", "cylinder"), scales=(0.06,))
    objects = build_object_set(cfg)
    write_manifest(objects.manifest, run / "objects_manifest.parquet")
    grasps = GraspSet.concatenate([power_grasps(a, 3, seed=k) for k, a in enumerate(objects)])
    table = evaluate_grasp_set(grasps, objects.get, workers=1)
    table = table.append_column("type_id", pa.array(np.arange(table.num_rows) % 2 + 1, pa.int64()))
    for name in ("results_base.parquet", "results_base_comp_data_ret.parquet"):
        write_parquet(table, run / "gai" / name)
    write_ablation({BASE: table, GAI: table}, run / "gai", n_boot=50, seed=0)
    clock = StageClock(run, "small")
    with clock.stage("objects"):
        pass
    clock.save()
    return run, objects


@needs_chromium
def test_small_run_report_loads_cleanly_in_chromium(small_run):
    run, objects = small_run
    rep = write_html_report(run, lookup=objects.get, title="small")
    assert rep.page == report_dir(run) / "index.html" and rep.page.exists()
    assert {"table4", "gallery", "objects", "timings"} <= set(rep.tables)
    assert any(s.startswith("Grasp gallery") for s in rep.sections)
    seen = check_in_browser(rep.page)
    assert len(seen.images) == len(rep.images) >= 2 + len(rep.tables["gallery"])  # thumbnails + gallery
    assert seen.broken_images == [] and seen.empty_tables == 0 and len(seen.table_rows) >= 3
    assert seen.console_errors == []
    assert all(u.startswith(rep.page.parent.as_uri()) for u in seen.requests)  # self-contained: no network
    assert "fails under force" in rep.page.read_text() or "fails: penetration" in rep.page.read_text()
    # the check can fail: a missing image is seen by the browser, and logged as a console error
    victim = rep.images[-1]
    moved = victim.with_suffix(".bak")
    shutil.move(victim, moved)
    try:
        broken = check_in_browser(rep.page)
        assert broken.broken_images == [victim.name if victim.parent == rep.page.parent else
                                        str(victim.relative_to(rep.page.parent))]  # fmt: skip
        assert broken.console_errors
    finally:
        shutil.move(moved, victim)
    assert write_run_report(run, run / "report").exists()  # the Markdown report still works alongside


@needs_chromium
def test_real_tiny_run_report(tmp_path):
    """The pipeline's own tiny run (python -m flows.full_pipeline --profile tiny). `.ci/run` makes that run
    first, so under CI a missing run is a failure; a developer checkout without one skips."""
    prof = load_profile("tiny")
    if not (prof.run_dir / "gai" / "table4.parquet").exists():
        if os.environ.get("CI"):
            pytest.fail(f"no tiny run under {prof.run_dir} (.ci/run runs scripts/pipeline.sh tiny before the tests)")
        pytest.skip("no tiny run in storage/ (run the full pipeline first)")
    rep = write_html_report(prof.run_dir, tmp_path / "r", lookup=build_object_set(prof.objects).get)
    seen = check_in_browser(rep.page, screenshot=tmp_path / "shot.png", max_height=2000)
    assert seen.broken_images == [] and seen.empty_tables == 0 and seen.console_errors == []
    assert {"Training curves", "Stage 0 yield per type"} <= set(seen.sections)
    assert (tmp_path / "shot.png").read_bytes()[:4] == b"\x89PNG"


def test_table4_leads_in_the_papers_form_with_best_and_worst_objects(small_run, tmp_path):
    """Table 4 used to print raw columns (gsr, gsr_lo, gsr_hi, ...) under a caption that said GSR is in
    [0, 1] next to values like 100: now GSR % [lo, hi] etc., one unit per column, first on the page,
    with rendered grasps of the best and the worst held-out object."""
    import re

    import pyarrow.parquet as pq

    run, objects = small_run
    rep = write_html_report(run, tmp_path / "r", lookup=objects.get, title="small")
    head = rep.tables["table4"]
    assert list(head[0]) == ["Method", "GSR↑ %", "OSR↑ %", "CDC↓ mm", "PD↓ mm", "SPD↓ mm", "D↓ %", "grasps", "objects"]
    summary = {r["method"]: r for r in pq.read_table(run / "gai" / "table4.parquet").to_pylist()}
    for row in head:
        r = summary[row["Method"]]
        assert row["GSR↑ %"] == f"{r['gsr']:.1f} [{r['gsr_lo']:.1f}, {r['gsr_hi']:.1f}]"
        assert re.fullmatch(r"\d+\.\d \[\d+\.\d, \d+\.\d\]", row["CDC↓ mm"])
    assert all(k == "Method" or k.endswith(" %") for k in rep.tables["table4_per_type"][0])
    page = rep.page.read_text()
    assert "gsr_lo" not in page and "[0, 1]" not in page
    assert rep.sections[0].startswith("Table 4")
    ext = {r["which"]: r for r in rep.tables["table4_extremes"]}
    assert set(ext) == {"best", "worst"} and ext["best"]["gsr"] >= ext["worst"]["gsr"]
    assert {ext["best"]["object"], ext["worst"]["object"]} == set(objects.object_ids)
    pics = sorted(p.name for p in (tmp_path / "r" / "table4").iterdir())
    assert pics and all(p.startswith(("best_", "worst_")) for p in pics)
    assert all((tmp_path / "r" / "table4" / p).read_bytes()[:4] == b"\x89PNG" for p in pics)


def test_table4_rows_name_each_row_by_its_label_and_keep_labels_out_of_the_type_columns():
    """The ablation's `label` column (a row named for its setting) is a name, not a grasp type: the
    HTML writer crashed on it (`isfinite` of a string) in the first pipeline run that had it."""
    from ragrasp.reports.html_report import table4_rows

    row = {"method": "samples_gai", "label": "GAI (3 retrieved + jittered fill, σ 0.25)", "gsr": 42.5, "gsr_lo": 34.6,
           "gsr_hi": 50.0, "n_grasps": 10, "n_objects": 2, "avg_success": 40.0, "1": 50.0}  # fmt: skip
    head, per_type = table4_rows([row])
    assert head[0]["Method"] == per_type[0]["Method"] == row["label"]
    assert head[0]["GSR↑ %"] == "42.5 [34.6, 50.0]"
    assert set(per_type[0]) == {"Method", "Avg. success %", "1 %"}


@needs_chromium
def test_report_3d_viewer_shows_hand_and_object_side_by_side_offline(small_run, tmp_path):
    """The report's 3D viewer: Base and GAI panels on the best and the worst held-out scene, the page
    loads from disk with no console error and no request outside its folder, a screenshot of a panel
    shows the hand (pixels change when it is hidden) and the object, ▶ shows the next grasp."""
    from ragrasp.reports.html_check import browser_page
    from tests.viewer_pixels import assert_shows_hand_and_object, canvas_shot, changed

    run, objects = small_run
    rep = write_html_report(run, tmp_path / "r", lookup=objects.get, title="small")
    assert "3D grasp viewer" in rep.sections
    assert {p.name for p in rep.scripts} >= {"three.min.js", "OrbitControls.js", "viewer.js", "scenes.js"}
    rows = rep.tables["viewer"]
    assert {r["row"] for r in rows} == {"Base", "GAI (Base+Comp+Data+Ret)"} and {r["object"] for r in rows} == {"best", "worst"}
    assert all(r["verdict"] and r["type"] for r in rows)
    with browser_page(rep.page) as page:
        page.wait_for("window.ragraspViewerReady === true")
        assert page.evaluate("RagraspViewer.panels.length") == 4  # 2 scenes x (Base, GAI)
        assert page.console_errors() == []
        assert all(u.startswith(rep.page.parent.as_uri()) for u in page.requests())  # offline: nothing fetched
        assert_shows_hand_and_object(page, 0)
        assert_shows_hand_and_object(page, 1)
        first = canvas_shot(page, 1)
        caption = page.evaluate("RagraspViewer.panels[1].caption.textContent")
        page.evaluate("RagraspViewer.panels[1].next.click()")
        assert changed(first, canvas_shot(page, 1)).mean() > 0.005  # another grasp is drawn
        assert "verdict" in caption and "type" in caption
        assert page.console_errors() == []


def test_report_without_three_js_says_why_it_has_no_viewer(small_run, tmp_path, monkeypatch):
    """three.js not installed (scripts/setup.sh not run): the report is still written, and its viewer
    section names the missing folder and the command that installs it."""
    monkeypatch.setenv("RAGRASP_NODE_MODULES", str(tmp_path / "nowhere"))
    run, objects = small_run
    rep = write_html_report(run, tmp_path / "r", lookup=objects.get, title="small")
    page = rep.page.read_text()
    assert "3D grasp viewer" in rep.sections and "Not shown:" in page and "scripts/setup.sh" in page
    assert rep.scripts == [] and not (tmp_path / "r" / "viewer").exists() and "three.min.js" not in page
