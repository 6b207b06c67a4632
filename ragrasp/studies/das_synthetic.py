"""Synthetic Stage I ledgers with a known ground truth, for tests and the head-1 target experiment.

Not physics. Shaped like the real data: objects come in families (a latent shape code z around a
few family centres), each object has 2-3 scales; a type's true success probability is
sigmoid(a_t . z + c_t log(scale) + b_t), which makes a few types feasible per object (rates 0.4-0.9)
and most nearly infeasible, like Dexonomy; the "global feature" is a fixed random nonlinear map of
(z, log scale) plus noise; the ledger holds Binomial(n_attempts, p) successes per scene x type with
a small fraction of (scene, type) pairs never evaluated (NaN rates). ``rate_scale`` multiplies every
true probability: 0.35 gives the low-success regime of our own Stage I (best types 15-35 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from ragrasp.das.data import LEDGER_SCHEMA, SuccessTable
from ragrasp.retrieval.index import RetrievalIndex

__all__ = ["SyntheticTypeData", "synthetic_type_data"]

DEFAULT_TYPES = (1, 2, 3, 9, 11, 13, 14, 24)


@dataclass(frozen=True)
class SyntheticTypeData:
    index: RetrievalIndex  # training scenes
    ledger: pa.Table  # Stage I ledger of the training scenes (contract schema)
    test_scene_ids: tuple[str, ...]
    test_object_ids: tuple[str, ...]
    test_features: np.ndarray  # (m, F)
    true_rates: dict[str, np.ndarray]  # scene id -> (T,) true success probabilities (train and test)
    test_ledger: pa.Table  # observed counts of the test scenes (the oracle's table)
    type_ids: tuple[int, ...]

    @property
    def table(self) -> SuccessTable:
        return SuccessTable.from_ledger(self.ledger, self.type_ids)


def synthetic_type_data(
    *,
    n_train_objects: int = 60,
    n_test_objects: int = 30,
    n_families: int = 6,
    scales: tuple[float, ...] = (0.05, 0.06, 0.08),
    type_ids: tuple[int, ...] = DEFAULT_TYPES,
    n_attempts: int = 16,
    feature_dim: int = 32,
    latent_dim: int = 4,
    feature_noise: float = 0.05,
    missing_fraction: float = 0.05,
    rate_scale: float = 1.0,
    seed: int = 0,
) -> SyntheticTypeData:
    """Training index + ledger and held-out test scenes with their true per-type probabilities."""
    rng = np.random.default_rng(seed)
    t = len(type_ids)
    centres = rng.normal(scale=1.5, size=(n_families, latent_dim))
    a = rng.normal(scale=1.6, size=(t, latent_dim))
    c = rng.normal(scale=1.5, size=t)
    b = rng.normal(loc=-2.0, scale=0.8, size=t)
    w1 = rng.normal(size=(latent_dim + 1, feature_dim)) / np.sqrt(latent_dim + 1)
    w2 = rng.normal(size=(feature_dim, feature_dim)) / np.sqrt(feature_dim)
    log_s0 = np.log(np.median(scales))

    def make(prefix: str, n_obj: int) -> tuple[list[str], list[str], list[float], np.ndarray, np.ndarray]:
        sids, oids, scs, feats, probs = [], [], [], [], []
        for i in range(n_obj):
            z = centres[rng.integers(n_families)] + rng.normal(scale=0.8, size=latent_dim)
            oid = f"{prefix}_{i:03d}"
            for s in scales:
                ls = np.log(s) - log_s0
                u = np.concatenate([z, [3.0 * ls]])
                f = np.tanh(u @ w1) @ w2 + feature_noise * rng.normal(size=feature_dim)
                sids.append(f"{oid}/scale{int(round(s * 1000)):03d}")
                oids.append(oid)
                scs.append(float(s))
                feats.append(f)
                probs.append(rate_scale / (1.0 + np.exp(-(a @ z + c * 3.0 * ls + b))))
        return sids, oids, scs, np.asarray(feats, np.float32), np.asarray(probs)

    def ledger(sids, oids, scs, probs) -> pa.Table:
        rows = {k: [] for k in LEDGER_SCHEMA}
        for sid, oid, s, p in zip(sids, oids, scs, probs):
            for j, tid in enumerate(type_ids):
                n_ev = 0 if rng.random() < missing_fraction else n_attempts
                rows["scene_id"].append(sid)
                rows["object_id"].append(oid)
                rows["scale"].append(s)
                rows["type_id"].append(int(tid))
                rows["n_generated"].append(n_attempts)
                rows["n_evaluated"].append(n_ev)
                rows["n_success"].append(int(rng.binomial(n_ev, p[j])))
        return pa.table({k: pa.array(v, type=LEDGER_SCHEMA[k]) for k, v in rows.items()})

    tr = make("train", n_train_objects)
    te = make("test", n_test_objects)
    truth = {sid: p for sid, p in zip(tr[0] + te[0], np.concatenate([tr[4], te[4]]))}
    return SyntheticTypeData(
        index=RetrievalIndex(tuple(tr[0]), tuple(tr[1]), tr[3]),
        ledger=ledger(tr[0], tr[1], tr[2], tr[4]),
        test_scene_ids=tuple(te[0]), test_object_ids=tuple(te[1]), test_features=te[3], true_rates=truth,
        test_ledger=ledger(te[0], te[1], te[2], te[4]), type_ids=tuple(int(x) for x in type_ids),
    )  # fmt: skip
