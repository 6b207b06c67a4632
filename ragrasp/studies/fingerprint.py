"""Content digests of a finished run's artifact tables, to check that a refactor left outputs unchanged.

    python -m ragrasp.studies.fingerprint storage/runs/tiny                       # one digest line per artifact
    python -m ragrasp.studies.fingerprint RUN_A --compare RUN_B                   # which artifacts match, which differ
    python -m ragrasp.studies.fingerprint RUN_A --compare RUN_B --files           # ... and which file inside each

Why digests of *content* and not of files: Parquet and Zarr files carry writer versions, and the
runs carry wall times, absolute paths and dates; two runs of the same code with the same seeds in
two storage roots must compare equal. Each artifact gets two digests: ``exact`` (every value
bit for bit) and ``r6`` (floats rounded to 6 significant digits), so a difference can be told
apart as "the numbers changed" or "only the last bits moved" (e.g. another summation order).

Left out everywhere: columns and attributes named like a time (``time``, ``wall``, ``elapsed``,
``*_s``, ``started``, dates), absolute paths inside text (replaced by ``<path>``) and Parquet schema
metadata other than the protocol hash. No Prefect import: it reads files only.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import re
import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np

__all__ = ["ARTIFACTS", "fingerprint_run", "main"]

#: (artifact, kind, glob relative to the run folder); kinds: parquet, shards (a store root), npy, text.
ARTIFACTS: tuple[tuple[str, str, str], ...] = (
    ("objects manifest", "parquet", "objects_manifest.parquet"),
    ("builtin grasps", "parquet", "builtin_grasps/*/part_*.parquet"),
    ("builtin evaluation", "parquet", "evaluation/results.parquet"),
    ("stage0 shards (grasps + verdicts)", "shards", "dataset"),
    ("stage0 manifest", "parquet", "dataset/manifest*.parquet"),
    ("training losses", "parquet", "models/*/data-*/losses.parquet"),
    ("held-out samples (per model)", "shards", "models/*/eval/samples_*"),
    ("held-out results (per model)", "parquet", "models/*/eval/*.parquet"),
    ("table3", "parquet", "models/table3.parquet"),
    ("table3.md", "text", "models/table3.md"),
    ("D^succ shards", "shards", "gai/dsucc"),
    ("stage1 ledger", "parquet", "gai/stage1_ledger.parquet"),
    ("retrieval index", "npy", "gai/index/features.npy"),
    ("stage III samples", "shards", "gai/samples_*"),
    ("stage III results", "parquet", "gai/results_*.parquet"),
    ("GAI per type", "parquet", "gai/gai_per_type.parquet"),
    ("table4", "parquet", "gai/table4*.parquet"),
    ("table4.md", "text", "gai/table4.md"),
    ("fig5", "parquet", "gai/fig5/fig5.parquet"),
    ("stage II selectors (losses)", "parquet", "das/*/losses.parquet"),
    ("stage II results", "parquet", "das/results/*.parquet"),
    ("table2", "parquet", "das/table2.parquet"),
    ("table2.md", "text", "das/table2.md"),
    ("fig6", "parquet", "das/fig6.parquet"),
)

_TIME = re.compile(r"(^|_)(time|times|timing|timings|wall|elapsed|timestamp|started|created|date|duration)(_|$)|_s$")
_ABS_PATH = re.compile(r"(?<![\w.])/(?:[\w.+-]+/)+[\w.+-]*")


def _timeish(name: str) -> bool:
    return bool(_TIME.search(str(name).lower()))


def _norm(value, digits: int | None):
    """A JSON-ready value: floats exact (repr) or rounded, NaN spelled out, time-like keys dropped,
    absolute paths in strings masked."""
    if isinstance(value, dict):
        return {str(k): _norm(v, digits) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))
                if not _timeish(k)}  # fmt: skip
    if isinstance(value, (list, tuple)):
        return [_norm(v, digits) for v in value]
    if isinstance(value, np.ndarray):
        return _norm(value.tolist(), digits)
    if isinstance(value, (np.floating, float)):
        x = float(value)
        if math.isnan(x) or math.isinf(x):
            return str(x)
        return repr(x) if digits is None else float(f"{x:.{digits}g}")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, str):
        return _ABS_PATH.sub("<path>", value)
    return value


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def _parquet(path: Path, digits: int | None):
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    keep = [c for c in table.column_names if not _timeish(c)]
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items() if k == b"protocol_hash"}
    return {"columns": keep, "meta": meta, "rows": _norm(table.select(keep).to_pydict(), digits)}


def _shards(root: Path, digits: int | None):
    from ragrasp.dataset.store import list_shards, read_shard

    out = {}
    for sid in list_shards(root):
        s = read_shard(root, sid)
        rej = s.rejected
        out[sid] = _norm({
            "object_id": s.object_id, "scale": s.scale, "pregrasp": s.pregrasp, "grasp": s.grasp, "squeeze": s.squeeze,
            "type_id": s.type_id, "record_id": s.record_id, "source": s.source, "evaluated": s.evaluated,
            "success": s.success, "source_success": s.source_success, "fail_stage": s.fail_stage, "metrics": s.metrics,
            "rejected": {"record_id": rej.record_id, "type_id": rej.type_id, "stage": rej.stage, "reason": rej.reason,
                         "detail": rej.detail},
            "attrs": s.attrs,
        }, digits)  # fmt: skip
    return out


def _content(kind: str, path: Path, digits: int | None):
    if kind == "parquet":
        return _parquet(path, digits)
    if kind == "shards":
        return _shards(path, digits)
    if kind == "npy":
        return _norm(np.load(path), digits)
    if kind == "text":
        return _norm(path.read_text(), digits)
    raise ValueError(f"unknown artifact kind {kind!r}")


def _paths(run_dir: Path, pattern: str) -> list[Path]:
    return sorted(p for p in run_dir.glob(pattern) if p.exists())


def fingerprint_run(run_dir: str | Path, artifacts: Iterable[tuple[str, str, str]] = ARTIFACTS) -> dict[str, dict]:
    """{artifact: {"exact", "r6", "files": {relative path: {"exact", "r6"}}}}; artifacts the run does
    not have (a stage that was off) map to ``{"missing": True}``."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: not a run folder (expected storage/runs/<profile>)")
    out: dict[str, dict] = {}
    for name, kind, pattern in artifacts:
        paths = _paths(run_dir, pattern)
        if not paths:
            out[name] = {"missing": True}
            continue
        files = {}
        for p in paths:
            rel = p.relative_to(run_dir).as_posix()
            exact, r6 = _content(kind, p, None), _content(kind, p, 6)
            if kind == "shards":  # one entry per scene, so --files names the scene that differs
                for sid in exact.keys() | r6.keys():
                    files[f"{rel}:{sid}"] = {"exact": _digest(exact.get(sid)), "r6": _digest(r6.get(sid))}
            else:
                files[rel] = {"exact": _digest(exact), "r6": _digest(r6)}
        out[name] = {"exact": _digest(sorted((k, v["exact"]) for k, v in files.items())),
                     "r6": _digest(sorted((k, v["r6"]) for k, v in files.items())), "files": files}  # fmt: skip
    return out


def _verdict(a: dict, b: dict) -> str:
    if a.get("missing") or b.get("missing"):
        return "both missing" if a.get("missing") and b.get("missing") else "MISSING in one"
    if a["exact"] == b["exact"]:
        return "match"
    return "match at 6 digits (last bits differ)" if a["r6"] == b["r6"] else "DIFFER"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Content digests of a finished run's artifact tables")
    ap.add_argument("run_dir", type=Path, help="a run folder, e.g. storage/runs/tiny")
    ap.add_argument("--compare", type=Path, default=None, help="another run folder: print match / differ per artifact")
    ap.add_argument("--files", action="store_true", help="with --compare: also list the differing files")
    ap.add_argument("--json", action="store_true", help="print the digests as JSON")
    a = ap.parse_args(argv)
    try:
        fa = fingerprint_run(a.run_dir)
        fb = fingerprint_run(a.compare) if a.compare is not None else None
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if a.json:
        print(json.dumps(fa if fb is None else {"a": fa, "b": fb}, indent=1, sort_keys=True))
        return 0
    width = max(len(n) for n in fa)
    differ = 0
    for name, d in fa.items():
        if fb is None:
            print(f"{name:<{width}}  " + ("missing" if d.get("missing") else f"exact {d['exact']}  r6 {d['r6']}  "
                                                                           f"({len(d['files'])} files/scenes)"))  # fmt: skip
            continue
        verdict = _verdict(d, fb[name])
        differ += verdict not in ("match", "both missing")
        print(f"{name:<{width}}  {verdict}")
        if a.files and verdict not in ("match", "both missing") and not d.get("missing") and not fb[name].get("missing"):
            fa_files, fb_files = d["files"], fb[name]["files"]
            for rel in sorted(fa_files.keys() | fb_files.keys()):
                x, y = fa_files.get(rel), fb_files.get(rel)
                state = ("only in A" if y is None else "only in B" if x is None else "match" if x == y
                         else "last bits" if x["r6"] == y["r6"] else "differ")  # fmt: skip
                if state != "match":
                    print(f"    {rel}: {state}")
    if fb is not None:
        print(f"{len(fa) - differ} of {len(fa)} artifacts match exactly or are absent in both")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
