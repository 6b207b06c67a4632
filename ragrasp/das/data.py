"""DAS training data: per-type success tables from the Stage I ledger, and leave-self-out retrieval.

One training row per training scene i (object x scale) of the retrieval index:
``x_i = [f_i, s_i^retr]`` where ``f_i`` is the scene's global feature and ``s_i^retr`` (T,) the
per-type success rates retrieved from its nearest *other* training objects, and the targets come
from scene i's own ledger rates. Excluding every scale of i's own object is what makes training see
what inference sees: a held-out test object is never in the index, so its retrieved rates always
come from another object.

Decisions (documented here because the paper leaves them open, spec ragrasp_method.md):

* **Several retrieved objects** (``k``, default 1 = the paper's single retrieved object): the
  nearest scene of each of the ``k`` nearest distinct objects (ranking order, so one object cannot
  fill several slots with its scales), combined per type by a weighted mean, weights ``1/d``
  (squared-L2 distance, floored at 1e-12) or uniform.
* **NaN rates** (a type never evaluated for a scene, ``n_evaluated == 0``): in a retrieved vector
  the mean runs over the neighbours that did evaluate the type (weights renormalised) and stays NaN
  when none did; the selector fills what is still NaN with its stored per-type prior (the mean own
  rate over its training scenes), so inference and training treat a gap identically. In targets a
  NaN rate is masked out of the head-1 loss and out of the head-2 argmax. Neighbour candidates are
  the index scenes that evaluated at least one type.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ragrasp.dataset.schema import TYPE_NAMES
from ragrasp.retrieval.index import RetrievalIndex

__all__ = [
    "LEDGER_SCHEMA",
    "DasTrainingData",
    "SuccessTable",
    "Weighting",
    "build_training_data",
    "retrieved_rates",
]

#: Stage I attempt ledger (notes/contracts.md): one row per training scene x grasp type.
LEDGER_SCHEMA: dict[str, pa.DataType] = {
    "scene_id": pa.string(), "object_id": pa.string(), "scale": pa.float64(), "type_id": pa.int64(),
    "n_generated": pa.int64(), "n_evaluated": pa.int64(), "n_success": pa.int64(),
}  # fmt: skip

Weighting = Literal["inverse_distance", "uniform"]


@dataclass(frozen=True)
class SuccessTable:
    """Per-scene x per-type evaluated / successful counts (dense, types sorted ascending).

    ``rates`` is n_success / n_evaluated with NaN where a type was never evaluated for a scene."""

    scene_ids: tuple[str, ...]
    object_ids: tuple[str, ...]
    type_ids: tuple[int, ...]
    n_evaluated: np.ndarray  # (n, T) int64
    n_success: np.ndarray  # (n, T) int64

    def __post_init__(self) -> None:
        n, t = len(self.scene_ids), len(self.type_ids)
        for name in ("n_evaluated", "n_success"):
            arr = np.asarray(getattr(self, name), dtype=np.int64)
            if arr.shape != (n, t):
                raise ValueError(f"SuccessTable.{name}: shape {arr.shape}, expected ({n}, {t})")
            object.__setattr__(self, name, arr)
        if len(self.object_ids) != n:
            raise ValueError(f"SuccessTable: {len(self.object_ids)} object ids for {n} scenes")
        if list(self.type_ids) != sorted(set(self.type_ids)):
            raise ValueError(f"SuccessTable.type_ids must be unique and ascending, got {self.type_ids}")
        if len(set(self.scene_ids)) != n:
            raise ValueError("SuccessTable: duplicate scene ids")
        object.__setattr__(self, "_row", {s: i for i, s in enumerate(self.scene_ids)})

    @property
    def rates(self) -> np.ndarray:
        """(n, T) float64 success rates, NaN where n_evaluated == 0."""
        with np.errstate(invalid="ignore", divide="ignore"):
            r = self.n_success / self.n_evaluated.astype(np.float64)
        r[self.n_evaluated == 0] = np.nan
        return r

    def rows(self, scene_ids: Iterable[str], where: str = "success table") -> np.ndarray:
        """Row indices of ``scene_ids``; KeyError naming the first unknown scene."""
        row: dict[str, int] = self._row  # type: ignore[attr-defined]
        out = []
        for s in scene_ids:
            if s not in row:
                raise KeyError(f"{where}: scene {s!r} has no ledger rows ({len(row)} scenes known)")
            out.append(row[s])
        return np.asarray(out, dtype=np.int64)

    @classmethod
    def from_ledger(cls, ledger: pa.Table | str | os.PathLike, type_ids: Sequence[int] | None = None) -> "SuccessTable":
        """Validate a ledger (table or Parquet path) against `LEDGER_SCHEMA` and pivot it.

        type_ids: the type axis (default: every type in the ledger). Types of the ledger outside it
        are an error; types in it that a scene lacks become n_evaluated = 0 (NaN rate)."""
        where = "ledger"
        if not isinstance(ledger, pa.Table):
            where = str(ledger)
            try:
                ledger = pq.ParquetFile(ledger).read()  # one file; read_table would import pyarrow.dataset
            except FileNotFoundError:
                raise FileNotFoundError(f"Stage I ledger {where} does not exist") from None
        missing = [c for c in LEDGER_SCHEMA if c not in ledger.column_names]
        if missing:
            raise ValueError(f"{where}: missing ledger column(s) {missing}; expected {list(LEDGER_SCHEMA)}")
        cols = {}
        for name, dtype in LEDGER_SCHEMA.items():
            col = ledger.column(name)
            ok = col.type == dtype or (pa.types.is_integer(col.type) and pa.types.is_integer(dtype)) or (
                pa.types.is_large_string(col.type) and dtype == pa.string()) or (
                pa.types.is_floating(col.type) and pa.types.is_floating(dtype))  # fmt: skip
            if not ok:
                raise ValueError(f"{where}: column {name!r} has type {col.type}, expected {dtype}")
            if col.null_count:
                raise ValueError(f"{where}: column {name!r} has {col.null_count} null value(s)")
            cols[name] = np.asarray(col.to_pylist(), dtype=object) if dtype == pa.string() else col.to_numpy()
        scene, obj, tid = cols["scene_id"], cols["object_id"], cols["type_id"].astype(np.int64)
        gen, ev, ok = (cols[c].astype(np.int64) for c in ("n_generated", "n_evaluated", "n_success"))
        if len(scene) == 0:
            raise ValueError(f"{where}: the ledger has no rows")
        bad = np.flatnonzero(~np.isin(tid, list(TYPE_NAMES)))
        if len(bad):
            raise ValueError(f"{where}: row {bad[0]} (scene {scene[bad[0]]!r}) has type_id {tid[bad[0]]}, "
                             f"expected a taxonomy id 1-{max(TYPE_NAMES)}")  # fmt: skip
        bad = np.flatnonzero((ok < 0) | (ok > ev) | (ev < 0))
        if len(bad):
            i = bad[0]
            raise ValueError(f"{where}: row {i} (scene {scene[i]!r}, type {tid[i]}) needs 0 <= n_success <= "
                             f"n_evaluated, got n_success={ok[i]}, n_evaluated={ev[i]}")  # fmt: skip
        bad = np.flatnonzero(ev > gen)
        if len(bad):
            i = bad[0]
            raise ValueError(f"{where}: row {i} (scene {scene[i]!r}, type {tid[i]}) has n_evaluated={ev[i]} > "
                             f"n_generated={gen[i]}")  # fmt: skip
        bad = [i for i, (s, o) in enumerate(zip(scene, obj)) if s.split("/")[0] != o]
        if bad:
            raise ValueError(f"{where}: row {bad[0]} has scene_id {scene[bad[0]]!r} but object_id {obj[bad[0]]!r} "
                             "(expected '<object_id>/scaleSSS')")  # fmt: skip
        axis = tuple(sorted({int(t) for t in tid})) if type_ids is None else tuple(int(t) for t in type_ids)
        outside = sorted(set(tid.tolist()) - set(axis))
        if outside:
            raise ValueError(f"{where}: type ids {outside} are not in the type axis {axis}")
        scenes = sorted(set(scene.tolist()))
        srow = {s: i for i, s in enumerate(scenes)}
        tcol = {t: j for j, t in enumerate(axis)}
        n_ev = np.zeros((len(scenes), len(axis)), np.int64)
        n_ok = np.zeros_like(n_ev)
        seen = np.zeros_like(n_ev, dtype=bool)
        objects = [""] * len(scenes)
        for k in range(len(scene)):
            i, j = srow[scene[k]], tcol[int(tid[k])]
            if seen[i, j]:
                raise ValueError(f"{where}: duplicate row for scene {scene[k]!r}, type {tid[k]}")
            seen[i, j] = True
            n_ev[i, j], n_ok[i, j] = ev[k], ok[k]
            objects[i] = str(obj[k])
        return cls(tuple(scenes), tuple(objects), axis, n_ev, n_ok)


@dataclass(frozen=True)
class DasTrainingData:
    """One row per training scene (the index's order, restricted to scenes with >= 1 evaluated type).

    features (n, F) float32; s_retrieved (n, T) float64 (NaN: no neighbour evaluated the type);
    rates (n, T) the scene's own rates (NaN: not evaluated); neighbours (n, k) index rows of the
    retrieved scenes (-1 when fewer than k other objects exist) and their squared distances."""

    scene_ids: tuple[str, ...]
    object_ids: tuple[str, ...]
    type_ids: tuple[int, ...]
    features: np.ndarray
    s_retrieved: np.ndarray
    rates: np.ndarray
    neighbours: np.ndarray
    neighbour_distances: np.ndarray

    def __len__(self) -> int:
        return len(self.scene_ids)

    def fingerprint(self) -> str:
        """Content hash: a checkpoint trained on other data refuses to resume."""
        h = hashlib.sha256()
        h.update("\n".join(self.scene_ids).encode())
        h.update(repr(self.type_ids).encode())
        for arr in (self.features, self.s_retrieved, self.rates):
            h.update(np.ascontiguousarray(arr).tobytes())
        return h.hexdigest()[:16]


def _neighbour_rows(index: RetrievalIndex, query: np.ndarray, usable: np.ndarray, exclude: Iterable[str],
                    k: int) -> list[int]:  # fmt: skip
    """Nearest usable scene of each of the k nearest distinct objects, not of an excluded object."""
    picked: list[int] = []
    objects: set[str] = set()
    for r in index.ranking(query, exclude_objects=exclude):
        if not usable[r] or index.object_ids[r] in objects:
            continue
        picked.append(int(r))
        objects.add(index.object_ids[r])
        if len(picked) == k:
            break
    return picked


def retrieved_rates(
    index: RetrievalIndex,
    table: SuccessTable,
    queries: np.ndarray,
    *,
    k: int = 1,
    weighting: Weighting = "inverse_distance",
    exclude_objects: Sequence[Iterable[str]] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """s^retr for each query feature (m, F): ((m, T) rates, (m, k) neighbour rows, (m, k) distances).

    For test scenes pass no ``exclude_objects`` (they are not in the index); for training scenes
    pass each scene's own object (leave-self-out). Every index scene must have ledger rows."""
    if k < 1:
        raise ValueError(f"k (retrieved objects) must be >= 1, got {k}")
    if weighting not in ("inverse_distance", "uniform"):
        raise ValueError(f"weighting must be 'inverse_distance' or 'uniform', got {weighting!r}")
    q = np.atleast_2d(np.asarray(queries, dtype=np.float32))
    if exclude_objects is not None and len(exclude_objects) != len(q):
        raise ValueError(f"exclude_objects has {len(exclude_objects)} entries for {len(q)} queries")
    rows = table.rows(index.scene_ids, where="retrieval index vs ledger")
    idx_rates = table.rates[rows]  # (n_index, T)
    usable = np.isfinite(idx_rates).any(axis=1)
    t = len(table.type_ids)
    out = np.full((len(q), t), np.nan)
    nb = np.full((len(q), k), -1, np.int64)
    nd = np.full((len(q), k), np.nan)
    for i in range(len(q)):
        picked = _neighbour_rows(index, q[i], usable, () if exclude_objects is None else exclude_objects[i], k)
        if not picked:
            continue
        d = index.distances(q[i])[picked]
        nb[i, : len(picked)], nd[i, : len(picked)] = picked, d
        w = 1.0 / np.maximum(d, 1e-12) if weighting == "inverse_distance" else np.ones(len(picked))
        w = w / w.max()  # the nearest weighs exactly 1, so k = 1 copies its rates bit for bit
        r = idx_rates[picked]  # (p, T)
        fin = np.isfinite(r)
        wsum = (w[:, None] * fin).sum(0)
        num = (w[:, None] * np.where(fin, r, 0.0)).sum(0)
        with np.errstate(invalid="ignore"):
            out[i] = np.where(wsum > 0, num / np.where(wsum > 0, wsum, 1.0), np.nan)
    return out, nb, nd


def build_training_data(index: RetrievalIndex, table: SuccessTable, *, k: int = 1,
                        weighting: Weighting = "inverse_distance") -> DasTrainingData:  # fmt: skip
    """Leave-self-out training rows for every index scene that evaluated at least one type."""
    rows = table.rows(index.scene_ids, where="retrieval index vs ledger")
    rates = table.rates[rows]
    keep = np.flatnonzero(np.isfinite(rates).any(axis=1))
    if len(keep) == 0:
        raise ValueError("no training scene of the index has an evaluated grasp type in the ledger")
    objects = [index.object_ids[i] for i in keep]
    s, nb, nd = retrieved_rates(index, table, index.features[keep], k=k, weighting=weighting,
                                exclude_objects=[(o,) for o in objects])  # fmt: skip
    if (nb[:, 0] < 0).all():
        raise ValueError("leave-self-out retrieval found no other training object: DAS needs >= 2 training objects")
    return DasTrainingData(tuple(index.scene_ids[i] for i in keep), tuple(objects), table.type_ids,
                           index.features[keep].astype(np.float32), s, rates[keep], nb, nd)  # fmt: skip

