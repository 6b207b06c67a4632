"""Where a GAI row's kept grasps came from, and how each origin fared in the simulator.

GAI ranks ``n_candidates`` per (scene, type): decoded retrieved latents plus, when retrieval supplies
fewer, random latents. The top ``keep`` by likelihood are evaluated. If the ranking keeps mostly the
random fill, a GAI row measures Base sampling, not retrieval; if it keeps retrieved grasps that fail
more often than random ones, retrieval is hurting. This table separates the two: per origin
(``retrieved`` / ``random``, and ``all``), kept grasps and their grasp success rate. Sampled shards
record the origin of every kept grasp in their ``origin`` attribute (`ragrasp.gai.sampler`).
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


def _resampled_origins(prof, samples_root: Path, bank_root: Path, out_root: Path) -> Path:
    """Re-run GAI sampling (no simulation) for a run whose shards predate origin records, into
    ``out_root``; refuses unless every re-sampled squeeze pose equals the stored one bit for bit (then the
    origins belong to exactly the grasps the run evaluated)."""
    from ragrasp.gai.conditioning import comp_model_with_tag, scene_features
    from ragrasp.gai.retrieve import GraspBank
    from ragrasp.gai.sampler import gai_sample_to_store
    from ragrasp.retrieval.index import RetrievalIndex

    scenes = [s for s in list_shards(samples_root) if is_complete(samples_root, s)]
    first = read_shard(samples_root, scenes[0])
    want_tag = first.attrs["model"]
    _, net, tag, clouds = comp_model_with_tag(prof.run_dir / "models", want_tag, prof.pointcloud_root)
    bank = GraspBank(bank_root, RetrievalIndex.load(prof.run_dir / "gai" / "index"))
    feats = dict(zip(scenes, scene_features(net, clouds, scenes)))
    types = sorted({int(t) for t in first.type_id})
    gai_sample_to_store(net, tag, clouds, bank, feats, types, out_root, n=int(first.attrs["n_candidates"]),
                        keep=int(first.attrs["keep"]), n_retr=int(first.attrs["n_retr"]), seed=int(first.attrs["seed"]),
                        source_name=str(first.attrs["retrieval"]), overwrite=True)  # fmt: skip
    for sid in scenes:
        if not np.array_equal(read_shard(out_root, sid).squeeze, read_shard(samples_root, sid).squeeze):
            raise RuntimeError(f"{sid}: re-sampled grasps differ from {samples_root} (other code or model)")
    return out_root


def main(argv: list[str] | None = None) -> int:
    """``python -m ragrasp.gai.origin --profile demo [--storage-root DIR]``: the origin table of a
    finished run; the last line is JSON (kept share and GSR per origin, pooled, per retrieval row)."""
    import argparse
    import json
    import tempfile

    import pyarrow.parquet as pq
    import torch

    from ragrasp.config import load_profile

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--profile", default="tiny")
    ap.add_argument("--storage-root", default=None, help="the run's storage root (default: the profile's)")
    a = ap.parse_args(argv)
    prof = load_profile(a.profile, {"storage_root": a.storage_root} if a.storage_root else None)
    gai = prof.run_dir / "gai"
    banks = {"samples_gt_ret": prof.dataset_root, "samples_gai": gai / "dsucc"}  # where each row retrieved from
    tables = []
    with tempfile.TemporaryDirectory() as tmp:
        for samples, results, method in RETRIEVAL_ROWS:
            bank_root = banks[samples]
            root = gai / samples
            if not kept_origins(root):
                root = _resampled_origins(prof, root, bank_root, Path(tmp) / samples)
            tables.append(origin_table(root, pq.read_table(gai / results), method))
    print(origin_markdown(tables))
    pooled = {t.column("method")[0].as_py(): {r["origin"]: {"n_kept": r["n_kept"], "gsr": r["gsr"]}
                                              for r in t.to_pylist() if r["type_id"] == -1} for t in tables}  # fmt: skip
    print(json.dumps(pooled))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
