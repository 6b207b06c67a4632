"""GAI sampling (paper eqs. 12-13): retrieved successes -> latents -> grasps for a new object.

For a test scene and a grasp type: each retrieved successful squeeze pose is inverted with the
*training* scene's conditioning and the type embedding (exact float64 inverse, `latents_of`), the
latents are decoded under the *test* scene's conditioning (`decode`), the heads complete the grasps,
and the ``keep`` of highest flow log-likelihood under the test conditioning are kept: the same
candidate budget (``n_candidates``) and ranking as Base sampling.

Fewer than ``n_candidates`` retrieved successes (a rare type, a small D^succ, a small ``n_retr``): the
budget is filled so every method ranks exactly ``n_candidates`` candidates. ``fill="random"`` (the
default) fills with random latents (the Base draw); ``fill="jitter"`` fills with perturbed copies of the
retrieved latents, cycling over them in retrieval order: rotation latent R exp(σ ε^), translation latent
t + σ ε' (ε, ε' ~ N(0, I), σ = ``jitter``), i.e. it explores the latent neighbourhood of grasps that
succeeded on similar objects instead of the whole base distribution (random fill when nothing was
retrieved). Each shard records ``n_from_retrieval`` per type, the number of candidates that are
retrieved latents, ``kept_from_retrieval``, how many of the kept ones are, and per kept grasp its
``origin`` (retrieved / jittered / random): the likelihood ranking may prefer the random fill (latents
near the Gaussian mode score high), and then GAI degenerates to Base sampling -- this is the number
that shows it.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Literal
from pathlib import Path

import numpy as np
import torch

from ragrasp.dataset.store import is_complete, write_shard
from ragrasp.gai.conditioning import SceneClouds
from ragrasp.gai.retrieve import GraspBank, Retrieved, retrieve
from ragrasp.models.device import randn
from ragrasp.models.nets.flow.so3 import exp_map
from ragrasp.models.sampling import parse_scene_id, samples_shard
from ragrasp.seeds import derive_seed

__all__ = ["FILL_RULES", "Fill", "GaiReport", "gai_candidates", "gai_sample_to_store"]

Fill = Literal["random", "jitter"]
FILL_RULES: tuple[str, ...] = ("random", "jitter")


@dataclass
class GaiReport:
    out_root: Path
    scene_ids: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    n_candidates: int = 0
    n_from_retrieval: int = 0
    n_kept: int = 0
    n_kept_from_retrieval: int = 0
    n_jittered: int = 0

    @property
    def derived_fraction(self) -> float:
        """Share of the ranked candidates that are retrieved latents or perturbations of them."""
        return (self.n_from_retrieval + self.n_jittered) / self.n_candidates if self.n_candidates else float("nan")

    @property
    def retrieved_fraction(self) -> float:
        """Share of the ranked candidates that came from retrieval."""
        return self.n_from_retrieval / self.n_candidates if self.n_candidates else float("nan")

    @property
    def kept_retrieved_fraction(self) -> float:
        """Share of the kept (top-``keep``) grasps that came from retrieval."""
        return self.n_kept_from_retrieval / self.n_kept if self.n_kept else float("nan")


def _n_jittered(fill: str, k: int, n: int) -> int:
    """Candidates that are perturbed retrieved latents: the fill beyond ``k`` retrieved, when jittering
    (and something was retrieved to perturb)."""
    return n - k if fill == "jitter" and 0 < k < n else 0


@torch.no_grad()
def gai_candidates(model, clouds: SceneClouds, test_scene: str, retrieved: Retrieved, n: int, keep: int,
                   seed: int = 0, fill: Fill = "random", jitter: float = 0.25) -> tuple[dict[str, np.ndarray], int]:  # fmt: skip
    """Top-``keep`` of ``n`` candidates for (test scene, type): arrays pregrasp / grasp / squeeze (keep, 29),
    log_prob (keep,), from_retrieval (keep,) bool (an exact retrieved latent), origin (keep,) str, sorted by
    decreasing log_prob, and how many of the ``n`` are retrieved latents. ``fill``/``jitter``: how the
    budget beyond the retrieved latents is filled (module docstring)."""
    if fill not in FILL_RULES:
        raise ValueError(f"fill must be one of {FILL_RULES}, got {fill!r}")
    if jitter < 0:
        raise ValueError(f"jitter must be >= 0, got {jitter}")
    k = min(len(retrieved), n)
    tid = torch.tensor([retrieved.type_id])
    zr, zt = [], []
    sids = retrieved.scene_ids[:k]
    for sid in dict.fromkeys(sids.tolist()):
        rows = np.flatnonzero(sids == sid)
        z = model.latents_of(torch.as_tensor(retrieved.squeeze[rows][None]), clouds([sid]), tid, complete=False)
        zr.append(z[0][0])
        zt.append(z[1][0])
    jittered = _n_jittered(fill, k, n) > 0
    if k < n:
        gen = torch.Generator().manual_seed(derive_seed(seed + 1, f"{test_scene}#{retrieved.type_id}"))
        if jittered:
            src = torch.arange(n - k) % k  # cycle over the retrieved latents in retrieval (pi) order
            rot, trans = torch.cat(zr)[src], torch.cat(zt)[src]
            w = jitter * randn((n - k, 3), gen, torch.float64, rot.device)
            zr.append(rot @ exp_map(w))
            zt.append(trans + jitter * randn(trans.shape, gen, torch.float64, trans.device))
        else:
            z = model.flow.sample_latent((n - k,), gen)
            zr.append(z.rot.to(torch.float64))
            zt.append(z.trans.to(torch.float64))
    out = model.decode((torch.cat(zr)[None], torch.cat(zt)[None]), clouds([test_scene]), tid, complete=False)
    lp = torch.nan_to_num(out.log_prob[0], nan=-torch.inf)
    order = torch.argsort(lp, descending=True, stable=True)[:keep]
    arrays = {"pregrasp": out.pregrasp[0][order], "grasp": out.grasp[0][order], "squeeze": out.squeeze[0][order],
              "log_prob": lp[order], "from_retrieval": order < k}  # fmt: skip
    arrays = {key: v.cpu().numpy() for key, v in arrays.items()}
    arrays["origin"] = np.where(arrays["from_retrieval"], "retrieved", "jittered" if jittered else "random")
    return arrays, k


def gai_sample_to_store(model, tag: str, clouds: SceneClouds, bank: GraspBank, test_features: Mapping[str, np.ndarray],
                        plan: Iterable[int] | Mapping[str, Mapping[int, int]], out_root: str | os.PathLike, *,
                        n: int = 100, keep: int = 10, n_retr: int = 100, seed: int = 0, source_name: str = "succ",
                        fill: Fill = "random", jitter: float = 0.25, exclude_objects: Iterable[str] = (),
                        overwrite: bool = False) -> GaiReport:  # fmt: skip
    """GAI-sample every test scene of ``test_features`` ({scene id: global feature}) into one ``model``
    shard per scene (mode ``gai``); complete shards are left alone unless ``overwrite``.

    plan: grasp types (every type gets ``keep`` of ``n`` candidates: type-unconditioned evaluation),
    or {scene id: {type id: kept grasps}} from a type selector: a type with k kept grasps gets
    ``k * n // keep`` candidates, so every scene ranks the same budget whatever the selector chose.
    Retrieval never returns a grasp of the test scene's own object (a held-out object is never in the
    index; the exclusion makes that hold for any index a caller passes), nor one of ``exclude_objects``
    (a validation split of training objects, `ragrasp.studies.gai_tune`). ``fill`` / ``jitter``: `gai_candidates`."""
    excluded = tuple(exclude_objects)
    out_root = Path(out_root)
    report = GaiReport(out_root)
    for sid in sorted(test_features):
        if not overwrite and is_complete(out_root, sid):
            report.skipped.append(sid)
            continue
        counts = plan[sid] if isinstance(plan, Mapping) else {int(t): keep for t in plan}
        oid, _ = parse_scene_id(sid)
        groups, from_retrieval, kept_from_retrieval, jittered, origin = [], {}, {}, {}, []
        for t, k_t in sorted(counts.items()):
            n_t = int(k_t) * n // keep
            got = retrieve(bank, test_features[sid], int(t), min(n_retr, n_t), exclude_objects=(oid, *excluded))
            arrays, k = gai_candidates(model, clouds, sid, got, n_t, int(k_t), seed, fill, jitter)
            kept_mask = arrays.pop("from_retrieval")
            kept_from_retrieval[str(t)] = int(kept_mask.sum())
            origin += arrays.pop("origin").tolist()
            groups.append((int(t), arrays))
            from_retrieval[str(t)] = k
            jittered[str(t)] = _n_jittered(fill, k, n_t)
            report.n_jittered += jittered[str(t)]
            report.n_candidates += n_t
            report.n_from_retrieval += k
            report.n_kept += int(k_t)
            report.n_kept_from_retrieval += kept_from_retrieval[str(t)]
        shard = samples_shard(sid, groups, tag, {"model_kind": "nflow", "mode": "gai", "retrieval": source_name,
                                                 "seed": int(seed), "n_candidates": int(n), "n_retr": int(n_retr),
                                                 "fill": fill, **({"jitter": float(jitter)} if fill == "jitter" else {}),
                                                 "n_from_retrieval": from_retrieval, "n_jittered": jittered,
                                                 "kept_from_retrieval": kept_from_retrieval,
                                                 "origin": origin})  # fmt: skip
        write_shard(out_root, shard, overwrite=True)
        report.scene_ids.append(sid)
    return report
