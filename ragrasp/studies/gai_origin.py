"""Where a finished run's GAI kept grasps came from: the origin table of `ragrasp.gai.origin`, printed.

``python -m ragrasp.studies.gai_origin --profile demo [--storage-root DIR]`` prints the table and, last,
one JSON line (kept share and GSR per origin, pooled, per retrieval row). A run whose sampled shards
predate origin records is re-sampled into a temporary store first (no simulation) and used only if
every re-sampled pose equals the stored one bit for bit, so the origins belong to the evaluated grasps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ragrasp.dataset.store import is_complete, list_shards, read_shard
from ragrasp.gai.origin import RETRIEVAL_ROWS, kept_origins, origin_markdown, origin_table

__all__ = ["main"]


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
    """``python -m ragrasp.studies.gai_origin --profile demo [--storage-root DIR]``: the origin table of a
    finished run; the last line is JSON (kept share and GSR per origin, pooled, per retrieval row)."""
    import argparse
    import json
    import tempfile

    import pyarrow.parquet as pq
    import torch

    from ragrasp.config import load_profile

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
