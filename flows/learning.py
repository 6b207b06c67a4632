"""Flow `train-models`: completion on the training split, the profile's models, held-out Table 3.

    python -m flows.learning --profile tiny
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from prefect import flow
from prefect.futures import PrefectFuture, as_completed

from flows.entry import entry_flow, run_cli
from flows.perception import submit_views
from flows.progress import gather
from ragrasp.config import Profile, load_profile
from ragrasp.dataset.store import list_shards
from ragrasp.models.device import resolve_device
from ragrasp.models.train_config import TrainConfig
from tasks.bound import stage_tasks
from tasks.inputs import SampleSpec, TrainData
from tasks.learning import report_table3, split

#: The +Comp model: the nflow trained and sampled on completed clouds (the paper's "Base+Comp").
COMP_METHOD = "nflow+comp"


@dataclass
class LearningRun:
    """What the later stages need from training: the split, the checkpoints and held-out results."""

    train_scenes: list[str]
    held_out: list[str]
    types: list[int]
    data_key: str
    checkpoints: dict[str, Path] = field(default_factory=dict)
    results: dict[str, Path] = field(default_factory=dict)  # per-grasp held-out results per method
    per_type: dict[str, Path] = field(default_factory=dict)  # per-type tables per method (Table 3)
    completion: Path | None = None
    table3: Path | None = None
    evaluations: dict[str, PrefectFuture] = field(default_factory=dict)  # held-out evaluations in flight


def train_configs(prof: Profile) -> dict[str, TrainConfig]:
    """One TrainConfig per method: the profile's preset with its typed ``train_overrides``, on the
    profile's resolved ``learning.device`` (`ragrasp.models.device.resolve_device`)."""
    cfg = prof.learning
    device = resolve_device(cfg.device)
    return {m: TrainConfig.from_overrides(cfg.preset, cfg.train_overrides, m).model_copy(update={"device": device})
            for m in cfg.methods}  # fmt: skip


def training_views(prof: Profile) -> list:
    """The render-views futures of every Stage 0 scene: training's upstream when it runs on its own
    (cached, so nothing is rendered twice; the full pipeline passes the views it already rendered)."""
    return submit_views(prof, list_shards(prof.dataset_root))


def learning_stage(prof: Profile, views: Sequence) -> LearningRun | None:
    """Split by object; train the completion net on the training split, every method (raw views) and,
    with completion, the +Comp nflow; evaluate each on the held-out objects; write Table 3.

    ``views``: the render-views futures (or states) the training reads its clouds from. They are an
    explicit upstream (``wait_for``) of every training task, so the dependency shows in the flow and
    training never renders views itself."""
    run = start_learning(prof, views)
    return finish_learning(prof, run) if run is not None else None


def start_learning(prof: Profile, views: Sequence) -> LearningRun | None:
    """`learning_stage` up to the trained checkpoints: it returns once every model is trained, with
    the held-out evaluations still running (``run.evaluations``), so that work which needs only the
    checkpoints (Stage I) takes the cores they leave free; `finish_learning` collects them. In the
    Dec 23 all-types demo run, the +Comp flow's 9-min held-out evaluation ran alone on one of the two
    cores while Stage I waited for it (issue #23, item 5)."""
    cfg = prof.learning
    configs = train_configs(prof)
    base = next(iter(configs.values()))
    train_scenes, held_out, types, data_key = split(prof.dataset_root, base.held_out_fraction, base.split_seed)
    if not train_scenes or not held_out or not types:
        print(f"learning: skipped (train scenes {len(train_scenes)}, held-out {len(held_out)}, types {types})")
        return None
    run = LearningRun(train_scenes, held_out, types, data_key)
    out = prof.run_dir / "models"
    t = stage_tasks(prof.root)
    upstream = list(views)
    data = TrainData(data_key=data_key, dataset_root=prof.dataset_root, pointcloud_root=prof.pointcloud_root,
                     train_scenes=tuple(train_scenes), val_scenes=tuple(held_out))  # fmt: skip
    completion = None
    if prof.completion.enabled and "nflow" in configs:
        completion = t.train_completion.submit(prof.objects, train_scenes, prof.pointcloud_root, prof.completion,
                                               out / "completion", wait_for=upstream)  # fmt: skip
    ckpts = {m: t.train.submit(c, data, out / m, wait_for=upstream) for m, c in configs.items()}
    modes = {m: cfg.mode for m in configs}
    if completion is not None:
        comp = configs["nflow"].model_copy(update={"threads": cfg.comp_threads})
        ckpts[COMP_METHOD] = t.train.submit(comp, data, out / "nflow_comp", completion=completion, wait_for=upstream)
        modes[COMP_METHOD] = "completion"
    spec = SampleSpec(scene_ids=tuple(held_out), types=tuple(types), pointcloud_root=prof.pointcloud_root,
                      n=cfg.n_candidates, keep=cfg.keep)  # fmt: skip
    # Each model's held-out evaluation is submitted the moment its training finishes. Submitted up
    # front, every evaluation would hold one of the task runner's future-resolving threads (as many
    # as it has workers) while it waits for its checkpoint, so a ready evaluation could queue behind
    # one still waiting for the long +Comp training, and a core sat idle (issue #23, item 5).
    method_of = {id(f): m for m, f in ckpts.items()}
    evals = {}
    for f in as_completed(list(ckpts.values())):
        m = method_of[id(f)]
        evals[m] = t.evaluate_model.submit(f, spec=spec, mode=modes[m], objects_cfg=prof.objects,
                                           protocol=prof.evaluation.protocol, out_dir=out / m.replace("+", "_") / "eval",
                                           data_key=data_key)  # fmt: skip
    run.evaluations = {m: evals[m] for m in ckpts}  # the methods' order, not their finishing order
    run.checkpoints = {m: f.result() for m, f in ckpts.items()}
    run.completion = completion.result() if completion is not None else None
    return run


def finish_learning(prof: Profile, run: LearningRun) -> LearningRun:
    """Wait for `start_learning`'s held-out evaluations; their per-grasp results and Table 3."""
    done = {m: f.result() for m, f in run.evaluations.items()}
    run.results = {m: r[1] for m, r in done.items()}
    run.per_type = {m: r[0] for m, r in done.items()}
    run.table3 = report_table3(run.per_type, prof.run_dir / "models", f"{prof.name} models")
    return run


@flow(name="train-models-run", log_prints=True)
def train_models_run(profile: str = "tiny") -> str | None:
    prof = load_profile(profile)
    views = training_views(prof)
    gather(views, f"{prof.name} partial views", unit="chunks")
    run = learning_stage(prof, views)
    if run and run.table3:
        print(run.table3.read_text())
    return str(run.table3) if run and run.table3 else None


train_models = entry_flow(train_models_run, "train-models")


if __name__ == "__main__":
    run_cli("Train and evaluate the profile's grasp models", train_models, prog="flows.learning")
