"""The training loop's ``on_step`` hook and the progress it feeds (log lines, artifact, summary)."""

from __future__ import annotations

import logging

import pytest
import torch

from tests.test_training import _LineData, _LineFit


def _fit(tmp_path, on_step, stop_after=None):
    from ragrasp.models.fit import FitConfig, fit

    fc = FitConfig(max_iter=20, lr=0.3, lr_min=0.01, ckpt_every=5, init_batch=False, schedule="cosine",
                   save_rng=False, val_every=10, val_batches=1)  # fmt: skip
    torch.manual_seed(0)
    return fit(_LineFit(), _LineData(0), fc, val=_LineData(1), checkpoint_path=tmp_path / "c.pt", on_step=on_step,
               stop_after=stop_after)  # fmt: skip


def test_on_step_sees_every_training_row_once_and_resume_continues(tmp_path):
    seen: list[tuple[dict, int]] = []
    part = _fit(tmp_path, lambda row, n: seen.append((dict(row), n)), stop_after=7)
    assert [r["step"] for r, _ in seen] == list(range(7)) and {n for _, n in seen} == {20}
    assert [r for r, _ in seen] == [h for h in part.history if h["split"] == "train"]  # the train rows, not val
    seen.clear()
    rest = _fit(tmp_path, lambda row, n: seen.append((dict(row), n)))
    assert [r["step"] for r, _ in seen] == list(range(7, 20))  # only this call's steps
    assert [r["loss"] for r, _ in seen] == rest.losses[7:]
    seen.clear()
    _fit(tmp_path, lambda row, n: seen.append(row))  # finished: nothing runs, the hook is never called
    assert seen == []


def test_training_progress_logs_every_tenth_with_eta_and_a_summary(tmp_path, caplog):
    from tasks.progress import TrainingProgress

    progress = TrainingProgress("train test nflow/tiny", artifacts=False)
    with caplog.at_level(logging.INFO, logger="ragrasp.progress"):
        _fit(tmp_path, progress, stop_after=9)
        line = progress.summary()
    lines = [r.getMessage() for r in caplog.records]
    steps = [int(m.split("step ")[1].split("/")[0]) for m in lines if ": step " in m]
    assert steps == [2, 4, 6, 8]  # every 10 % of max_iter = 20 reached in this call
    assert all("/20 (" in m and "loss " in m and "ETA " in m and "elapsed" in m for m in lines[:-1])
    assert line == lines[-1] and "9 steps in" in line and "now 9/20, resumed from 0" in line and "final loss" in line

    again = TrainingProgress("train test nflow/tiny", artifacts=False)
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="ragrasp.progress"):
        _fit(tmp_path, again)
        again.summary()
    lines = [r.getMessage() for r in caplog.records]
    assert [int(m.split("step ")[1].split("/")[0]) for m in lines if ": step " in m] == [10, 12, 14, 16, 18, 20]
    assert "11 steps in" in lines[-1] and "now 20/20, resumed from 9" in lines[-1]
    assert TrainingProgress("t", artifacts=False).summary() == "t: already trained (nothing to run)"


@pytest.mark.slow
def test_train_task_publishes_a_progress_artifact(prefect_harness, tmp_path, torch_one_thread):
    """The real train-model task in a flow: its progress artifact ends at 100 % with the last step."""
    from prefect import flow
    from prefect.artifacts import Artifact

    from ragrasp.models.data import training_cache_key
    from ragrasp.models.train_config import TrainConfig
    from ragrasp.testing.fixtures import synthetic_fixture
    from tasks.bound import stage_tasks
    from tasks.inputs import TrainData
    from tasks.progress import artifact_key

    small = {"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
             "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                         "sa2_widths": (16,), "global_widths": (16,)}}  # fmt: skip
    cfg = TrainConfig.preset_config("tiny", model=small, batch_size=8, n_points=64, max_iter=10, ckpt_every=100,
                                    val_batches=0)  # fmt: skip
    ds, pc = tmp_path / "ds", tmp_path / "pc"
    scenes = synthetic_fixture(ds, pc, n_objects=3, grasps_per_type=4, n_views=2, n_points_view=128)
    data = TrainData(data_key=training_cache_key(cfg, ds, scenes), dataset_root=ds, pointcloud_root=pc,
                     train_scenes=tuple(scenes))  # fmt: skip

    @flow(name="train-progress-check")
    def run():
        return stage_tasks(tmp_path / "storage").train(cfg, data, tmp_path / "models" / "nflow")

    assert run().exists()
    key = artifact_key(f"train nflow nflow/tiny {cfg.version_hash()[:8]}") + "-progress"
    art = Artifact.get(key)
    assert art is not None and float(art.data) == 100.0 and "step 10/10" in art.description and "ETA" in art.description
