"""A real (small) trained GAI run in the pipeline's layout, built in tmp for the `ragrasp grasp` tests."""

from __future__ import annotations

import pyarrow as pa
import pyarrow.parquet as pq
import torch

from ragrasp.das import SelectorConfig, SuccessTable, train_selector
from ragrasp.das.data import LEDGER_SCHEMA
from ragrasp.gai.conditioning import model_and_clouds, scene_features
from ragrasp.models.checkpoints import save_completion_checkpoint
from ragrasp.models.nets.completion import CompletionConfig, CompletionNet
from ragrasp.models.sampling import parse_scene_id
from ragrasp.models.train_config import TrainConfig
from ragrasp.models.training import train_model
from ragrasp.retrieval.index import RetrievalIndex
from ragrasp.testing.fixtures import synthetic_fixture

SMALL = {"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
         "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                     "sa2_widths": (16,), "global_widths": (16,)}}  # fmt: skip
TYPES = (1, 2)


def build_run(storage, name: str, das: bool) -> None:
    """A trained GAI run in the pipeline's layout: +Comp nflow (completion attached), index, D^succ
    (the synthetic store's valid grasps, so retrieval has successes), ledger, optionally DAS."""
    run = storage / "runs" / name
    scenes = synthetic_fixture(run / "gai" / "dsucc", storage / "pointclouds", n_objects=4, type_ids=TYPES,
                               grasps_per_type=4, n_views=2, n_points_view=256)  # fmt: skip
    torch.manual_seed(0)
    comp = save_completion_checkpoint(run / "models" / "completion" / "completion.pt",
                                      CompletionNet(CompletionConfig(n_coarse=32, fold_grid=2, feat_dim=32, fold_dim=8)))  # fmt: skip
    cfg = TrainConfig.preset_config("tiny", model=SMALL, batch_size=8, n_points=64, max_iter=4, ckpt_every=100,
                                    val_batches=0, completion_checkpoint=str(comp))  # fmt: skip
    out = run / "models" / "nflow_comp" / ("data-0123456789abcdef" if das else "")  # both layouts of the pipeline
    ckpt = train_model(cfg, run / "gai" / "dsucc", storage / "pointclouds", out,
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


def write_stage3_samples(storage, name: str, n_retr: int, fill: str = "jitter", jitter: float = 0.25) -> None:
    """Stage III's GAI samples store of the run (``gai/samples_gai``), written by the pipeline's own writer
    (`gai_sample_to_store`, as `tasks.gai.gai_sample_task` calls it) for one scene x type: its shard
    records the settings the run was sampled with, which `ragrasp grasp` reads back."""
    from ragrasp.gai.retrieve import GraspBank
    from ragrasp.gai.sampler import gai_sample_to_store
    from ragrasp.inference.runs import comp_checkpoint

    run = storage / "runs" / name
    net, tag, clouds = model_and_clouds(comp_checkpoint(run), storage / "pointclouds")
    index = RetrievalIndex.load(run / "gai" / "index")
    sid = index.scene_ids[0]
    gai_sample_to_store(net, tag, clouds, GraspBank(run / "gai" / "dsucc", index),
                        {sid: scene_features(net, clouds, [sid])[0]}, [TYPES[0]], run / "gai" / "samples_gai",
                        n=20, keep=2, n_retr=n_retr, fill=fill, jitter=jitter, source_name="dsucc", overwrite=True)  # fmt: skip
