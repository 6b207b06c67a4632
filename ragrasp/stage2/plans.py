"""Per-scene type plans: which grasp types a selector asks GAI to generate for each test scene.

A selector draws one type per kept grasp (``keep`` = 10 per object, the paper's budget); the plan is
the count per type, {scene id: {type id: kept grasps}}, and GAI gives a type with k kept grasps
k x (n_candidates / keep) candidates, so every selector ranks the same 100 candidates per object.
Selector inputs are exactly those of training: the test scene's global feature from the +Comp
model's encoder on its completed cloud (the retrieval feature) and s^retr, the per-type Stage I
success rates of its nearest training object (`ragrasp.das.retrieved_inputs`).
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np
import pyarrow as pa

from ragrasp.das import SuccessTable

__all__ = ["Plan", "oracle_table", "plan_hash", "plan_of", "plans_from_selections"]

Plan = dict[str, dict[int, int]]


def plans_from_selections(selections: np.ndarray, scene_ids: Sequence[str]) -> Plan:
    """(m, keep) type ids -> {scene id: {type id: count}} (types ascending)."""
    return {sid: dict(sorted(Counter(int(t) for t in row).items())) for sid, row in zip(scene_ids, selections)}


def plan_of(selector, test_features: np.ndarray, s_retrieved: np.ndarray | None, scene_ids: Sequence[str], keep: int,
            seed: int) -> Plan:  # fmt: skip
    """A type selector's plan for ``scene_ids``: its seeded draws of ``keep`` types per scene, counted."""
    return plans_from_selections(selector.select(test_features, s_retrieved, keep, seed, scene_ids=scene_ids), scene_ids)


def plan_hash(plan: Mapping[str, Mapping[int, int]]) -> str:
    """A short content hash: identical plans (e.g. DAS at tau 1.1 and the single-label head) sample once."""
    blob = json.dumps({s: {str(t): int(c) for t, c in sorted(p.items())} for s, p in sorted(plan.items())}).encode()
    return hashlib.sha256(blob).hexdigest()[:12]


def oracle_table(results: pa.Table, type_ids: Sequence[int]) -> SuccessTable:
    """Per test scene x type observed successes from a *type-unconditioned* evaluation of the same
    scenes (every type sampled): the oracle picks each object's best observed type. It reads held-out
    verdicts by definition, so it is an upper bound, never a training input."""
    rows = results.group_by(["scene_id", "object_id", "type_id"]).aggregate([("success", "count"), ("success", "sum")])
    sids = sorted(set(rows.column("scene_id").to_pylist()))
    types = sorted(int(t) for t in type_ids)
    col = {t: i for i, t in enumerate(types)}
    n_eval = np.zeros((len(sids), len(types)), np.int64)
    n_succ = np.zeros_like(n_eval)
    objects = {}
    for r in rows.to_pylist():
        if int(r["type_id"]) in col:
            i, j = sids.index(r["scene_id"]), col[int(r["type_id"])]
            n_eval[i, j], n_succ[i, j] = r["success_count"], int(r["success_sum"])
        objects[r["scene_id"]] = r["object_id"]
    return SuccessTable(tuple(sids), tuple(objects[s] for s in sids), tuple(types), n_eval, n_succ)
