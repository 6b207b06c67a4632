"""Where a GAI row's kept grasps came from, and how each origin fared in the simulator.

GAI ranks ``n_candidates`` per (scene, type): decoded retrieved latents plus, when retrieval supplies
fewer, random latents. The top ``keep`` by likelihood are evaluated. If the ranking keeps mostly the
random fill, a GAI row measures Base sampling, not retrieval; if it keeps retrieved grasps that fail
more often than random ones, retrieval is hurting. This table separates the two: per origin
(``retrieved`` / ``random``, and ``all``), kept grasps and their grasp success rate. Sampled shards
record the origin of every kept grasp in their ``origin`` attribute (`ragrasp.gai.sampler`).

The run report's origin table is built here; the command that prints it for a finished run (and
re-samples runs whose shards predate origin records) is the study `ragrasp.studies.gai_origin`.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyarrow as pa

from ragrasp.dataset.store import is_complete, list_shards, read_shard
from ragrasp.gai.ablation import GAI, GT_RET

__all__ = ["RETRIEVAL_ROWS", "kept_origins", "origin_markdown", "origin_table"]

#: the retrieval rows of Table 4 in a run's ``gai`` folder: (samples folder, per-grasp results file, method)
RETRIEVAL_ROWS = (("samples_gt_ret", "results_base_comp_ret.parquet", GT_RET),
                  ("samples_gai", "results_base_comp_data_ret.parquet", GAI))  # fmt: skip


def kept_origins(samples_root: Path) -> dict[str, str]:
    """{results record id: origin} for every shard that records origins (older shards do not)."""
    out: dict[str, str] = {}
    for sid in list_shards(samples_root):
        if not is_complete(samples_root, sid):
            continue
        shard = read_shard(samples_root, sid)
        origin = shard.attrs.get("origin")
        if origin is None or len(origin) != len(shard):
            continue
        out.update({f"{sid}#{rid}": str(o) for rid, o in zip(shard.record_id, origin)})
    return out


def origin_table(samples_root: str | os.PathLike, results: pa.Table, method: str) -> pa.Table | None:
    """Rows (method, origin, type_id, n_kept, n_success, gsr %) per type and pooled (type_id -1); None
    when the shards record no origins."""
    origins = kept_origins(Path(samples_root))
    if not origins:
        return None
    rids = results.column("record_id").to_pylist()
    origin = np.asarray([origins.get(r, "unknown") for r in rids])
    success = results.column("success").to_numpy(zero_copy_only=False).astype(bool)
    tids = results.column("type_id").to_numpy(zero_copy_only=False)
    rows = []
    for tid in [*sorted(set(tids.tolist())), -1]:
        in_type = np.ones(len(tids), bool) if tid == -1 else tids == tid
        for name in ("retrieved", *(("jittered",) if (origin == "jittered").any() else ()), "random", "all"):
            m = in_type & ((origin == name) if name != "all" else True)
            n = int(m.sum())
            rows.append({"method": method, "origin": name, "type_id": int(tid), "n_kept": n,
                         "n_success": int(success[m].sum()),
                         "gsr": 100.0 * float(success[m].mean()) if n else float("nan")})  # fmt: skip
    return pa.Table.from_pylist(rows)


def origin_markdown(tables: list[pa.Table]) -> str:
    """The pooled rows of each method: kept share and GSR of retrieved vs random-fill grasps."""
    jit = any("jittered" in t.column("origin").to_pylist() for t in tables)
    head = ["method", "kept from retrieval", "GSR retrieved %", *(["GSR jittered %"] if jit else []),
            "GSR random fill %", "GSR all %"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    fmt = lambda r: f"{r['gsr']:.1f} ({r['n_success']}/{r['n_kept']})" if r and r["n_kept"] else "–"  # noqa: E731
    for t in tables:
        pooled = {r["origin"]: r for r in t.to_pylist() if r["type_id"] == -1}
        ret, all_ = pooled["retrieved"], pooled["all"]
        share = f"{ret['n_kept']}/{all_['n_kept']} ({100 * ret['n_kept'] / max(all_['n_kept'], 1):.0f} %)"
        cells = [ret["method"], share, fmt(ret), *([fmt(pooled.get("jittered"))] if jit else []),
                 fmt(pooled["random"]), fmt(all_)]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
