"""The DAS selection rule and the baseline selectors, all with one call shape.

Rule (paper §3.4): types whose head-1 probability is >= τ are candidates; each grasp to generate
draws one candidate uniformly (seeded, per grasp); a scene with no candidate takes head 2's argmax
for every grasp. τ > 1 can never be reached, so DAS reduces exactly to its single-label head.

**What τ = 1.0 means.** The default ``mode="exact"`` compares head-1 *logits* against logit(τ)
in float64: τ >= 1 admits nothing (a sigmoid never equals 1), τ <= 0 admits every type, so
τ = 1.0 is the single-label classifier, exactly like τ = 1.1, however long the net was trained.
``mode="float32"`` instead compares ``float32 sigmoid(logit) >= τ``, the behaviour of a plain
float32 implementation (and presumably the paper's): float32 rounds the sigmoid to 1.0 for logits
above ~16.6, so τ = 1.0 then admits the types the net is *extremely* confident about, a set that
grows with training length and shrinks with weight decay, i.e. a saturation artefact rather than
a calibrated probability. Both modes are deterministic; `saturation_logit` gives the float32 cutoff.
Measured with `ragrasp.studies.das_validate` (validation split of training objects): on the gai run and on
a synthetic ledger at our success level, float32 τ = 1.0 equals head 2 after the profiles' schedule
and after 4x that schedule without weight decay, for relative and for binary (``relative_threshold``)
targets; only 20 000 iterations at constant lr without weight decay (synthetic, binary targets)
pushed held-out logits to ~90, and float32 τ = 1.0 then admitted 2.1-2.4 types per object instead
of 2.0 at similar expected success, i.e. the paper's τ = 1.0 behaviour appears with training length
(``python -m ragrasp.studies.das_validate --synthetic 0.35 --out DIR --set max_iter=20000 lr_min=0.001
weight_decay=0 --variants relative_threshold0.8 relative_threshold0.5``).

Every selector maps (test_features (m, F), s_retrieved (m, T), n_grasps, seed[, scene_ids]) to
(m, n_grasps) int64 taxonomy type ids. Random draws use ``default_rng([seed, key])`` per scene, the
key being a CRC of the scene id when given (results then do not depend on batch order), else the
row number.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
import torch

from ragrasp.das.data import SuccessTable, retrieved_rates
from ragrasp.das.model import TypeSelectorNet
from ragrasp.retrieval.index import RetrievalIndex

__all__ = [
    "DasSelector",
    "OracleSelector",
    "RandomSelector",
    "SingleLabelSelector",
    "TABLE2_TAUS",
    "TauMode",
    "TypeSelector",
    "candidate_mask",
    "retrieved_inputs",
    "saturation_logit",
    "select_types",
    "standard_selectors",
]

TauMode = Literal["exact", "float32"]


class TypeSelector(Protocol):
    """Anything that picks a grasp type per grasp to generate."""

    name: str
    type_ids: tuple[int, ...]

    def select(self, test_features: np.ndarray, s_retrieved: np.ndarray | None, n_grasps: int, seed: int,
               scene_ids: Sequence[str] | None = None) -> np.ndarray: ...  # fmt: skip


def saturation_logit() -> float:
    """The smallest float32 logit whose float32 sigmoid is exactly 1.0 (about 16.6)."""
    lo, hi = 0.0, 100.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if float(torch.sigmoid(torch.tensor(mid, dtype=torch.float32))) >= 1.0:
            hi = mid
        else:
            lo = mid
    return float(np.float32(hi))


def candidate_mask(multi_logits: np.ndarray, tau: float, mode: TauMode = "exact") -> np.ndarray:
    """(m, T) bool: head-1 probability >= τ (see the module docstring for the two modes)."""
    z = np.asarray(multi_logits)
    if mode == "exact":
        if tau >= 1.0:
            return np.zeros(z.shape, bool)
        if tau <= 0.0:
            return np.ones(z.shape, bool)
        return z.astype(np.float64) >= math.log(tau) - math.log1p(-tau)
    if mode == "float32":
        p = torch.sigmoid(torch.as_tensor(z, dtype=torch.float32)).numpy()
        return p.astype(np.float64) >= tau
    raise ValueError(f"tau mode must be 'exact' or 'float32', got {mode!r}")


def _keys(m: int, scene_ids: Sequence[str] | None) -> list[int]:
    if scene_ids is None:
        return list(range(m))
    if len(scene_ids) != m:
        raise ValueError(f"{len(scene_ids)} scene ids for {m} test scenes")
    return [zlib.crc32(str(s).encode()) for s in scene_ids]


def _check_inputs(features: np.ndarray, s: np.ndarray | None, n_grasps: int, t: int | None) -> tuple[np.ndarray, np.ndarray | None]:
    f = np.asarray(features)
    if f.ndim != 2:
        raise ValueError(f"test_features must be (m, F), got shape {f.shape}")
    if not np.isfinite(f).all():
        raise ValueError(f"test_features contain NaN or inf (row {int(np.argmax(~np.isfinite(f).all(1)))})")
    if n_grasps < 1:
        raise ValueError(f"n_grasps must be >= 1, got {n_grasps}")
    if s is not None and t is not None:
        s = np.asarray(s)
        if s.shape != (len(f), t):
            raise ValueError(f"s_retrieved must be ({len(f)}, {t}), got {s.shape}")
    return f, s


def _draw(cands: list[np.ndarray], n_grasps: int, seed: int, keys: list[int]) -> list[np.ndarray]:
    out = []
    for c, key in zip(cands, keys):
        rng = np.random.default_rng([int(seed), int(key)])
        out.append(c[rng.integers(len(c), size=n_grasps)])
    return out


def retrieved_inputs(net: TypeSelectorNet, index: RetrievalIndex, table: SuccessTable, test_features: np.ndarray,
                     exclude_objects: Sequence[Sequence[str]] | None = None) -> np.ndarray:  # fmt: skip
    """s^retr (m, T) for test scenes, retrieved exactly as the net was trained (its k and weighting),
    on its type axis: a ledger whose types differ from ``net.type_ids`` is refused, not realigned."""
    if tuple(table.type_ids) != tuple(net.type_ids):
        raise ValueError(f"ledger type axis {table.type_ids} differs from the selector's {net.type_ids}; "
                         "build the SuccessTable with type_ids=net.type_ids")  # fmt: skip
    s, _, _ = retrieved_rates(index, table, test_features, k=net.cfg.k_retrieved, weighting=net.cfg.weighting,
                              exclude_objects=exclude_objects)  # fmt: skip
    return s


def select_types(
    selector: TypeSelectorNet,
    test_features: np.ndarray,
    s_retrieved: np.ndarray,
    n_grasps: int,
    tau: float,
    seed: int,
    *,
    mode: TauMode = "exact",
    scene_ids: Sequence[str] | None = None,
) -> np.ndarray:
    """(m, n_grasps) type ids by the DAS rule (head 1 >= τ, uniform per grasp; else head-2 argmax)."""
    if not selector.uses_rates:
        raise ValueError("select_types needs a DAS selector (kind 'das'); a 'single' one has no head 1")
    f, s = _check_inputs(test_features, s_retrieved, n_grasps, selector.n_types)
    multi, single = selector.logits(f, s)
    cand = candidate_mask(multi, tau, mode)
    ids = np.asarray(selector.type_ids, dtype=np.int64)
    fallback = single.argmax(axis=1)
    cols = [np.flatnonzero(c) if c.any() else np.array([fallback[i]]) for i, c in enumerate(cand)]
    picks = _draw(cols, n_grasps, seed, _keys(len(f), scene_ids))
    return ids[np.stack(picks)] if len(picks) else np.zeros((0, n_grasps), np.int64)


@dataclass
class DasSelector:
    """DAS at a fixed τ (the lead sweeps τ by building one per value)."""

    net: TypeSelectorNet
    tau: float
    mode: TauMode = "exact"
    name: str = ""

    def __post_init__(self) -> None:
        self.type_ids = self.net.type_ids
        self.name = self.name or f"das_tau{self.tau:g}"

    def select(self, test_features, s_retrieved, n_grasps, seed, scene_ids=None) -> np.ndarray:
        return select_types(self.net, test_features, s_retrieved, n_grasps, self.tau, seed, mode=self.mode,
                            scene_ids=scene_ids)  # fmt: skip


@dataclass
class SingleLabelSelector:
    """Head-2 argmax, one type per scene: the Dexonomy-style classifier (kind 'single', input f only)
    or the single-label head of a DAS net (then identical to DAS at τ = 1.1)."""

    net: TypeSelectorNet
    name: str = "single"

    def __post_init__(self) -> None:
        self.type_ids = self.net.type_ids

    def select(self, test_features, s_retrieved, n_grasps, seed, scene_ids=None) -> np.ndarray:
        f, s = _check_inputs(test_features, s_retrieved if self.net.uses_rates else None, n_grasps, self.net.n_types)
        _, single = self.net.logits(f, s)
        ids = np.asarray(self.type_ids, dtype=np.int64)
        return np.repeat(ids[single.argmax(axis=1)][:, None], n_grasps, axis=1)


@dataclass
class RandomSelector:
    """A uniform random type per grasp among the training types."""

    type_ids: tuple[int, ...]
    name: str = "random"

    def select(self, test_features, s_retrieved, n_grasps, seed, scene_ids=None) -> np.ndarray:
        f, _ = _check_inputs(test_features, None, n_grasps, None)
        ids = np.asarray(self.type_ids, dtype=np.int64)
        picks = _draw([ids] * len(f), n_grasps, seed, _keys(len(f), scene_ids))
        return np.stack(picks) if picks else np.zeros((0, n_grasps), np.int64)


@dataclass
class OracleSelector:
    """The type with the highest *observed* success rate for each test scene (ties: lowest id).

    table: per-scene counts of the test scenes (same schema as the Stage I ledger); needs scene_ids."""

    table: SuccessTable
    name: str = "oracle"

    def __post_init__(self) -> None:
        self.type_ids = self.table.type_ids

    def select(self, test_features, s_retrieved, n_grasps, seed, scene_ids=None) -> np.ndarray:
        f, _ = _check_inputs(test_features, None, n_grasps, None)
        if scene_ids is None or len(scene_ids) != len(f):
            raise ValueError("OracleSelector.select needs scene_ids, one per test scene")
        rates = self.table.rates[self.table.rows(scene_ids, where="oracle success table")]
        empty = np.flatnonzero(~np.isfinite(rates).any(axis=1))
        if len(empty):
            raise ValueError(f"oracle success table: scene {scene_ids[empty[0]]!r} has no evaluated type")
        best = np.nanargmax(rates, axis=1)
        ids = np.asarray(self.type_ids, dtype=np.int64)
        return np.repeat(ids[best][:, None], n_grasps, axis=1)


#: The τ values of the issue's Table 2 / Fig. 6 sweep.
TABLE2_TAUS: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1)


def standard_selectors(das: TypeSelectorNet, single: TypeSelectorNet, oracle_table: SuccessTable | None = None, *,
                       taus: Sequence[float] = TABLE2_TAUS, mode: TauMode = "exact") -> dict[str, TypeSelector]:  # fmt: skip
    """Table 2's rows by name: 'single', 'random' (over the DAS training types), 'oracle' (when a
    per-test-scene success table is given) and 'das_tau<τ>' for every τ."""
    if single.uses_rates:
        raise ValueError("the single-label baseline must be a kind 'single' selector (global feature only)")
    if tuple(single.type_ids) != tuple(das.type_ids):
        raise ValueError(f"single-label types {single.type_ids} differ from the DAS types {das.type_ids}")
    out: dict[str, TypeSelector] = {"single": SingleLabelSelector(single), "random": RandomSelector(das.type_ids)}
    if oracle_table is not None:
        out["oracle"] = OracleSelector(oracle_table)
    for tau in taus:
        sel = DasSelector(das, float(tau), mode)
        out[sel.name] = sel
    return out
