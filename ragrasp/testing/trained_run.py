"""A small *trained* GAI run in the pipeline's layout, built in seconds, for tests of the inference
commands (`ragrasp grasp`, `ragrasp serve`, their benchmark) without running the pipeline.

What it holds: the +Comp nflow (an untrained completion net attached, 4 training steps on the
synthetic store of `ragrasp.testing.fixtures`), the retrieval index, D^succ (that store's valid
grasps, so retrieval finds successes), a Stage I ledger, optionally a DAS selector. Seeded: the same
call builds the same run. Not imported by the library.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["SMALL_MODEL", "TYPES", "build_trained_run"]

SMALL_MODEL = {"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
               "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                           "sa2_widths": (16,), "global_widths": (16,)}}  # fmt: skip
TYPES = (1, 2)


def build_trained_run(storage: str | os.PathLike, name: str, *, das: bool = False) -> Path:
    """Write ``<storage>/runs/<name>`` (and views under ``<storage>/pointclouds``); returns the run dir."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    import torch

    from ragrasp.das import SelectorConfig, SuccessTable, train_selector
    from ragrasp.das.data import LEDGER_SCHEMA
    from ragrasp.gai.conditioning import model_and_clouds, scene_features
    from ragrasp.models.checkpoints import save_completion_checkpoint
    from ragrasp.models.completion import CompletionConfig, CompletionNet
    from ragrasp.models.sampling import parse_scene_id
    from ragrasp.models.training import TrainConfig, train_model
    from ragrasp.retrieval.index import RetrievalIndex
    from ragrasp.testing.fixtures import synthetic_fixture

    storage = Path(storage)
    run = storage / "runs" / name
    scenes = synthetic_fixture(run / "gai" / "dsucc", storage / "pointclouds", n_objects=4, type_ids=TYPES,
                               grasps_per_type=4, n_views=2, n_points_view=256)  # fmt: skip
    torch.manual_seed(0)
    comp = save_completion_checkpoint(run / "models" / "completion" / "completion.pt",
                                      CompletionNet(CompletionConfig(n_coarse=32, fold_grid=2, feat_dim=32, fold_dim=8)))  # fmt: skip
    cfg = TrainConfig.preset_config("tiny", model=SMALL_MODEL, batch_size=8, n_points=64, max_iter=4, ckpt_every=100,
                                    val_batches=0, completion_checkpoint=str(comp))  # fmt: skip
    ckpt = train_model(cfg, run / "gai" / "dsucc", storage / "pointclouds", run / "models" / "nflow_comp",
                       train_scenes=scenes, val_scenes=[], progress=False)  # fmt: skip
    net, _, clouds = model_and_clouds(ckpt, storage / "pointclouds")
    index = RetrievalIndex(tuple(scenes), tuple(parse_scene_id(s)[0] for s in scenes), scene_features(net, clouds, scenes))
    index.save(run / "gai" / "index")
    rows = [{"scene_id": s, "object_id": parse_scene_id(s)[0], "scale": parse_scene_id(s)[1], "type_id": t,
             "n_generated": 4, "n_evaluated": 4, "n_success": (i + t) % 5} for i, s in enumerate(scenes) for t in TYPES]  # fmt: skip
    table = pa.Table.from_pylist(rows, schema=pa.schema(LEDGER_SCHEMA))
    pq.write_table(table, run / "gai" / "stage1_ledger.parquet")
    if das:
        sel = SelectorConfig(hidden=32, head_hidden=16, n_blocks=1, batch_size=4, max_iter=20, val_every=100,
                             ckpt_every=1000, val_fraction=0.25)  # fmt: skip
        train_selector(sel, index, SuccessTable.from_ledger(table), run / "das" / "das")
    return run
