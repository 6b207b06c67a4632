"""Execution: the runner a profile selects, fan-out progress, and a real local Dask cluster
(`distributed` scheduler + two worker processes) giving results identical to the process pool for
the pipeline's evaluation and Stage I fan-outs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
import yaml

from ragrasp.config import load_profile

pytestmark = pytest.mark.usefixtures("torch_one_thread")
distributed = pytest.importorskip("distributed")
prefect_dask = pytest.importorskip("prefect_dask")


def _profile(tmp_path: Path, name: str, **execution) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({
        "name": name, "storage_root": str(tmp_path / name / "storage"),
        "objects": {"source": "procedural", "n_objects": 2, "seed": 0, "kinds": ["box", "cylinder"], "scales": [0.06]},
        "perception": {"n_views": 2, "n_points": 512, "backend": "multiray"},
        "builtin_grasps": {"per_scene": 3, "seed": 0}, "evaluation": {"workers": 2, "grasps_per_task": 2},
        "stage1": {"n_pred": 2, "candidates_factor": 2}, "execution": execution,
    }))  # fmt: skip
    return path


def test_runner_follows_the_profile_and_never_changes_cache_keys(tmp_path):
    from prefect.task_runners import ProcessPoolTaskRunner
    from prefect_dask import DaskTaskRunner

    from flows.runners import task_runner

    proc = load_profile(_profile(tmp_path, "p"))
    dask = load_profile(_profile(tmp_path, "p2", runner="dask", workers=3))
    assert isinstance(task_runner(proc), ProcessPoolTaskRunner) and proc.execution.runner == "process"
    local = task_runner(dask)
    assert isinstance(local, DaskTaskRunner) and local.cluster_kwargs["n_workers"] == 3
    remote = task_runner(proc, dask_address="tcp://10.0.0.1:8786")
    assert isinstance(remote, DaskTaskRunner) and remote.address == "tcp://10.0.0.1:8786"
    same = load_profile(_profile(tmp_path, "p"), {"execution": {"runner": "dask"}})
    assert same.version_hash() == proc.version_hash()  # where tasks run is not part of any cache key
    from ragrasp.errors import ConfigError

    with pytest.raises(ConfigError, match="runner"):
        load_profile(_profile(tmp_path, "p3", runner="spark"))


def test_gather_reports_progress_and_a_summary(prefect_harness, capsys):
    from prefect import flow, task
    from prefect.artifacts import Artifact

    from flows.progress import gather

    @task
    def square(x: int) -> int:
        return x * x

    @flow
    def fan_out() -> list[int]:
        return gather([square.submit(i) for i in range(5)], "test fan out", unit="items")

    assert fan_out() == [0, 1, 4, 9, 16]
    art = Artifact.get("test-fan-out-progress")
    assert art is not None and float(art.data) == 100.0 and "5/5 items" in art.description and "ETA" in art.description
    assert "test fan out: 5 items done in" in capsys.readouterr().out


@pytest.fixture(scope="module")
def comp_checkpoint(tmp_path_factory):
    """A small +Comp nflow (completion attached), trained briefly on a synthetic store."""
    from ragrasp.models.checkpoints import save_completion_checkpoint
    from ragrasp.models.nets.completion import CompletionConfig, CompletionNet
    from ragrasp.models.train_config import TrainConfig
    from ragrasp.models.training import train_model
    from ragrasp.testing.fixtures import synthetic_fixture

    root = tmp_path_factory.mktemp("ckpt")
    scenes = synthetic_fixture(root / "ds", root / "pc", n_objects=3, grasps_per_type=4, n_views=2, n_points_view=128)
    torch.manual_seed(0)
    comp = save_completion_checkpoint(root / "completion.pt", CompletionNet(CompletionConfig(n_coarse=32, fold_grid=2,
                                                                                              feat_dim=32, fold_dim=8)))  # fmt: skip
    small = {"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
             "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                         "sa2_widths": (16,), "global_widths": (16,)}}  # fmt: skip
    cfg = TrainConfig.preset_config("tiny", model=small, batch_size=8, n_points=64, max_iter=4, ckpt_every=100,
                                    val_batches=0, completion_checkpoint=str(comp))  # fmt: skip
    return train_model(cfg, root / "ds", root / "pc", root / "run", train_scenes=scenes, val_scenes=[], progress=False)


def _run(profile_path: Path, ckpt: Path, dask_address: str | None = None) -> dict:
    """Objects, views and built-in grasps locally, then the evaluation and Stage I fan-outs on the runner."""
    from prefect import flow

    from flows.evaluate import evaluate_stage
    from flows.gai import stage1_stage
    from flows.learning import COMP_METHOD, LearningRun
    from flows.runners import with_runner
    from ragrasp.objects.library import build_object_set
    from ragrasp.perception.store import ensure_views
    from ragrasp.sim.grasp_set import GraspSet, save_grasp_set
    from ragrasp.synthesis.heuristic import power_grasps

    prof = load_profile(profile_path)
    objects = build_object_set(prof.objects)
    for a in objects:
        ensure_views(prof.pointcloud_root, a, n_views=2, n_points=512, seed=0, backend="multiray")
    grasps = save_grasp_set(GraspSet.concatenate([power_grasps(a, 3, seed=k) for k, a in enumerate(objects)]),
                            prof.run_dir / "grasps.parquet")  # fmt: skip

    @flow(name="dask-check")
    def check() -> dict:
        results, _ = evaluate_stage(prof, grasps, prof.run_dir / "evaluation", f"{prof.name} check")
        run = LearningRun(objects.scene_ids, [], [1, 2], "test", checkpoints={COMP_METHOD: Path(ckpt)})
        s1 = stage1_stage(prof, run)
        return {"results": results, "ledger": s1.ledger, "succ": s1.succ_root, "index": s1.index}

    return with_runner(check, prof, dask_address)()


def _shards(root: Path) -> dict:
    from ragrasp.dataset.store import list_shards, read_shard

    if not (root / "shards").exists():
        return {}
    return {s: read_shard(root, s) for s in list_shards(root)}


def test_local_dask_cluster_matches_the_process_pool(prefect_harness, comp_checkpoint, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        assert len(cluster.workers) == 2
        on_dask = _run(_profile(tmp_path, "ondask"), comp_checkpoint, cluster.scheduler_address)
        ran_there = {p.name for p in cluster.scheduler.task_prefixes.values()}
        assert ran_there  # the fan-outs reached this scheduler (a process pool never would)
        with distributed.Client(cluster.scheduler_address) as client:
            ran = client.run(lambda: 1)  # both worker processes are alive and reachable
            assert len(ran) == 2
    on_pool = _run(_profile(tmp_path, "onpool"), comp_checkpoint)
    a, b = pq.read_table(on_dask["results"]), pq.read_table(on_pool["results"])
    assert a.num_rows == b.num_rows == 6
    assert a.drop_columns([]).equals(b)  # every metric and verdict, bit for bit
    la, lb = pq.read_table(on_dask["ledger"]), pq.read_table(on_pool["ledger"])
    assert la.equals(lb) and la.num_rows == 2 * 2 and sum(la.column("n_evaluated").to_pylist()) == 2 * 2 * 2
    np.testing.assert_array_equal(np.load(Path(on_dask["index"]) / "features.npy"),
                                  np.load(Path(on_pool["index"]) / "features.npy"))  # fmt: skip
    sa, sb = _shards(Path(on_dask["succ"])), _shards(Path(on_pool["succ"]))
    assert sa.keys() == sb.keys()
    for sid in sa:
        np.testing.assert_array_equal(sa[sid].squeeze, sb[sid].squeeze)
        np.testing.assert_array_equal(sa[sid].type_id, sb[sid].type_id)
