"""The records of docs/results/benchmarks.jsonl: reading them, and making one from a benchmark's output.

Each line is one measurement as it was recorded (``id`` names the benchmark, ``date`` / ``time``,
``commit`` it ran at or ``recorded_in`` the commit that first wrote it down, ``command``,
``conditions``, ``figures`` as the benchmark printed them, optional ``targets`` such as
``{"speedup": ">= 1.7"}``). Numbers are read as :class:`decimal.Decimal` (`Figure`), so a figure keeps
the digits it was recorded with (``0.90`` stays ``0.90``). The page renderers are
`ragrasp.docs_render.benchmarks`.
"""

from __future__ import annotations

import datetime as dt
import json
import operator
from collections.abc import Callable
from decimal import Decimal
from pathlib import Path

__all__ = ["BENCHMARKS", "IDS", "OPS", "Figure", "append", "last_json_line", "load", "new_record", "parse_target"]

BENCHMARKS = Path("docs/results/benchmarks.jsonl")
REQUIRED = ("id", "date", "command", "conditions", "figures")
OPS: dict[str, Callable[[Decimal, Decimal], bool]] = {">=": operator.ge, "<=": operator.le, ">": operator.gt,
                                                       "<": operator.lt}  # fmt: skip


def load(root: Path) -> list[dict]:
    """Every record, in file order; a malformed line is a ValueError naming file, line and field."""
    path = root / BENCHMARKS
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line, parse_float=Figure.parse)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{BENCHMARKS}:{n}: not JSON ({exc.msg})") from exc
        missing = [k for k in REQUIRED if k not in rec]
        if missing or not isinstance(rec.get("figures"), dict):
            raise ValueError(f"{BENCHMARKS}:{n}: expected fields {', '.join(REQUIRED)} (figures an object); "
                             f"missing {', '.join(missing) or 'figures object'}")  # fmt: skip
        for key, target in rec.get("targets", {}).items():
            parse_target(target, f"{BENCHMARKS}:{n}: targets.{key}")
        out.append(rec)
    return out


class Figure(Decimal):
    """A recorded number that remembers how it was written (``2e-5`` is shown as ``2e-5``, not 0.00002)."""

    text: str

    @classmethod
    def parse(cls, text: str) -> "Figure":
        fig = cls(text)
        fig.text = text
        return fig


def parse_target(text: str, where: str) -> tuple[str, Decimal]:
    parts = str(text).split()
    if len(parts) != 2 or parts[0] not in OPS:
        raise ValueError(f"{where}: expected '<op> <number>' with op one of {' '.join(OPS)}, got {text!r}")
    try:
        return parts[0], Decimal(parts[1])
    except ArithmeticError as exc:
        raise ValueError(f"{where}: {parts[1]!r} is not a number") from exc


#: the benchmarks ``--record`` takes (each prints its summary as its last JSON line; module in brackets):
#: evaluator (ragrasp.bench.evaluator), stage1 (bench.stage1), gai_chain (bench.gai), sampler (bench.sampler),
#: completion (bench.completion), synthesis and synthesis_funnel (bench.synthesis), grasp (bench.grasp),
#: runners (flows.runners_bench), learning (bench.learning). The other ids in the file are one-off studies
#: recorded by hand.
IDS = ("evaluator", "stage1", "gai_chain", "sampler", "completion", "synthesis", "synthesis_funnel", "grasp", "runners",
       "learning")  # fmt: skip


# ---------------------------------------------------------------- recording a new measurement


def last_json_line(text: str, source: str = "stdin") -> dict:
    """The last line of a benchmark's output that is a JSON object (benchmarks print their summary last)."""
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                obj = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(obj, dict):
                return obj
    raise ValueError(f"{source}: no line is a JSON object (expected a benchmark's output, its summary as the last JSON line)")


def _commit(root: Path) -> tuple[str, bool]:
    from ragrasp.provenance import git_head

    head = git_head(root, short=True)
    if head is None:
        raise ValueError(f"{root}: cannot read the current commit with git")
    return head


def new_record(bench_id: str, command: str, conditions: str, output: str, root: Path,
               targets: dict[str, str] | None = None, now: dt.datetime | None = None) -> dict:  # fmt: skip
    """A benchmarks.jsonl record from a benchmark's stdout: its last JSON line, today's date, HEAD's commit."""
    if bench_id not in IDS:
        raise ValueError(f"--record: unknown benchmark id {bench_id!r}; expected one of {', '.join(IDS)}")
    for key, t in (targets or {}).items():
        parse_target(t, f"--target {key}")
    figures = last_json_line(output)
    commit, dirty = _commit(root)
    now = now or dt.datetime.now(dt.timezone.utc)
    rec = {"id": bench_id, "date": now.date().isoformat(), "time": now.strftime("%H:%M"), "commit": commit}
    if dirty:
        rec["dirty"] = True
    rec.update({"command": command, "conditions": conditions, "figures": figures})
    if targets:
        rec["targets"] = targets
    return rec


def append(rec: dict, root: Path) -> Path:
    """Append one record to benchmarks.jsonl atomically (the whole file is rewritten through a rename)."""
    from ragrasp.atomic import write_text

    path = root / BENCHMARKS
    old = path.read_text() if path.exists() else ""
    line = json.dumps(rec, ensure_ascii=False)
    return write_text(old + ("" if not old or old.endswith("\n") else "\n") + line + "\n", path)
