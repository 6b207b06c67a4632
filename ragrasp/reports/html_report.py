"""The static HTML run report: ``storage/reports/<run>/index.html`` with its images alongside.

Built only from a run directory's artifacts (the same ones `run_report` turns into Markdown), so it
can be regenerated at any time and opened from disk: no server, no network. Sections
appear when their artifacts exist: objects (thumbnails), Stage 0 yield per type, training curves,
Table 4 first (the paper's form: GSR % [lo, hi], one unit per column; rendered grasps of the best and
worst held-out objects) + Fig. 5 (GAI), a 3D viewer of grasps on the best and the worst held-out
object, side by side per Table 4 row (`_viewer`: three.js copied into ``viewer/``, the only scripts of the
page, run from disk), Table 3 (per type), Table 2 + Fig. 6 (DAS), a gallery of rendered grasps per
type (successes and typical failures with the force direction they failed under), wall time. The
function also returns the tables as plain rows, so the pipeline can publish the same content as
Prefect artifacts (`tasks.reports`).
"""

from __future__ import annotations

import html
import math
import os
import shutil
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from ragrasp.atomic import atomic_path, write_text
from ragrasp.dataset.schema import type_name
from ragrasp.reports.timings import read_timings

__all__ = ["HEADLINE", "HtmlReport", "report_dir", "table4_rows", "write_html_report"]

STYLE = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:13px}th,td{border:1px solid #ccc;padding:3px 7px;text-align:right}
th{background:#f0f0f0}td:first-child,th:first-child{text-align:left}figure{display:inline-block;margin:4px;text-align:center;font-size:12px}
.ok{color:#161}.fail{color:#a11}img{border:1px solid #ddd}h2{border-bottom:1px solid #ddd;margin-top:2em}"""


@dataclass
class HtmlReport:
    """What was written: the page, its images, and every table as rows (for Prefect artifacts)."""

    page: Path
    images: list[Path] = field(default_factory=list)
    scripts: list[Path] = field(default_factory=list)  # the 3D viewer's JavaScript and scene data
    tables: dict[str, list[dict]] = field(default_factory=dict)
    sections: list[str] = field(default_factory=list)


def report_dir(run_dir: str | os.PathLike) -> Path:
    """``storage/reports/<run>`` for ``storage/runs/<run>``."""
    run_dir = Path(run_dir)
    return run_dir.parent.parent / "reports" / run_dir.name


def _fmt(v) -> str:
    if isinstance(v, float):
        return "–" if math.isnan(v) else f"{v:.3g}" if abs(v) < 1000 else f"{v:.0f}"
    return html.escape(str(v))


def _table(rows: list[dict], columns: list[str] | None = None) -> str:
    if not rows:
        return "<p><em>no rows</em></p>"
    cols = columns or list(rows[0])
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(r.get(c, ''))}</td>" for c in cols) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _img(src: str, alt: str, width: int | None = None) -> str:
    w = f' width="{width}"' if width else ""
    return f'<img src="{html.escape(src)}" alt="{html.escape(alt)}"{w}>'


class _Builder:
    def __init__(self, run_dir: Path, out_dir: Path):
        self.run_dir, self.out_dir = run_dir, out_dir
        self.parts: list[str] = []
        self.head_scripts = ""  # the 3D viewer's <script> tags, when the page has one
        self.report = HtmlReport(out_dir / "index.html")

    def copy(self, src: Path, name: str) -> str:
        dst = self.out_dir / name
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
        self.report.images.append(dst)
        return name

    def section(self, title: str, body: str) -> None:
        self.report.sections.append(title)
        self.parts.append(f"<h2>{html.escape(title)}</h2>\n{body}")

    def table(self, key: str, rows: list[dict], columns: list[str] | None = None) -> str:
        self.report.tables[key] = rows
        return _table(rows, columns)


def _objects(b: _Builder, lookup) -> None:
    path = b.run_dir / "objects_manifest.parquet"
    if not path.exists():
        return
    rows = pq.read_table(path).to_pylist()
    good = [r for r in rows if r["status"].startswith("ok")]
    first = {}
    for r in good:
        first.setdefault(r["object_id"], r)
    figs = []
    if lookup is not None:
        from ragrasp.reports.html_figures import object_thumbnail

        (b.out_dir / "objects").mkdir(exist_ok=True)
        for oid, r in first.items():
            name = f"objects/{oid}.png"
            object_thumbnail(lookup(oid, r["scale"]), b.out_dir / name)
            b.report.images.append(b.out_dir / name)
            figs.append(f"<figure>{_img(name, oid, 120)}<figcaption>{html.escape(oid)}<br>{r['kind']}</figcaption></figure>")
    summary = [{"object": oid, "kind": r["kind"], "source": r["source"],
                "scales": ", ".join(f"{x['scale']:g}" for x in good if x["object_id"] == oid),
                "parts": r["n_parts"], "status": r["status"]} for oid, r in first.items()]  # fmt: skip
    bad = [r for r in rows if not r["status"].startswith("ok")]
    body = "".join(figs) + b.table("objects", summary)
    if bad:
        body += f"<p>{len(bad)} bad rows skipped:</p>" + b.table("bad_objects", [{"object": r["object_id"], "reason": r["reason"]} for r in bad])
    b.section(f"Objects ({len(first)} objects, {len(good)} scenes)", body)


def _stage0(b: _Builder) -> None:
    path = b.run_dir / "dataset" / "manifest.parquet"
    if not path.exists():
        return
    t = pq.read_table(path)
    per = t.group_by(["type_id", "type_name"]).aggregate([("n_valid", "sum"), ("n_evaluated", "sum"),
                                                          ("n_success", "sum"), ("n_rejected", "sum")]).sort_by("type_id")  # fmt: skip
    rows = [{"type": f"{r['type_id']} {r['type_name']}", "validated grasps": r["n_valid_sum"],
             "evaluated": r["n_evaluated_sum"], "successes": r["n_success_sum"], "rejected attempts": r["n_rejected_sum"],
             "success %": 100 * r["n_success_sum"] / r["n_evaluated_sum"] if r["n_evaluated_sum"] else float("nan")}
            for r in per.to_pylist()]  # fmt: skip
    b.section("Stage 0 yield per type", b.table("stage0_yield", rows))


def _curves(b: _Builder) -> None:
    figs = []
    for png in sorted(b.run_dir.rglob("losses.png")):
        rel = png.parent.relative_to(b.run_dir)
        name = "curves_" + "_".join(rel.parts) + ".png"
        figs.append(f"<figure>{_img(b.copy(png, name), f'training curve {rel}', 420)}<figcaption>{html.escape(str(rel))}</figcaption></figure>")
    if figs:
        b.section("Training curves", "".join(figs))


def _parquet_section(b: _Builder, key: str, title: str, table: Path, fig: Path | None = None, note: str = "") -> None:
    if not table.exists() and not (fig and fig.exists()):
        return
    body = f"<p>{note}</p>" if note else ""
    if table.exists():
        body += b.table(key, pq.read_table(table).to_pylist())
    if fig is not None and fig.exists():
        body += _img(b.copy(fig, fig.name), title, 640)
    b.section(title, body)


def _stage1(b: _Builder) -> None:
    path = b.run_dir / "gai" / "stage1_ledger.parquet"
    if not path.exists():
        return
    per = pq.read_table(path).group_by("type_id").aggregate([("n_evaluated", "sum"), ("n_success", "sum")]).sort_by("type_id")
    rows = [{"type": f"{r['type_id']} {type_name(r['type_id'])}", "evaluated": r["n_evaluated_sum"],
             "successes (D^succ)": r["n_success_sum"],
             "success %": 100 * r["n_success_sum"] / max(r["n_evaluated_sum"], 1)} for r in per.to_pylist()]  # fmt: skip
    b.section("Stage I yield per type (D^succ)", b.table("stage1_yield", rows))


#: Table 4's pooled metrics as the paper prints them: (column, header with its one unit).
HEADLINE = (("gsr", "GSR↑ %"), ("osr", "OSR↑ %"), ("cdc_mm", "CDC↓ mm"), ("pd_mm", "PD↓ mm"), ("spd_mm", "SPD↓ mm"),
            ("d", "D↓ %"))  # fmt: skip
_NOT_TYPES = {"method", "label", "n_grasps", "n_objects", "avg_success"}


def _interval(x, lo=None, hi=None) -> str:
    """'42.5 [36.1, 48.9]' (one decimal; the interval left out when there is none)."""
    if x is None or not math.isfinite(x):
        return "–"
    if lo is None or hi is None or not (math.isfinite(lo) and math.isfinite(hi)):
        return f"{x:.1f}"
    return f"{x:.1f} [{lo:.1f}, {hi:.1f}]"


def table4_rows(summary: list[dict]) -> tuple[list[dict], list[dict]]:
    """(headline rows: Method | GSR↑ % [lo, hi] | ... | grasps | objects, per-type rows: Method | Avg. success %
    | one GSR % column per type) from ``table4.parquet``'s rows; cells are strings, one unit per column."""
    head, per_type = [], []
    for r in summary:
        name = r.get("label") or r["method"]  # the row named for what it is (gai.ablation.row_labels)
        row = {"Method": name}
        row.update({h: _interval(r.get(c), r.get(f"{c}_lo"), r.get(f"{c}_hi")) for c, h in HEADLINE})
        row.update({"grasps": r.get("n_grasps"), "objects": r.get("n_objects")})
        head.append(row)
        types = [c for c in r if c not in _NOT_TYPES and not any(c == p or c.startswith(p + "_") for p, _ in HEADLINE)]
        per_type.append({"Method": name, "Avg. success %": _interval(r.get("avg_success")),
                         **{f"{c} %": _interval(r[c]) for c in types}})  # fmt: skip
    return head, per_type


def _best_and_worst(run_dir: Path, per_object: int = 3) -> tuple[list, dict[str, dict]]:
    """Gallery items for the held-out objects with the highest and the lowest GSR under GAI (or the next
    Table 4 row that has a results file): the best object's successes first, the worst one's failures first."""
    from ragrasp.reports.html_figures import GalleryItem

    methods = ("Base+Comp+Data+Ret", "Base+Comp+Ret", "Base+Comp", "Base")  # `ragrasp.gai.ablation.ROWS`, GAI first
    found = [(m, run_dir / "gai" / f"results_{m.replace('+', '_').lower()}.parquet") for m in methods]
    method, path = next(((m, p) for m, p in found if p.exists()), (None, None))
    if path is None:
        return [], {}
    cols = ["scene_id", "object_id", "scale", "success", "fail_stage", "grasp", "type_id"]
    rows = pq.read_table(path, columns=cols).to_pylist()
    by_obj: dict[str, list[dict]] = {}
    for r in rows:
        by_obj.setdefault(r["object_id"], []).append(r)
    if not by_obj:
        return [], {}
    gsr = {o: 100.0 * sum(bool(r["success"]) for r in rs) / len(rs) for o, rs in by_obj.items()}
    order = sorted(gsr, key=lambda o: (-gsr[o], o))
    picks = {"best": order[0], "worst": order[-1]} if len(order) > 1 else {"only": order[0]}
    items, info = [], {}
    for label, obj in picks.items():
        rs = sorted(by_obj[obj], key=lambda r: bool(r["success"]) if label == "worst" else not r["success"])
        info[label] = {"object": obj, "gsr": gsr[obj], "grasps": len(rs), "method": method}
        for k, r in enumerate(rs[:per_object]):
            items.append(GalleryItem(r["scene_id"], r["object_id"], float(r["scale"]), np.asarray(r["grasp"]),
                                     int(r["type_id"]), bool(r["success"]), r["fail_stage"] or "", label,
                                     f"table4/{label}_{k}.png"))  # fmt: skip (source: which pick it belongs to)
    return items, info


def _table4(b: _Builder, lookup) -> None:
    gai = b.run_dir / "gai"
    table, fig = gai / "table4.parquet", gai / "fig5" / "fig5.png"
    if not table.exists() and not fig.exists():
        return
    body = ""
    if table.exists():
        head, per_type = table4_rows(pq.read_table(table).to_pylist())
        body += ("<p>Pooled over grasp types, with 95 % bootstrap intervals over held-out objects: rates in %, "
                 "distances in mm, D = diversity in %.</p>" + b.table("table4", head))  # fmt: skip
        paired = gai / "table4_paired.parquet"
        # GAI − Base first, then (flywheel runs) GAI₁ − GAI and Base₁ − Base
        for p in pq.read_table(paired).to_pylist() if paired.exists() else []:
            body += (f"<p>Paired per-object GSR difference {html.escape(str(p['label']))}: <b>{p['mean']:+.1f} points</b> "
                     f"(95 % interval [{p['lo']:+.1f}, {p['hi']:+.1f}], {p['n_objects']} object{'s' if p['n_objects'] != 1 else ''}).</p>")  # fmt: skip
        body += "<p>Grasp success rate per type (%).</p>" + b.table("table4_per_type", per_type)
    if lookup is not None:
        from ragrasp.reports.html_figures import render_gallery

        items, info = _best_and_worst(b.run_dir)
        if items:
            (b.out_dir / "table4").mkdir(exist_ok=True)
            done = render_gallery(items, lookup, b.out_dir)
            for label, meta in info.items():
                figs = []
                for it in (i for i in done if i.source == label):
                    figs.append(_figure(b, it, f"{label} object grasp", f"{it.scene_id}, type {it.type_id}")[0])
                which = "The only held-out object" if label == "only" else f"{label.capitalize()} held-out object"
                body += (f"<h3>{which}: {html.escape(meta['object'])} "
                         f"(GSR {meta['gsr']:.1f} % of {meta['grasps']} grasps, {html.escape(meta['method'])})</h3>"
                         + "".join(figs))  # fmt: skip
            b.report.tables["table4_extremes"] = [{"which": k, **v} for k, v in info.items()]
    if fig.exists():
        body += "<p>Fig. 5: +Comp with and without GAI over training iterations.</p>" + _img(b.copy(fig, fig.name), "Fig. 5", 640)
    b.section("Table 4: GAI ablation (held-out objects)", body)


#: Table 4 rows the 3D viewer puts side by side: the first baseline that has results, then GAI.
_VIEW_BASELINES = ("Base", "Base+Comp", "Base+Comp+Ret")
_VIEW_GAI = "Base+Comp+Data+Ret"


def _results_file(run_dir: Path, method: str) -> Path:
    return run_dir / "gai" / f"results_{method.replace('+', '_').lower()}.parquet"


def _view_info(r: dict) -> dict[str, str]:
    """The caption rows of one evaluated grasp: type, verdict, the Table 4 distances in mm, contacts."""
    info = {"type": f"{int(r['type_id'])} {type_name(int(r['type_id']))}",
            "verdict": "success" if r["success"] else _describe(r["fail_stage"] or "")}  # fmt: skip
    for key, label in (("pd", "PD mm"), ("spd", "SPD mm"), ("cdc", "CDC mm")):
        if r.get(key) is not None and math.isfinite(r[key]):
            info[label] = f"{1000 * r[key]:.1f}"
    if r.get("contact_num") is not None:
        info["contacts"] = str(r["contact_num"])
    return info


def _viewer(b: _Builder, lookup, per_panel: int = 4) -> None:
    """Interactive 3D scenes of grasps on the best and the worst held-out scene under GAI, the baseline's
    grasps on the same scene beside them (successes first, then failures)."""
    if lookup is None:
        return
    gai_path = _results_file(b.run_dir, _VIEW_GAI)
    base = next((m for m in _VIEW_BASELINES if _results_file(b.run_dir, m).exists()), None)
    if not gai_path.exists():
        return
    from ragrasp.viewer.assets import ViewerAssetsMissing, ViewScene, copy_assets, payload, script_tags, write_scenes_js
    from ragrasp.sim.grasp_mesh import GraspMeshes

    cols = ["scene_id", "object_id", "scale", "success", "fail_stage", "grasp", "type_id", "pd", "spd", "cdc", "contact_num"]
    methods = [m for m in (base, _VIEW_GAI) if m is not None]
    rows = {}
    for m in methods:
        path = _results_file(b.run_dir, m)
        have = pq.read_schema(path).names
        rows[m] = pq.read_table(path, columns=[c for c in cols if c in have]).to_pylist()
    by_scene: dict[str, list[dict]] = {}
    for r in rows[_VIEW_GAI]:
        by_scene.setdefault(r["scene_id"], []).append(r)
    if not by_scene:
        return
    gsr = {sid: 100.0 * sum(bool(r["success"]) for r in rs) / len(rs) for sid, rs in by_scene.items()}
    order = sorted(gsr, key=lambda sid: (-gsr[sid], sid))
    picks = [("Best", order[0])] + ([("Worst", order[-1])] if len(order) > 1 else [])
    groups, table = [], []
    for label, sid in picks:
        first = by_scene[sid][0]
        meshes = GraspMeshes(lookup(first["object_id"], float(first["scale"])))
        panels = []
        for m in methods:
            rs = sorted((r for r in rows[m] if r["scene_id"] == sid), key=lambda r: not r["success"])[:per_panel]
            scenes = [ViewScene(f"{sid} #{k}", _view_info(r), meshes.parts(np.asarray(r["grasp"]))) for k, r in enumerate(rs)]
            name = "GAI (Base+Comp+Data+Ret)" if m == _VIEW_GAI else m
            panels.append((name, scenes))
            table += [{"object": label.lower(), "scene": sid, "row": name, **s.info} for s in scenes]
        groups.append((f"{label} held-out scene under GAI: {sid} (GSR {gsr[sid]:.1f} %)", panels))
    folder = b.out_dir / "viewer"
    try:
        b.report.scripts += copy_assets(folder)
    except ViewerAssetsMissing as exc:  # the page says why it has no viewer; the rest of the report stands
        b.section("3D grasp viewer", f'<p class="fail">Not shown: {html.escape(str(exc))}</p>')
        return
    b.report.scripts.append(write_scenes_js(payload(groups), folder / "scenes.js"))
    b.report.tables["viewer"] = table
    b.head_scripts = script_tags("viewer/") + '<script src="viewer/scenes.js"></script>'
    b.section("3D grasp viewer", "<p>Drag to turn, scroll to zoom, ◀ ▶ for the next grasp; hand at the evaluated "
              "grasp pose, object frame. Side by side: the baseline and GAI on the same scene.</p>"
              '<div id="grasp-viewer"></div><script>ragraspViewerMount(document.getElementById("grasp-viewer"), '
              "window.RAGRASP_SCENES);</script>")  # fmt: skip


def _gallery_items(run_dir: Path, per_type: int = 2):
    """Per type: up to ``per_type`` successes (model results first, then Stage 0's validated grasps)
    and ``per_type`` failures of the type's most common failing stage, from the evaluated results."""
    from ragrasp.reports.html_figures import GalleryItem

    sources = [(p, p.stem.removeprefix("results_")) for p in sorted((run_dir / "gai").glob("results_*.parquet"))]
    rows = []
    for path, src in sources:
        t = pq.read_table(path, columns=["scene_id", "object_id", "scale", "success", "fail_stage", "grasp", "type_id"])
        rows += [dict(r, source=src) for r in t.to_pylist()]
    by_type: dict[int, list[dict]] = {}
    for r in rows:
        by_type.setdefault(int(r["type_id"]), []).append(r)
    stage0 = _stage0_successes(run_dir / "dataset")
    items = []
    for t in sorted(set(by_type) | set(stage0)):
        rs = by_type.get(t, [])
        succ = [r for r in rs if r["success"]][:per_type]
        succ += stage0.get(t, [])[: per_type - len(succ)]
        fails = [r for r in rs if not r["success"]]
        if fails:
            common = Counter(r["fail_stage"] for r in fails).most_common(1)[0][0]
            fails = [r for r in fails if r["fail_stage"] == common][:per_type]
        for k, r in enumerate(succ + fails):
            items.append(GalleryItem(r["scene_id"], r["object_id"], float(r["scale"]), np.asarray(r["grasp"]), t,
                                     bool(r["success"]), r["fail_stage"], r["source"],
                                     f"gallery/type{t:02d}_{k}.png"))  # fmt: skip
    return items


def _stage0_successes(root: Path, limit: int = 2) -> dict[int, list[dict]]:
    from ragrasp.dataset.store import list_shards, read_shard

    out: dict[int, list[dict]] = {}
    if not (root / "shards").is_dir():
        return out
    for sid in list_shards(root):
        s = read_shard(root, sid)
        ok = s.evaluated & s.success
        for i in np.flatnonzero(ok):
            t = int(s.type_id[i])
            if len(out.setdefault(t, [])) < limit:
                out[t].append({"scene_id": sid, "object_id": s.object_id, "scale": s.scale, "success": True,
                               "fail_stage": "", "grasp": s.grasp[i], "source": "stage 0"})  # fmt: skip
    return out


def _figure(b, it, alt: str, where: str) -> tuple[str, str]:
    """(``<figure>`` of one rendered gallery grasp captioned with its verdict and ``where``, the verdict);
    the image is registered with the report so the browser check covers it."""
    b.report.images.append(b.out_dir / it.file)
    cls, cap = ("ok", "success") if it.success else ("fail", _describe(it.fail_stage))
    return (f'<figure>{_img(it.file, f"{alt}: {cap}", 200)}<figcaption class="{cls}">{html.escape(cap)}'
            f"<br>{html.escape(where)}</figcaption></figure>", cap)  # fmt: skip


def _describe(stage: str) -> str:
    if stage.startswith("force:"):
        return f"fails under force {stage.split(':', 1)[1]}"
    return f"fails: {stage}" if stage else "success"


def _gallery(b: _Builder, lookup) -> None:
    if lookup is None:
        return
    from ragrasp.reports.html_figures import render_gallery

    items = _gallery_items(b.run_dir)
    if not items:
        return
    (b.out_dir / "gallery").mkdir(exist_ok=True)
    done = render_gallery(items, lookup, b.out_dir)
    body, rows = [], []
    for t in sorted({i.type_id for i in done}):
        figs = []
        for it in (i for i in done if i.type_id == t):
            fig, cap = _figure(b, it, f"type {t}", f"{it.scene_id} ({it.source})")
            figs.append(fig)
            rows.append({"type": f"{t} {type_name(t)}", "scene": it.scene_id, "source": it.source,
                         "verdict": cap, "image": it.file})  # fmt: skip
        body.append(f"<h3>{t} {html.escape(type_name(t))}</h3>" + "".join(figs))
    b.report.tables["gallery"] = rows
    b.section("Grasp gallery per type", "<p>Grasp poses; successes, then the type's most common failure "
              "(the force direction of the six-force test it failed under).</p>" + "".join(body))  # fmt: skip


def _timings(b: _Builder) -> None:
    runs = read_timings(b.run_dir)
    if runs:
        rows = [{"started (UTC)": r["started"], "commit": r["commit"], "complete": r.get("complete", True),
                 **{k: round(v / 60, 2) for k, v in r["stages_s"].items()}, "total min": round(r["total_s"] / 60, 2)}
                for r in runs]  # fmt: skip
        cols = list(dict.fromkeys(k for r in rows for k in r))
        b.section("Wall time per stage (minutes)", b.table("timings", rows, cols))


def write_html_report(run_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None, title: str | None = None,
                      lookup: Callable | None = None) -> HtmlReport:  # fmt: skip
    """Write ``index.html`` and its images into ``out_dir`` (default `report_dir`). ``lookup``:
    (object_id, scale) -> ObjectAsset for thumbnails and the gallery (omitted without one)."""
    run_dir = Path(run_dir)
    out_dir = Path(out_dir) if out_dir is not None else report_dir(run_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    b = _Builder(run_dir, out_dir)
    models = run_dir / "models"
    _table4(b, lookup)  # the headline result leads
    _viewer(b, lookup)
    _objects(b, lookup)
    _stage0(b)
    _curves(b)
    _parquet_section(b, "table3", "Table 3: per-type success, type-unconditioned", models / "table3.parquet",
                     note="Grasp success rate per type and its mean over types, in %.")  # fmt: skip
    _stage1(b)
    t2 = next(iter(sorted(run_dir.rglob("table2.parquet"))), None)
    f6 = next(iter(sorted(run_dir.rglob("fig6.png"))), None)
    if t2 is not None or f6 is not None:
        _parquet_section(b, "table2", "Table 2 + Fig. 6: DAS type selection", t2 or run_dir / "-", f6)
    _gallery(b, lookup)
    _timings(b)
    head = f"<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title or run_dir.name)}</title>"
    from ragrasp.viewer.assets import STYLE as VIEWER_STYLE

    page = (f"{head}<style>{STYLE}\n{VIEWER_STYLE}</style>{b.head_scripts}</head><body><h1>{html.escape(title or 'Run report: ' + run_dir.name)}</h1>"
            f"<p>Built from <code>{html.escape(str(run_dir))}</code> by <code>ragrasp.reports.html_report</code>.</p>"
            + "\n".join(b.parts) + "</body></html>\n")  # fmt: skip
    write_text(page, b.report.page)
    return b.report
