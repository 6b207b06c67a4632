"""Stage-0 yield statistics: per type, attempts, how many passed each stage, validated grasps.

A `SceneYield` is the small, picklable summary of one scene's `SynthesisResult` (what a Prefect
task returns and a benchmark aggregates); `yield_rows` pools scenes into one row per type.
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

    @property
    def validated_total(self) -> int:
        return sum(self.validated.values())


def scene_yield(result: SynthesisResult) -> SceneYield:
    counts = Counter(int(t) for t in result.type_ids)
    return SceneYield(result.scene_id, {int(k): int(v) for k, v in result.attempts.items()},
                      {int(k): {s: int(n) for s, n in v.items()} for k, v in result.passed.items()},
                      dict(counts), dict(result.seconds))  # fmt: skip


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
    return "\n".join(lines) + "\n"
