"""The benchmark figures of docs/performance.md, rendered from ``docs/results/benchmarks.jsonl``.

Why: benchmark figures typed into prose drift and lose the conditions they were measured under. The
renderers here turn the records (`ragrasp.docs_render.benchmark_records`) into the page's tables and
sentences, and say "met" / "not met" by comparing the figures with the recorded targets, so no
verdict is typed. A figure is shown with the digits it was recorded with.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Callable
from decimal import Decimal

from ragrasp.docs_render.benchmark_records import OPS, Figure, parse_target

__all__ = ["RENDERERS"]

_MONTHS = "Jan Feb Mar Apr May Jun Jul Aug Sep Oct Nov Dec".split()


# ---------------------------------------------------------------- formatting


def num(v) -> str:
    """A figure as recorded: thousands separators on integers, exponents in lower case, ranges a–b."""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return f"{v:,}" if abs(v) >= 1000 else str(v)
    if isinstance(v, Figure):
        return v.text
    if isinstance(v, Decimal):
        return str(v).replace("E", "e")
    if isinstance(v, list) and len(v) == 2:
        return f"{num(v[0])}–{num(v[1])}"
    return str(v)


def pct(v) -> str:
    """A recorded fraction as a percentage (0.968 -> 96.8, 1.0 -> 100)."""
    if isinstance(v, list):
        return "–".join(pct(x) for x in v)
    s = f"{Decimal(v) * 100:f}"
    return s.rstrip("0").rstrip(".") if "." in s else s


def when(rec: dict, commit: bool = True) -> str:
    """'Dec 16 20:32, commit 4e78ae1' / 'Dec 13, recorded in 2d85bec' (the commit that wrote it down)."""
    d = dt.date.fromisoformat(rec["date"])
    text = f"{_MONTHS[d.month - 1]} {d.day}" + (f" {rec['time']}" if rec.get("time") else "")
    return text + (f", {where(rec)}" if commit and where(rec) else "")


def where(rec: dict) -> str:
    """The commit a measurement ran at, else the commit that recorded it."""
    if rec.get("commit"):
        return f"commit `{rec['commit']}`" + (" (uncommitted changes)" if rec.get("dirty") else "")
    return f"recorded in `{rec['recorded_in']}`" if rec.get("recorded_in") else ""


def verdicts(rec: dict, labels: dict[str, str] | None = None) -> str:
    """'target ≥ 1.7: met' for every recorded target; a target whose figure is absent: 'not recorded'."""
    out = []
    for key, target in rec.get("targets", {}).items():
        op, value = parse_target(target, key)
        name = (labels or {}).get(key, f"`{key}`")
        shown = op.replace(">=", "≥").replace("<=", "≤")
        fig = rec["figures"].get(key)
        if fig is None:
            out.append(f"{name} {shown} {num(value)}: not recorded")
        else:
            ok = OPS[op](Decimal(str(fig)), value)
            out.append(f"{name} {shown} {num(value)}: {num(fig)}, **{'met' if ok else 'not met'}**")
    return "; ".join(out)


def _of(records: list[dict], bench: str) -> list[dict]:
    return [r for r in records if r["id"] == bench]


def _figures(rec: dict, spec: tuple[tuple[str, str], ...]) -> str:
    """The figures a spec names, in its order, each in its template (absent figures are left out)."""
    f = rec["figures"]
    return ", ".join(t.format(num(f[k])) for k, t in spec if k in f)


def _bullets(records: list[dict], spec: tuple[tuple[str, str], ...], labels: dict[str, str] | None = None,
             command: bool = True) -> str:  # fmt: skip
    lines = []
    for r in records:
        if not any(k in r["figures"] for k, _ in spec):
            lines.append(generic(r))
            continue
        head = f"{when(r)}, {r['conditions']}" + (f", `{r['command']}`" if command else "")
        tail = verdicts(r, labels)
        lines.append(f"- {head}: {_figures(r, spec)}" + (f" (target {tail})" if tail else "") + ".")
    return "\n".join(lines)


def _scalar(v) -> bool:
    return isinstance(v, (bool, int, Decimal)) or (isinstance(v, list) and len(v) == 2
                                                   and all(isinstance(x, (int, Decimal)) for x in v))  # fmt: skip


def generic(rec: dict) -> str:
    """A record the section's sentence cannot show (a newer benchmark's figures): every number it printed."""
    figs = ", ".join(f"`{k}` {num(v)}" for k, v in rec["figures"].items() if _scalar(v))
    tail = verdicts(rec)
    return f"- {when(rec)}, {rec['conditions']}, `{rec['command']}`: {figs}" + (f" (target {tail})" if tail else "") + "."


def _each(records: list[dict], bench: str, sentence: Callable[[dict], str]) -> list[str]:
    """``sentence(r)`` per record of ``bench``; where a figure it names is absent, the generic line."""
    out = []
    for r in _of(records, bench):
        try:
            out.append(sentence(r))
        except KeyError:
            out.append(generic(r))
    return out


# ---------------------------------------------------------------- one renderer per block


EVAL_COLS = (("ceiling_steps_per_s", "ceiling steps/s"), ("tests_per_s_1w", "tests/s 1w"),
             ("tests_per_s_2w", "tests/s 2w"), ("ceiling_fraction", "ceiling fraction"),
             ("speedup_2w", "2w speed-up"), ("speedup_vs_naive", "vs naive"),
             ("verdicts_identical", "verdicts identical"))  # fmt: skip


def evaluator(records: list[dict]) -> str:
    """One table row per evaluator run, then each target with the runs that met it."""
    runs = [r for r in _of(records, "evaluator") if any(k in r["figures"] for k, _ in EVAL_COLS)]
    others = [generic(r) for r in _of(records, "evaluator") if r not in runs]
    lines = ["| run (machine) | commit | " + " | ".join(c for _, c in EVAL_COLS) + " |", "|---" * (len(EVAL_COLS) + 2) + "|"]
    for r in runs:
        lines.append(f"| {when(r, commit=False)} ({r['conditions']}) | {where(r)} | "
                     + " | ".join(num(r["figures"].get(k, "–")) for k, _ in EVAL_COLS) + " |")  # fmt: skip
    labels = dict(EVAL_COLS)
    targets = []
    for key, target in (runs[-1].get("targets", {}) if runs else {}).items():
        op, value = parse_target(target, key)
        vals = [Decimal(str(r["figures"][key])) for r in runs if key in r["figures"]]
        shown = op.replace(">=", "≥").replace("<=", "≤")
        if vals:
            met = sum(OPS[op](v, value) for v in vals)
            targets.append(f"{labels.get(key, key)} {shown} {num(value)}: met in {met} of {len(vals)} runs "
                           f"({num(min(vals))}–{num(max(vals))})")  # fmt: skip
    steps = [r["figures"]["ceiling_steps_per_s"] for r in runs if "ceiling_steps_per_s" in r["figures"]]
    if targets:
        lines += ["", "Targets: " + "; ".join(targets) + "."]
    if steps:
        lines += ["", f"The grasped scene steps at {num(min(steps))}–{num(max(steps))} steps/s (noslip 2, elliptic cone)."]
    if others:
        lines += ["", *others]
    return "\n".join(lines)


STAGE1 = (("scenes", "{} scenes"), ("grasps", "{} grasps"), ("seconds_1", "1 worker {} s"), ("seconds_2", "2 workers {} s"),
          ("speedup", "**speed-up {}×**"), ("identical", "both passes identical: {}"),
          ("matches_run", "equal to the run's D^succ and ledger: {}"))  # fmt: skip


def stage1(records: list[dict]) -> str:
    return _bullets(_of(records, "stage1"), STAGE1, {"speedup": "speed-up"})


def gai_chain(records: list[dict]) -> str:
    def sentence(r: dict) -> str:
        f = r["figures"]
        text = f"- {when(r)}, {r['conditions']}: **{num(f['first_run_minutes'])} min for the whole pipeline**"
        if "minutes_without_stage2" in f:
            text += f", {num(f['minutes_without_stage2'])} min without Stage II"
        if "stage_minutes" in f:
            text += "; per stage (min): " + ", ".join(f"{k} {num(v)}" for k, v in f["stage_minutes"].items())
        tail = verdicts(r, {"first_run_minutes": "whole pipeline"})
        return text + (f" (target {tail})" if tail else "") + "."

    return "\n".join(_each(records, "gai_chain", sentence))


def sampler(records: list[dict]) -> str:
    def throughput(r: dict) -> str:
        f = r["figures"]
        return (f"- {when(r)}, `{r['command']}`, {r['conditions']}: **{num(f['grasps_per_s'])} candidate grasps/s** "
                     f"(demo-size flow, {num(f['flow_layers'])} layers, K = {num(f['K'])}, including encoding, likelihood "
                     f"ranking and heads; {num(f['spec_grasps_per_s'])}/s at the spec size of {num(f['spec_flow_layers'])} "
                     f"layers, K = {num(f['spec_K'])}); float64 inverse round trip ≤ {num(f['roundtrip_float64_rad'])} rad.")  # fmt: skip

    def roundtrip(r: dict) -> str:
        f = r["figures"]
        return (f"- {when(r)}, inverse solved until each angle's last Newton correction is "
                     f"≤ {num(f['inverse_tol_float64_rad'])} rad (float64) / {num(f['inverse_tol_float32_rad'])} rad "
                     f"(float32); {r['conditions']}: round trip {num(f['roundtrip_float64_rad'])} rad / "
                     f"{num(f['roundtrip_float64_m'])} m in float64, {num(f['roundtrip_float32_rad'])} rad / "
                     f"{num(f['roundtrip_float32_m'])} m in float32.")  # fmt: skip

    return "\n".join(_each(records, "sampler", throughput) + _each(records, "sampler_roundtrip", roundtrip))


def completion(records: list[dict]) -> str:
    def sentence(r: dict) -> str:
        f = r["figures"]
        return (f"- {when(r)}, `{r['command']}` ({r['conditions']}, ~{num(f['wall_minutes'])} min): held-out "
                     f"Chamfer distance {num(f['held_out_chamfer_mm'])} mm vs {num(f['baseline_partial_chamfer_mm'])} mm "
                     f"for the raw partial cloud; same-object retrieval rate ({num(f['n_queries'])} held-out views, gallery "
                     f"{num(f['gallery_size'])}, chance {num(f['retrieval_chance_rate'])}): "
                     f"{num(f['retrieval_same_object_rate_with_completion'])} with completion vs "
                     f"{num(f['retrieval_same_object_rate_without'])} without; "
                     f"{num(f['retrieval_rate_with_merged_partial_and_completion'])} when observed and completed points "
                     "are merged.")  # fmt: skip

    return "\n".join(_each(records, "completion", sentence))


def _type_name(tid: str) -> str:
    from ragrasp.dataset.schema import TYPE_NAMES  # lazily: only the synthesis blocks name types

    return f"{tid} {TYPE_NAMES[int(tid)].replace('_', ' ')}" if int(tid) in TYPE_NAMES else tid


SYNTH_LABELS = {"scenes_with_grasp_fraction": "scenes with a grasp", "types_with_100": "types with ≥ 100",
                "validated_per_s": "validated/s"}  # fmt: skip


def synthesis(records: list[dict]) -> str:
    def sentence(r: dict) -> str:
        f = r["figures"]
        per = sorted(f["per_type"].items(), key=lambda kv: -kv[1])
        wall = f"; {num(f['wall_minutes'])} min" if "wall_minutes" in f else (f"; {num(f['wall_s'])} s" if "wall_s" in f else "")
        return (f"- {when(r)}, `{r['command']}` ({r['conditions']}{wall}): "
                     f"**{num(f['validated'])} validated grasps**, {pct(f['scenes_with_grasp_fraction'])} % of scenes with "
                     f"at least one, {num(f['types_with_100'])} types with ≥ 100 validated grasps, "
                     f"{num(f['validated_per_s'])} validated grasps/s (targets: {verdicts(r, SYNTH_LABELS)}). Per type: "
                     + ", ".join(f"{_type_name(t)} {num(n)}" for t, n in per) + ".")  # fmt: skip

    return "\n".join(_each(records, "synthesis", sentence))


def synthesis_labels(records: list[dict]) -> str:
    runs = _of(records, "synthesis_labels")
    if not runs:
        return ""
    types = list(runs[0]["figures"]["per_type"])
    first, last = runs[0], runs[-1]
    lines = [f"`{last['command']}` ({last['conditions'].split('; ', 1)[-1]}), {when(first)} → {when(last)}: validated "
             f"grasps went from {num(first['figures']['validated'])} to {num(last['figures']['validated'])}, scenes with "
             f"a grasp from {pct(first['figures']['scenes_with_grasp_fraction'])} % to "
             f"{pct(last['figures']['scenes_with_grasp_fraction'])} %. Per type:", "",
             "| type | " + " | ".join(types) + " |", "|---" * (len(types) + 1) + "|"]  # fmt: skip
    for r in runs:
        lines.append(f"| {r.get('label', r['date'])} | " + " | ".join(num(r["figures"]["per_type"].get(t, "–")) for t in types) + " |")
    return "\n".join(lines)


def synthesis_diagnosis(records: list[dict]) -> str:
    """Where the label rules cost yield, and why some types rarely validate (figures of the diagnosis)."""
    lines = []
    after = [r for r in _of(records, "synthesis_labels") if "wrap_label_rejections_palm_unloaded" in r["figures"]]
    for r in after[-1:]:
        lines.append(f"Most of the loss happens at the new label stage. Wraps lose it because the palm carries no load at "
                     f"the squeezed state ({num(r['figures']['wrap_label_rejections_palm_unloaded'])} attempts).")  # fmt: skip
    for r in _of(records, "synthesis_diagnosis"):
        f = r["figures"]
        ap = f["aperture_radius_mm"]
        lines.append(f"Fit diagnosis ({when(r)}; {r['conditions']}): Precision Sphere, Tripod and Quadpod pass the "
                     f"distance, normal and skeleton filters, but their init QP errors are {num(f['init_qp_error'])} "
                     f"(tolerance {num(f['qp_tolerance'])}); their authored apertures (nominal radii up to "
                     + " / ".join(num(ap[k]) for k in ap) + f" mm) are smaller than most of these objects (radius "
                     f"~{num(f['object_radius_mm'])} mm). Tip Pinch's two variants ("
                     + " / ".join(num(v) for v in f["tip_pinch_variants_mm"]) + f" mm) sink {num(f['tip_pinch_sink_mm'])} mm "
                     f"into cylinders. Small Diameter has one {num(f['small_diameter_variant_mm'])} mm variant.")  # fmt: skip
    return "\n\n".join(lines)


GRASP = (("help_s", "`help_s` {}"), ("arg_error_s", "`arg_error_s` {}"), ("startup_s", "`startup_s` {}"),
         ("load_s", "`load_s` {}"), ("first_object_s", "`first_object_s` {}"), ("per_object_s", "`per_object_s` {}"),
         ("output_s", "`output_s` {}"), ("total_s", "**`total_s` {}**"),
         ("baseline_total_s", "the previous code's `total_s` in the same run {}"), ("total_ratio", "ratio {}"),
         ("serve_start_s", "`serve_start_s` {}"),
         ("serve_per_object_s", "**`serve_per_object_s` {}**"))  # fmt: skip


def grasp(records: list[dict]) -> str:
    lines = [_bullets(_of(records, "grasp"), GRASP, command=False)] if _of(records, "grasp") else []

    def importtime(r: dict) -> str:
        f = r["figures"]
        return (f"- Where {r['conditions']} spends its start-up (`{r['command']}`, {when(r)}): {num(f['cpu_s'])} s CPU; "
                     + ", ".join(f"{k} {num(v)} s" for k, v in f["import_s"].items()) + ".")  # fmt: skip

    def cli_help(r: dict) -> str:
        f = r["figures"]
        return (f"- `{r['command']}` ({when(r)}, {r['conditions']}): {num(f['wall_s'][0])} s wall "
                     f"({num(f['user_s'][0])} s user) → {num(f['wall_s'][1])} s wall ({num(f['user_s'][1])} s user).")  # fmt: skip

    return "\n".join(lines + _each(records, "grasp_importtime", importtime) + _each(records, "cli_help", cli_help))


def _funnel_rows(f: dict) -> tuple[list[str], dict[str, dict]]:
    """(stages, {row name: {attempts, validated, stage: [time %, rejected %]}}) from either form of a record:
    as typed from a page (percent pairs, an ``all`` row) or as ``ragrasp.bench.synthesis`` prints it
    (``funnel`` per type id with shares, ``stage_seconds_share`` / ``stage_rejection_share`` over all)."""
    if "stages" in f:
        return list(f["stages"]), dict(f["funnel"])
    stages = list(f["stage_seconds_share"])

    def pct1(x) -> str:
        return f"{100 * float(x):.1f}"

    rows = {_type_name(t): {"attempts": r["attempts"], "validated": r["validated"],
                            **{s: [pct1(r["stages"][s]["seconds_share"]), f"{100 * float(r['stages'][s]['rejected_share']):.0f}"]
                               for s in stages}}
            for t, r in f["funnel"].items()}  # fmt: skip
    rows["all"] = {"attempts": sum(r["attempts"] for r in f["funnel"].values()),
                   "validated": sum(r["validated"] for r in f["funnel"].values()),
                   **{s: [pct1(f["stage_seconds_share"][s]), f"{100 * float(f['stage_rejection_share'][s]):.0f}"]
                      for s in stages}}  # fmt: skip
    return stages, rows


def funnel(records: list[dict]) -> str:
    lines: list[str] = []
    for r in _of(records, "synthesis_funnel"):
        try:
            stages, rows = _funnel_rows(r["figures"])
        except KeyError:
            lines += [generic(r), ""]
            continue
        total = rows.get("all", {})
        lines += [f"`{r['command']}` ({when(r)}, {r['conditions']}): {num(total.get('validated', '–'))} validated of "
                  f"{num(total.get('attempts', '–'))} attempts. Each cell: share of wall time (%) spent in that stage / "
                  "share of that type's attempts rejected there (%).", "",
                  "| type | attempts | validated | " + " | ".join(stages) + " |", "|---" * (len(stages) + 3) + "|"]  # fmt: skip
        for name, row in rows.items():
            lines.append(f"| {name.replace('_', ' ')} | {num(row['attempts'])} | {num(row['validated'])} | "
                         + " | ".join(f"{num(row[s][0])} / {num(row[s][1])}" for s in stages) + " |")  # fmt: skip
        if total:
            slowest = max(stages, key=lambda s: Decimal(str(total[s][0])))
            harshest = max(stages, key=lambda s: Decimal(str(total[s][1])))
            lines += ["", f"Over all types the {slowest} stage takes the largest share of the time "
                      f"({num(total[slowest][0])} %) and rejects {num(total[slowest][1])} % of attempts; the {harshest} "
                      f"stage rejects the most ({num(total[harshest][1])} %)."]  # fmt: skip
        g = r["figures"]
        if "baseline_validated_per_s" in g:  # the benchmark's own paired pass (bench.synthesis output)
            rev = f" (commit `{g['baseline_commit']}`)" if g.get("baseline_commit") else ""
            same = (f", outputs identical: {num(g['identical_to_baseline'])}" if "identical_to_baseline" in g else "")
            ratio = g.get("validated_per_s_ratio", g.get("speedup"))
            counted = f"{num(g['baseline_validated'])} validated, " if "baseline_validated" in g else ""
            lines += ["", f"Paired with the previous code{rev} on the same scenes in the same run: baseline "
                      f"{counted}{num(g['baseline_validated_per_s'])} "
                      f"validated/s ({num(g['baseline_wall_s'])} s wall, {num(g['baseline_cpu_s'])} CPU s); current "
                      f"{num(g['validated'])} validated, {num(g['validated_per_s'])} validated/s ({num(g['wall_s'])} s, "
                      f"{num(g['cpu_s'])} CPU s): {num(ratio)}× validated/s{same}."]  # fmt: skip
        if "dask_scaling" in g:  # bench.synthesis --runner dask: loopback clusters of each worker count
            walls = ", ".join(f"{n} worker{'s' if n != '1' else ''} {num(w)} s" for n, w in g["dask_wall_s"].items())
            lines += ["", f"On a `distributed` cluster (scheduler and worker processes started as on a real cluster, "
                      f"over loopback TCP): {walls}: {num(g['dask_scaling'])}× scaling, outputs identical across "
                      f"worker counts: {num(g['dask_identical'])}."]  # fmt: skip
        lines += ["", "Targets of #23 on this run: " + verdicts(r, {"validated_per_s": "validated/s",
                  "types_with_100": "templated types with ≥ 100 validated", "dask_speedup_2w": "Dask 2-worker speed-up",
                  "dask_scaling": "Dask 2 workers over 1"})
                  + ".", ""]  # fmt: skip
    for b in _of(records, "synthesis_blas"):
        g = b["figures"]
        lines += [f"BLAS threads ({when(b)}; {b['command']}, {b['conditions']}): {num(g['wall_s_2_threads'])} s wall / "
                  f"{num(g['cpu_s_2_threads'])} CPU s with 2 BLAS threads vs {num(g['wall_s_1_thread'])} s / "
                  f"{num(g['cpu_s_1_thread'])} CPU s with 1 ({num(g['wall_speedup'])}× wall)."]  # fmt: skip
    for p in _of(records, "synthesis_paired"):
        g = p["figures"]
        lines += ["", f"The paired bench ({when(p)}; {p['conditions']}): baseline {num(g['baseline_validated'])} "
                  f"validated in {num(g['baseline_wall_s'])} s ({num(g['baseline_cpu_s'])} CPU s), current "
                  f"{num(g['validated'])} in {num(g['wall_s'])} s ({num(g['cpu_s'])} CPU s, {num(g['cpu_change_pct'])} %), "
                  f"outputs identical: {num(g['identical_to_baseline'])}."]  # fmt: skip
    return "\n".join(lines).strip()


def funnel_summary(records: list[dict]) -> str:
    """The newest funnel printed by ``ragrasp.bench.synthesis``, pooled over types, for the README's
    performance section: where Stage 0's time goes and where its attempts die, in four lines (the page
    docs/performance.md keeps every record, per type)."""
    printed = [r for r in _of(records, "synthesis_funnel") if "stage_seconds_share" in r["figures"]]
    if not printed:
        return "No Stage 0 funnel is recorded yet (`python -m ragrasp.bench.synthesis`, then `--record`)."
    r = printed[-1]
    g = r["figures"]
    stages, rows = _funnel_rows(g)
    total = rows["all"]
    paired = (f" (the previous code on the same scenes in the same run: {num(g['baseline_validated_per_s'])}, "
              f"{num(g['validated_per_s_ratio'])}×)" if "validated_per_s_ratio" in g else "")  # fmt: skip
    scenes = f", {num(g['scenes'])} scenes" if "scenes" in g else ""
    return "\n".join([
        f"`{r['command'].split(' --')[0]}` ({when(r)}{scenes}): {num(total['validated'])} "
        f"validated of {num(total['attempts'])} attempts, **{num(g['validated_per_s'])} validated/s**{paired}; "
        f"{num(g['types_with_100'])} of {len(rows) - 1} types with ≥ 100 validated.", "",
        "| all types | " + " | ".join(s.replace("_", " ") for s in stages) + " |", "|---" * (len(stages) + 1) + "|",
        "| share of wall time % | " + " | ".join(num(total[s][0]) for s in stages) + " |",
        "| share of attempts rejected % | " + " | ".join(num(total[s][1]) for s in stages) + " |",
    ])  # fmt: skip


def measured(records: list[dict]) -> str:
    def grasp_early(r: dict) -> str:
        f = r["figures"]
        return (f"- `{r['command']}` ({when(r)}, {r['conditions']}): run load {num(f['load_s'])} s (once), per object "
                     f"{num(f['first_object_s'])} s for the first call and {num(f['later_object_s'])} s after (median "
                     f"{num(f['per_object_s'])} s; target {verdicts(r, {'per_object_s': 'per object'})}); writing Parquet "
                     f"+ DGB layout + contact sheet + summary adds {num(f['output_s'])} s (first call end to end "
                     f"{num(f['first_call_end_to_end_s'])} s after imports).")  # fmt: skip

    def runners(r: dict) -> str:
        f = r["figures"]
        return (f"- `{r['command']}` ({when(r)}, {r['conditions']}): process pool (2 workers) {num(f['process_s'])} s, "
                     f"local Dask cluster (2 single-threaded worker processes, started by the runner) {num(f['dask_s'])} s: "
                     f"ratio Dask / process = {num(f['dask_over_process'])}, results identical: {num(f['identical'])}.")  # fmt: skip

    def html_report(r: dict) -> str:
        f = r["figures"]
        return (f"- {r['command']} ({when(r)}, {r['conditions']}): {num(f['images'])} images, {num(f['tables'])} "
                     f"tables, built in ~{num(f['build_s'])} s; the Chromium check takes ~{num(f['chromium_check_s'])} s.")  # fmt: skip

    return "\n".join(_each(records, "grasp_early", grasp_early) + _each(records, "runners", runners)
                     + _each(records, "html_report", html_report))  # fmt: skip


def learning(records: list[dict]) -> str:
    """``ragrasp.bench.learning``: per learned stage the time per unit of work and where it goes (issue #34)."""

    def shares(sh: dict) -> str:
        return ", ".join(f"{k} {round(100 * float(v))} %" for k, v in sh.items())

    def sentence(r: dict) -> str:
        f = r["figures"]
        head = (f"- {when(r)}, `{r['command']}`, {r['conditions']}: training (demo shapes, {num(f['iters'])} iterations, "
                f"one thread) **{num(f['train_it_per_s'])} it/s** Base nflow, {num(f['train_comp_it_per_s'])} it/s +Comp")  # fmt: skip
        if "train_speedup" in f:
            head += (f"; the previous code (`{f['baseline_commit']}`) in the same run {num(f['baseline_train_it_per_s'])} / "
                     f"{num(f['baseline_train_comp_it_per_s'])} it/s: **{num(f['train_speedup'])}×** / "
                     f"{num(f['train_comp_speedup'])}× by wall time, {num(f['train_cpu_speedup'])}× / "
                     f"{num(f['train_comp_cpu_speedup'])}× per CPU second; checkpoints identical: "
                     f"{num(f['identical_to_baseline'])}; target {verdicts(r, {'train_cpu_speedup': 'per CPU second'})}")  # fmt: skip
        s = f["sampling"]
        rows = [head + ".", "", "  | stage | per unit | share of its time |", "  |---|---|---|",
                f"  | training step, Base nflow | {num(f['train']['s_per_it'])} s/it | {shares(f['train']['shares'])} |",
                f"  | training step, +Comp nflow | {num(f['train_comp']['s_per_it'])} s/it | {shares(f['train_comp']['shares'])} |",
                f"  | sampling (Base) | {1e3 * float(s['s_per_candidate']):.3f} ms/candidate | {shares(s['shares'])} |",
                f"  | Stage III, inversion + decoding | {1e3 * float(s['stage3_model_s_per_candidate']):.3f} ms/candidate | "
                f"{shares(s['stage3_model_shares'])} |"]  # fmt: skip
        if f.get("stage1"):
            s1 = f["stage1"]
            rows.append(f"  | Stage I ({s1['profile']} run, {num(s1['scenes'])} scenes) | {num(s1['s_per_grasp'])} s/grasp | "
                        f"{shares(s1['shares'])} |")  # fmt: skip
        return "\n".join(rows)

    return "\n".join(_each(records, "learning", sentence))


#: block name in docs/performance.md -> renderer of the records
RENDERERS: dict[str, Callable[[list[dict]], str]] = {
    "bench_evaluator": evaluator, "bench_stage1": stage1, "bench_gai_chain": gai_chain, "bench_sampler": sampler,
    "bench_completion": completion, "bench_synthesis": synthesis, "bench_synthesis_labels": synthesis_labels,
    "bench_synthesis_diagnosis": synthesis_diagnosis,
    "bench_grasp": grasp, "bench_funnel": funnel, "bench_measured": measured, "bench_learning": learning,
}  # fmt: skip
