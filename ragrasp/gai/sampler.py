"""GAI sampling (paper eqs. 12-13): retrieved successes -> latents -> grasps for a new object.

For a test scene and a grasp type: each retrieved successful squeeze pose is inverted with the
*training* scene's conditioning and the type embedding (exact float64 inverse, `latents_of`), the
latents are decoded under the *test* scene's conditioning (`decode`), the heads complete the grasps,
and the ``keep`` of highest flow log-likelihood under the test conditioning are kept: the same
candidate budget (``n_candidates``) and ranking as Base sampling.

Fewer than ``n_candidates`` retrieved successes (a rare type, a small D^succ): the budget is filled
with random latents (the Base draw), so every method ranks exactly ``n_candidates`` candidates; each
shard records ``n_from_retrieval`` per type, the number of candidates that came from retrieval, and
``kept_from_retrieval``, how many of the kept ones did: the likelihood ranking may prefer the random fill
(latents near the Gaussian mode score high), and then GAI degenerates to Base sampling -- this is the
number that shows it.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ragrasp.dataset.store import is_complete, write_shard
from ragrasp.gai.conditioning import SceneClouds
from ragrasp.gai.retrieve import GraspBank, Retrieved, retrieve
from ragrasp.models.sampling import parse_scene_id, samples_shard
from ragrasp.perception.partial_cloud import derive_seed

__all__ = ["GaiReport", "gai_candidates", "gai_sample_to_store"]


@dataclass
class GaiReport:
    out_root: Path
    scene_ids: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    n_candidates: int = 0
    n_from_retrieval: int = 0
    n_kept: int = 0
    n_kept_from_retrieval: int = 0

    @property
    def retrieved_fraction(self) -> float:
        """Share of the ranked candidates that came from retrieval."""
        return self.n_from_retrieval / self.n_candidates if self.n_candidates else float("nan")

    @property
    def kept_retrieved_fraction(self) -> float:
        """Share of the kept (top-``keep``) grasps that came from retrieval."""
        return self.n_kept_from_retrieval / self.n_kept if self.n_kept else float("nan")


@torch.no_grad()
def gai_candidates(model, clouds: SceneClouds, test_scene: str, retrieved: Retrieved, n: int, keep: int,
                   seed: int = 0) -> tuple[dict[str, np.ndarray], int]:  # fmt: skip
    """Top-``keep`` of ``n`` candidates for (test scene, type): arrays pregrasp / grasp / squeeze (keep, 29),
    log_prob (keep,), from_retrieval (keep,) bool, sorted by decreasing log_prob, and how many of the ``n``
    came from retrieval."""
    k = min(len(retrieved), n)
    tid = torch.tensor([retrieved.type_id])
    zr, zt = [], []
    sids = retrieved.scene_ids[:k]
    for sid in dict.fromkeys(sids.tolist()):
        rows = np.flatnonzero(sids == sid)
        z = model.latents_of(torch.as_tensor(retrieved.squeeze[rows][None]), clouds([sid]), tid, complete=False)
        zr.append(z[0][0])
        zt.append(z[1][0])
    if k < n:
        gen = torch.Generator().manual_seed(derive_seed(seed + 1, f"{test_scene}#{retrieved.type_id}"))
        z = model.flow.sample_latent((n - k,), gen)
        zr.append(z.rot.to(torch.float64))
        zt.append(z.trans.to(torch.float64))
    out = model.decode((torch.cat(zr)[None], torch.cat(zt)[None]), clouds([test_scene]), tid, complete=False)
    lp = torch.nan_to_num(out.log_prob[0], nan=-torch.inf)
    order = torch.argsort(lp, descending=True, stable=True)[:keep]
    arrays = {"pregrasp": out.pregrasp[0][order], "grasp": out.grasp[0][order], "squeeze": out.squeeze[0][order],
              "log_prob": lp[order], "from_retrieval": order < k}  # fmt: skip
    return {key: v.numpy() for key, v in arrays.items()}, k


def gai_sample_to_store(model, tag: str, clouds: SceneClouds, bank: GraspBank, test_features: Mapping[str, np.ndarray],
                        plan: Iterable[int] | Mapping[str, Mapping[int, int]], out_root: str | os.PathLike, *,
                        n: int = 100, keep: int = 10, n_retr: int = 100, seed: int = 0, source_name: str = "succ",
                        overwrite: bool = False) -> GaiReport:  # fmt: skip
    """GAI-sample every test scene of ``test_features`` ({scene id: global feature}) into one ``model``
    shard per scene (mode ``gai``); complete shards are left alone unless ``overwrite``.

    plan: grasp types (every type gets ``keep`` of ``n`` candidates: type-unconditioned evaluation),
    or {scene id: {type id: kept grasps}} from a type selector: a type with k kept grasps gets
    ``k * n // keep`` candidates, so every scene ranks the same budget whatever the selector chose.
    Retrieval never returns a grasp of the test scene's own object (a held-out object is never in the
    index; the exclusion makes that hold for any index a caller passes)."""
    out_root = Path(out_root)
    report = GaiReport(out_root)
    for sid in sorted(test_features):
        if not overwrite and is_complete(out_root, sid):
            report.skipped.append(sid)
            continue
        counts = plan[sid] if isinstance(plan, Mapping) else {int(t): keep for t in plan}
        oid, _ = parse_scene_id(sid)
        groups, from_retrieval, kept_from_retrieval, origin = [], {}, {}, []
        for t, k_t in sorted(counts.items()):
            n_t = int(k_t) * n // keep
            got = retrieve(bank, test_features[sid], int(t), min(n_retr, n_t), exclude_objects=(oid,))
            arrays, k = gai_candidates(model, clouds, sid, got, n_t, int(k_t), seed)
            kept_mask = arrays.pop("from_retrieval")
            kept_from_retrieval[str(t)] = int(kept_mask.sum())
            origin += ["retrieved" if m else "random" for m in kept_mask]
            groups.append((int(t), arrays))
            from_retrieval[str(t)] = k
            report.n_candidates += n_t
            report.n_from_retrieval += k
            report.n_kept += int(k_t)
            report.n_kept_from_retrieval += kept_from_retrieval[str(t)]
        shard = samples_shard(sid, groups, tag, {"model_kind": "nflow", "mode": "gai", "retrieval": source_name,
                                                 "seed": int(seed), "n_candidates": int(n), "n_retr": int(n_retr),
                                                 "n_from_retrieval": from_retrieval,
                                                 "kept_from_retrieval": kept_from_retrieval,
                                                 "origin": origin})  # fmt: skip
        write_shard(out_root, shard, overwrite=True)
        report.scene_ids.append(sid)
    return report
