"""Stage 0 -> the dataset store: one shard per synthesized scene (source 'synth')."""

from __future__ import annotations

import numpy as np

from ragrasp.dataset.shard import ShardData, make_shard
from ragrasp.objects.asset import ObjectAsset
from ragrasp.synthesis.synthesizer import SynthesisResult


def result_to_shard(result: SynthesisResult, asset: ObjectAsset) -> ShardData:
    """Validated grasps with their evaluator metrics, plus every rejected attempt with stage/reason."""
    g = result.grasps
    rejected = [
        {"record_id": f"{r['scene_id']}/t{r['type_id']}/a{r['attempt']}", "type_id": int(r["type_id"]),
         "stage": r["stage"], "reason": r["reason"]}
        for r in result.rejections.to_pylist()
    ]  # fmt: skip
    metrics = result.metrics.drop_columns([c for c in ("type_id",) if c in result.metrics.column_names])
    return make_shard(
        asset.object_id, asset.scale, g.pregrasp, g.grasp, g.squeeze, np.asarray(result.type_ids, dtype=np.int16),
        source="synth", record_id=g.record_ids, evaluation=metrics if len(g) else None, rejected=rejected,
        attrs={"attempts": {str(k): int(v) for k, v in result.attempts.items()},
               "passed": {str(k): {s: int(n) for s, n in v.items()} for k, v in result.passed.items()}},
    )  # fmt: skip
