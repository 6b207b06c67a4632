"""Stage I+ (the data flywheel, issue #23 item 4), wired: a second round of training and Stage I.

With ``flywheel.enabled``, after round 0's Stage I: the round-1 store Stage 0 ∪ D^succ of the training
scenes (`ragrasp.gai.flywheel.union_store`); the Base nflow and the +Comp nflow trained from scratch on
it with round 0's configs, seed, schedule, split and completion network (so only the data differ);
Base₁ evaluated on the held-out scenes exactly as round 0's Base is (`evaluate-model`); Stage I once
more with the round-1 +Comp model into ``gai/round1/`` (D^succ₁, its ledger, its retrieval index);
and GAI₁, the round-1 +Comp model initialised from D^succ₁ at the profile's Stage III setting,
sampled and evaluated on the held-out scenes like round 0's GAI. `flows.gai.stage3_stage` puts both
rows into Table 4; every step is a cached task keyed on its data (the store's content, the
data-keyed checkpoint folders), so a changed D^succ recomputes round 1 and a rerun resumes.

Why three calls (`start_round1`, `flywheel_stage`, `finish_round1`): the task runner's workers take
submitted work first come, first served, and the chain +Comp₁ training -> Stage I₁ -> GAI₁ is Stage
III's longest. Submitted after round 0's rows (as it was), the +Comp₁ training waited ~10 min for a
worker, and Fig. 5 waited for the whole round (Dec 23 all-types demo run: 70 min for Stage III). So
Stage III submits the +Comp₁ training before anything else, round 0's rows and Fig. 5 fill the other
worker, and the round's held-out rows are collected last.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from prefect.futures import PrefectFuture

from flows.collect import Stage1Outputs, collect_stage, gai_dir, sample_spec
from flows.learning import COMP_METHOD, LearningRun, train_configs
from ragrasp.config import Profile
from ragrasp.gai.ablation import BASE1, GAI1
from ragrasp.gai.flywheel import RoundData
from tasks.bound import stage_tasks
from tasks.gai import flywheel_report_task
from tasks.inputs import TrainData

__all__ = ["Round1", "finish_round1", "flywheel_stage", "round1_dir", "round1_models", "start_round1"]


@dataclass
class Round1:
    """Round 1: its store, the round-1 trainings (futures until `round1_models` resolves them into
    ``checkpoints``), Stage I₁, and the held-out rows (futures until `finish_round1`)."""

    data: RoundData
    training: dict[str, PrefectFuture] = field(default_factory=dict)
    checkpoints: dict[str, Path] = field(default_factory=dict)
    s1: Stage1Outputs | None = None
    pending: dict[str, PrefectFuture] = field(default_factory=dict)
    results: dict[str, Path] = field(default_factory=dict)
    retrieved_fraction: float | None = None
    summary: dict = field(default_factory=dict)


def round1_dir(prof: Profile) -> Path:
    return gai_dir(prof) / "round1"


def start_round1(prof: Profile, run: LearningRun, s1: Stage1Outputs) -> Round1:
    """The round-1 store, and the round-1 +Comp training submitted (it heads Stage III's longest chain:
    call this before submitting anything else)."""
    out, t = round1_dir(prof), stage_tasks(prof.root)
    data = t.flywheel_data(prof.dataset_root, s1.succ_root, run.train_scenes, run.held_out, out / "dataset")
    r1 = Round1(data)
    cfg = train_configs(prof)["nflow"]
    r1.training[COMP_METHOD] = t.train.submit(cfg, _train_data(prof, data), out / "models" / "nflow_comp",
                                              completion=run.completion)  # fmt: skip
    return r1


def _train_data(prof: Profile, data: RoundData) -> TrainData:
    return TrainData(data_key=data.data_key, dataset_root=data.root, pointcloud_root=prof.pointcloud_root,
                     train_scenes=data.train_scenes, val_scenes=data.val_scenes)  # fmt: skip


def round1_models(prof: Profile, run: LearningRun, s1: Stage1Outputs, r1: Round1 | None = None) -> Round1:
    """`start_round1` (unless ``r1`` is its result), the round-1 Base nflow's training, and Stage I₁
    with the round-1 +Comp model (it waits for Stage I₁; no held-out evaluation: the test-set reader
    needs only these)."""
    r1 = r1 or start_round1(prof, run, s1)
    out, t = round1_dir(prof), stage_tasks(prof.root)
    r1.training["nflow"] = t.train.submit(train_configs(prof)["nflow"], _train_data(prof, r1.data),
                                          out / "models" / "nflow")  # fmt: skip
    r1.s1 = collect_stage(prof, r1.training[COMP_METHOD], run.train_scenes, run.types, out, f"{prof.name} round 1")
    r1.checkpoints = {m: r1.training[m].result() for m in ("nflow", COMP_METHOD)}
    return r1


def flywheel_stage(prof: Profile, run: LearningRun, s1: Stage1Outputs, r1: Round1 | None = None) -> Round1:
    """`round1_models`, then Base₁ and GAI₁ submitted on the held-out scenes (the rows
    `flows.gai.stage3_stage` adds to Table 4); `finish_round1` collects them."""
    r1 = round1_models(prof, run, s1, r1)
    out, t, cfg = round1_dir(prof), stage_tasks(prof.root), prof.stage3
    spec = sample_spec(prof, run.held_out, run.types)
    r1.pending[BASE1] = t.evaluate_model.submit(r1.checkpoints["nflow"], spec=spec, mode=prof.learning.mode,
                                                objects_cfg=prof.objects, protocol=prof.evaluation.protocol,
                                                out_dir=out / "models" / "nflow" / "eval", data_key=r1.data.data_key)  # fmt: skip
    r1.pending["gai1_sample"] = t.gai_sample.submit(r1.checkpoints[COMP_METHOD], r1.s1.index,
                                                    bank_root=r1.s1.succ_root, spec=spec, cfg=cfg,
                                                    source_name="dsucc1", out_root=out / "samples_gai")  # fmt: skip
    r1.pending[GAI1] = t.evaluate_samples.submit(r1.pending["gai1_sample"], run.held_out, prof.objects,
                                                 prof.evaluation.protocol, out / "results_gai1.parquet")  # fmt: skip
    return r1


def finish_round1(prof: Profile, s1: Stage1Outputs, r1: Round1) -> Round1:
    """Wait for `flywheel_stage`'s held-out rows; the round's report (data counts, both rounds' Stage I yield)."""
    r1.results = {BASE1: r1.pending[BASE1].result()[1], GAI1: r1.pending[GAI1].result()}
    r1.retrieved_fraction = r1.pending["gai1_sample"].result()[1]
    r1.summary = flywheel_report_task(r1.data, s1.ledger, r1.s1.ledger, round1_dir(prof),
                                      f"{prof.name} flywheel (Stage I+)")  # fmt: skip
    return r1
