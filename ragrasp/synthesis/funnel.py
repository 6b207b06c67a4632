"""Where Stage 0's time and attempts go: per type and stage, the share of wall time and of rejections.

Why its own table: the yield report says how many attempts *passed* each stage, which shows where
attempts die but not what they cost; choosing what to speed up (issue #23) needs both side by side.
A scene summary is a plain dict (what `python -m ragrasp.bench.synthesis` collects from its
workers): ``attempts`` {type: n}, ``passed`` {type: {stage: n}}, ``type_seconds`` {type: {stage: s}}
(`SynthesisResult.type_seconds`; the batched evaluator's time is shared out by simulation steps).

- time share of (t, s): seconds type t spent in stage s / all seconds of all types and stages;
- rejection share of (t, s): attempts of t rejected at s / attempts of t (an attempt is rejected at
  the first stage it does not pass, so a type's shares plus its validated share sum to 1).
Imports nothing heavy, so the benchmark and the tests can build it from plain numbers.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

__all__ = ["funnel", "funnel_markdown"]


def funnel(scenes: Iterable[Mapping], types: Sequence[int], stages: Sequence[str]) -> dict:
    """Pool scene summaries into ``{"stage_seconds_share", "stage_rejection_share", "per_type"}``.

    ``per_type[t]`` = {attempts, validated, seconds, stages: {s: {seconds_share, rejected,
    rejected_share}}}; the two top-level maps are the same shares over all types."""
    types = [int(t) for t in types]
    att = dict.fromkeys(types, 0)
    passed = {t: dict.fromkeys(stages, 0) for t in types}
    secs = {t: dict.fromkeys(stages, 0.0) for t in types}
    for sc in scenes:
        for t, n in sc["attempts"].items():
            att[int(t)] += int(n)
        for t, per in sc["passed"].items():
            for s, n in per.items():
                passed[int(t)][s] += int(n)
        for t, per in sc.get("type_seconds", {}).items():
            for s, v in per.items():
                secs[int(t)][s] += float(v)
    total_s = sum(v for per in secs.values() for v in per.values())
    total_att = sum(att.values())
    per_type: dict[int, dict] = {}
    stage_rej = dict.fromkeys(stages, 0)
    for t in types:
        before = att[t]
        rows = {}
        for s in stages:
            rej = before - passed[t][s]
            stage_rej[s] += rej
            rows[s] = {"seconds_share": _ratio(secs[t][s], total_s), "rejected": rej,
                       "rejected_share": _ratio(rej, att[t])}  # fmt: skip
            before = passed[t][s]
        per_type[t] = {"attempts": att[t], "validated": passed[t][stages[-1]], "seconds": round(sum(secs[t].values()), 2),
                       "stages": rows}  # fmt: skip
    return {
        "stage_seconds_share": {s: _ratio(sum(secs[t][s] for t in types), total_s) for s in stages},
        "stage_rejection_share": {s: _ratio(stage_rej[s], total_att) for s in stages},
        "per_type": per_type,
    }


def funnel_markdown(f: Mapping, stages: Sequence[str], names: Mapping[int, str] | None = None) -> list[str]:
    """The funnel as Markdown lines: per type, per stage "time % / rejected %" of that type's attempts."""
    names = names or {}
    lines = ["Per stage: share of all synthesis wall time spent there / share of the type's attempts "
             "rejected there (the evaluator's time is shared out by simulation steps).", "",
             "| type | attempts | validated | " + " | ".join(stages) + " |", "|" + "---|" * (len(stages) + 3)]  # fmt: skip
    for t, row in f["per_type"].items():
        cells = [f"{t} {names.get(t, '')}".strip(), str(row["attempts"]), str(row["validated"])]
        cells += [f"{100 * row['stages'][s]['seconds_share']:.1f} / {100 * row['stages'][s]['rejected_share']:.0f}"
                  for s in stages]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    cells = ["all", str(sum(r["attempts"] for r in f["per_type"].values())),
             str(sum(r["validated"] for r in f["per_type"].values()))]  # fmt: skip
    cells += [f"{100 * f['stage_seconds_share'][s]:.1f} / {100 * f['stage_rejection_share'][s]:.0f}" for s in stages]
    lines.append("| " + " | ".join(cells) + " |")
    return lines


def _ratio(a: float, b: float) -> float:
    return round(a / b, 4) if b > 0 else 0.0
