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
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from flows.collect import Stage1Outputs, collect_stage, gai_dir, sample_spec
from flows.learning import COMP_METHOD, LearningRun, train_configs
from ragrasp.config import Profile
from ragrasp.gai.ablation import BASE1, GAI1
from ragrasp.gai.flywheel import RoundData
from tasks.bound import stage_tasks
from tasks.gai import flywheel_report_task
from tasks.inputs import TrainData

__all__ = ["Round1", "flywheel_stage", "round1_dir", "round1_models"]


@dataclass
class Round1:
    """Round 1's outputs: its store, checkpoints ("nflow", +Comp), Stage I₁, held-out results per row."""

    data: RoundData
    checkpoints: dict[str, Path]
    s1: Stage1Outputs
    results: dict[str, Path] = field(default_factory=dict)
    retrieved_fraction: float | None = None
    summary: dict = field(default_factory=dict)


def round1_dir(prof: Profile) -> Path:
    return gai_dir(prof) / "round1"


def round1_models(prof: Profile, run: LearningRun, s1: Stage1Outputs) -> Round1:
    """The round-1 store, the two round-1 nflows and Stage I₁ (no held-out evaluation: the test-set
    reader needs only these)."""
    out, t = round1_dir(prof), stage_tasks(prof.root)
    data = t.flywheel_data(prof.dataset_root, s1.succ_root, run.train_scenes, run.held_out, out / "dataset")
    train_data = TrainData(data_key=data.data_key, dataset_root=data.root, pointcloud_root=prof.pointcloud_root,
                           train_scenes=data.train_scenes, val_scenes=data.val_scenes)  # fmt: skip
    cfg = train_configs(prof)["nflow"]
    ckpts = {"nflow": t.train.submit(cfg, train_data, out / "models" / "nflow"),
             COMP_METHOD: t.train.submit(cfg, train_data, out / "models" / "nflow_comp", completion=run.completion)}  # fmt: skip
    s1b = collect_stage(prof, ckpts[COMP_METHOD], run.train_scenes, run.types, out, f"{prof.name} round 1")
    return Round1(data, {m: f.result() for m, f in ckpts.items()}, s1b)


def flywheel_stage(prof: Profile, run: LearningRun, s1: Stage1Outputs) -> Round1:
    """`round1_models`, then Base₁ and GAI₁ on the held-out scenes (the rows `flows.gai.stage3_stage`
    adds to Table 4) and the round's report (data counts, Stage I yield of both rounds)."""
    r1 = round1_models(prof, run, s1)
    out, t, cfg = round1_dir(prof), stage_tasks(prof.root), prof.stage3
    spec = sample_spec(prof, run.held_out, run.types)
    base1 = t.evaluate_model.submit(r1.checkpoints["nflow"], spec=spec, mode=prof.learning.mode, objects_cfg=prof.objects,
                                    protocol=prof.evaluation.protocol, out_dir=out / "models" / "nflow" / "eval",
                                    data_key=r1.data.data_key)  # fmt: skip
    gai1 = t.gai_sample.submit(r1.checkpoints[COMP_METHOD], r1.s1.index, bank_root=r1.s1.succ_root, spec=spec, cfg=cfg,
                               source_name="dsucc1", out_root=out / "samples_gai")  # fmt: skip
    gai1_eval = t.evaluate_samples.submit(gai1, run.held_out, prof.objects, prof.evaluation.protocol,
                                          out / "results_gai1.parquet")  # fmt: skip
    r1.results = {BASE1: base1.result()[1], GAI1: gai1_eval.result()}
    r1.retrieved_fraction = gai1.result()[1]
    r1.summary = flywheel_report_task(r1.data, s1.ledger, r1.s1.ledger, out, f"{prof.name} flywheel (Stage I+)")
    return r1
