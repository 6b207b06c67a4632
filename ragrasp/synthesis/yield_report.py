"""Stage-0 yield statistics: per type, attempts, how many passed each stage, validated grasps.

A `SceneYield` is the small, picklable summary of one scene's `SynthesisResult` (what a Prefect
task returns and a benchmark aggregates); `yield_rows` pools scenes into one row per type (the
attempt -> stage -> validated funnel) and `overlap_rows` into the label-overlap table: for the
validated grasps of type t, how many also satisfy type u's label rule (`type_rules.py`). A
diagonal-only table means the labels tell the types apart.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

from ragrasp.dataset.schema import type_name
from ragrasp.synthesis.synthesizer import STAGES, SynthesisResult


@dataclass(frozen=True)
class SceneYield:
    scene_id: str
    attempts: dict[int, int]
    passed: dict[int, dict[str, int]]
    validated: dict[int, int]
    seconds: dict[str, float] = field(default_factory=dict)
    overlap: dict[int, dict[int, int]] = field(default_factory=dict)  # t -> u -> validated t-grasps satisfying u

    @property
    def validated_total(self) -> int:
        return sum(self.validated.values())


def scene_yield(result: SynthesisResult) -> SceneYield:
    counts = Counter(int(t) for t in result.type_ids)
    return SceneYield(result.scene_id, {int(k): int(v) for k, v in result.attempts.items()},
                      {int(k): {s: int(n) for s, n in v.items()} for k, v in result.passed.items()},
                      dict(counts), dict(result.seconds), overlap_counts(result.type_ids, result.also_satisfies))  # fmt: skip


def overlap_counts(type_ids, also_satisfies) -> dict[int, dict[int, int]]:
    """{t: {u: number of validated t-grasps whose loaded contacts satisfy u's rule}}."""
    out: dict[int, Counter] = {}
    for t, sat in zip(type_ids, also_satisfies):
        out.setdefault(int(t), Counter()).update(int(u) for u in sat)
    return {t: dict(c) for t, c in out.items()}


def overlap_rows(yields: list[SceneYield]) -> tuple[list[int], list[dict]]:
    """(types, rows): per validated type t, `validated` and `also_<u>` counts pooled over scenes."""
    types = sorted({t for y in yields for t in y.attempts})
    rows = []
    for t in types:
        acc = Counter()
        for y in yields:
            acc.update(y.overlap.get(t, {}))
        rows.append({"type_id": t, "validated": sum(y.validated.get(t, 0) for y in yields),
                     **{f"also_{u}": int(acc.get(u, 0)) for u in types}})  # fmt: skip
    return types, rows


def overlap_markdown(yields: list[SceneYield]) -> list[str]:
    """The overlap table as Markdown lines (rows: a grasp's type; columns: rules it also satisfies)."""
    types, rows = overlap_rows(yields)
    lines = ["Label overlap: validated grasps of the row type whose loaded contacts also satisfy the "
             "column type's rule (the diagonal is the row's own count).", "",
             "| type | validated | " + " | ".join(str(u) for u in types) + " |", "|" + "---|" * (len(types) + 2)]  # fmt: skip
    for r in rows:
        cells = [f"{r['type_id']} {type_name(r['type_id'])}", str(r["validated"])]
        cells += [str(r[f"also_{u}"]) if r[f"also_{u}"] else "." for u in types]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def yield_rows(yields: list[SceneYield]) -> list[dict]:
    """One dict per type: type_id, type_name, attempts, passed_<stage> for every stage, validated, scenes."""
    types = sorted({t for y in yields for t in y.attempts})
    rows = []
    for t in types:
        row = {"type_id": t, "type_name": type_name(t), "attempts": sum(y.attempts.get(t, 0) for y in yields)}
        for stage in STAGES:
            row[f"passed_{stage}"] = sum(y.passed.get(t, {}).get(stage, 0) for y in yields)
        row["validated"] = sum(y.validated.get(t, 0) for y in yields)
        row["scenes_with_type"] = sum(1 for y in yields if y.validated.get(t, 0) > 0)
        rows.append(row)
    return rows


def yield_markdown(title: str, yields: list[SceneYield]) -> str:
    rows = yield_rows(yields)
    head = ["type", "attempts", *STAGES, "scenes"]
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [f"{r['type_id']} {r['type_name']}", str(r["attempts"])]
        cells += [str(r[f"passed_{s}"]) for s in STAGES] + [str(r["scenes_with_type"])]
        lines.append("| " + " | ".join(cells) + " |")
    with_grasp = sum(1 for y in yields if y.validated_total > 0)
    total = sum(y.validated_total for y in yields)
    lines += ["", f"{len(yields)} scenes, {with_grasp} with >= 1 validated grasp, {total} validated grasps "
              "(the last stage column, 'evaluator', counts validated grasps)."]  # fmt: skip
    lines += ["", *overlap_markdown(yields)]
    return "\n".join(lines) + "\n"
