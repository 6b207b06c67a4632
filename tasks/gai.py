"""GAI tasks (Stages I and III): completion on the training split, per-scene D^succ collection,
the retrieval index, GAI / random sampling of held-out scenes, their evaluation and the reports."""

from __future__ import annotations

from pathlib import Path

import pyarrow.parquet as pq
import torch
from prefect import task
from prefect.artifacts import create_markdown_artifact, create_table_artifact

from ragrasp.atomic import write_parquet
from ragrasp.gai.ablation import row_labels, write_ablation, write_fig5
from ragrasp.gai.collect import collect_scene, ledger_table
from ragrasp.gai.completion_stage import train_scene_completion
from ragrasp.gai.conditioning import model_and_clouds, scene_features
from ragrasp.gai.config import CompletionStageConfig, Stage1Config, Stage3Config
from ragrasp.gai.flywheel import RoundData, union_store, write_round_report
from ragrasp.gai.retrieve import GraspBank
from ragrasp.gai.sampler import gai_sample_to_store
from ragrasp.models.evaluation import evaluate_store, per_type_table
from ragrasp.models.sampling import parse_scene_id, sample_to_store
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.retrieval.index import RetrievalIndex
from ragrasp.sim.intervals import METRICS, metric_intervals
from ragrasp.sim.protocol import EvalProtocol
from tasks.common import LEARNING, cached_options
from tasks.inputs import SampleSpec
from tasks.objects import object_set

#: GAI tasks depend on the learning stack plus the GAI and retrieval packages.
GAI_CODE = (*LEARNING, "gai", "retrieval")


@task(name="train-completion", **cached_options(code=GAI_CODE))
def train_completion_task(objects_cfg: ObjectSetConfig, train_scenes: list[str], pointcloud_root: Path,
                          cfg: CompletionStageConfig, out_dir: Path) -> Path:  # fmt: skip
    torch.set_num_threads(1)
    return train_scene_completion(object_set(objects_cfg), train_scenes, pointcloud_root, cfg, out_dir)


@task(name="stage1-collect-scene", retries=1, **cached_options(code=GAI_CODE))
def collect_scene_task(checkpoint: Path, *, objects_cfg: ObjectSetConfig, scene_id: str, types: list[int],
                       cfg: Stage1Config, pointcloud_root: Path, succ_root: Path, protocol: EvalProtocol) -> list[dict]:  # fmt: skip
    """Generate -> evaluate -> keep successes for one training scene; its ledger rows."""
    torch.set_num_threads(1)
    net, tag, clouds = model_and_clouds(checkpoint, pointcloud_root)
    return collect_scene(net, tag, clouds, object_set(objects_cfg).by_scene_id(scene_id), types, cfg, succ_root, protocol)


@task(name="stage1-ledger")
def ledger_task(rows: list[list[dict]], out_path: Path, title: str) -> Path:
    table = ledger_table([r for scene in rows for r in scene])
    path = write_parquet(table, out_path)
    per_type = table.group_by("type_id").aggregate([("n_evaluated", "sum"), ("n_success", "sum")]).sort_by("type_id")
    rows_out = [{"type_id": r["type_id"], "evaluated": r["n_evaluated_sum"], "successes": r["n_success_sum"],
                 "success_rate": r["n_success_sum"] / max(r["n_evaluated_sum"], 1)} for r in per_type.to_pylist()]  # fmt: skip
    create_table_artifact(key=_key(title) + "-stage1-yield", table=rows_out, description=f"{title}: Stage I yield per type")
    return path


@task(name="build-retrieval-index", **cached_options(code=GAI_CODE))
def index_task(checkpoint: Path, train_scenes: list[str], pointcloud_root: Path, out_dir: Path) -> Path:
    """Global features of every training scene's completed cloud (the +Comp model's encoder)."""
    torch.set_num_threads(1)
    net, _, clouds = model_and_clouds(checkpoint, pointcloud_root)
    sids = sorted(train_scenes)
    index = RetrievalIndex(tuple(sids), tuple(parse_scene_id(s)[0] for s in sids), scene_features(net, clouds, sids))
    return index.save(out_dir)


@task(name="flywheel-data", **cached_options(code=GAI_CODE, reads=("dataset_root", "succ_root")))
def flywheel_data_task(dataset_root: Path, succ_root: Path, train_scenes: list[str], val_scenes: list[str],
                       out_root: Path) -> RoundData:  # fmt: skip
    """Stage I+: the round-1 training store, Stage 0 ∪ D^succ of the training scenes (keyed on the
    content of both stores, so a changed D^succ rebuilds it and changes the round-1 data key)."""
    return union_store(dataset_root, succ_root, train_scenes, val_scenes, out_root)


@task(name="stage3-gai-sample", **cached_options(code=GAI_CODE))
def gai_sample_task(checkpoint: Path, index_dir: Path, *, bank_root: Path, spec: SampleSpec, cfg: Stage3Config,
                    source_name: str, out_root: Path) -> tuple[Path, float]:  # fmt: skip
    """GAI samples of every scene x type of ``spec`` into ``out_root``, retrieving from the grasp bank
    at ``bank_root`` (D^succ or Stage 0); (out_root, retrieved fraction)."""
    torch.set_num_threads(1)
    net, tag, clouds = model_and_clouds(checkpoint, spec.pointcloud_root)
    bank = GraspBank(bank_root, RetrievalIndex.load(index_dir))
    scenes = list(spec.scene_ids)
    feats = scene_features(net, clouds, scenes)
    report = gai_sample_to_store(net, tag, clouds, bank, dict(zip(scenes, feats)), spec.type_ids(), out_root,
                                 n=spec.n, keep=spec.keep, n_retr=cfg.n_retr, seed=cfg.seed, fill=cfg.fill,
                                 jitter=cfg.jitter, source_name=source_name, overwrite=True)  # fmt: skip
    return out_root, report.retrieved_fraction


@task(name="stage3-random-sample", **cached_options(code=GAI_CODE))
def random_sample_task(checkpoint: Path, *, spec: SampleSpec, cfg: Stage3Config, mode: str, out_root: Path) -> Path:
    """Base / +Comp samples (random latents) with the same spec (scenes, types, budget) as GAI."""
    torch.set_num_threads(1)
    sample_to_store(checkpoint, list(spec.scene_ids), out_root, spec.pointcloud_root, type_ids=spec.type_ids(),
                    n=spec.n, keep=spec.keep, mode=mode, seed=cfg.seed, overwrite=True)  # fmt: skip
    return out_root


@task(name="evaluate-samples", **cached_options(code=GAI_CODE))
def evaluate_samples_task(samples: Path | tuple, test_scenes: list[str], objects_cfg: ObjectSetConfig,
                          protocol: EvalProtocol, out_path: Path) -> Path:  # fmt: skip
    """Evaluate every grasp of a samples store; the per-grasp results Parquet is the only output.

    The samples store is left untouched (no verdict write-back): the sampling task that made it has a
    cache record older than any write here, so writing into it would make the cache's mtime check
    distrust that record and re-sample every Stage III / Fig. 5 / Stage II store on a resumed run."""
    root = samples[0] if isinstance(samples, tuple) else samples
    table = evaluate_store(root, test_scenes, object_set(objects_cfg), protocol=protocol, workers=1, write_back=False)
    return write_parquet(table, out_path)


@task(name="per-type-table")
def per_type_task(results_path: Path, out_path: Path, method: str) -> Path:
    """The Table-3 per-type rows of one method's per-grasp results."""
    return write_parquet(per_type_table(pq.read_table(results_path), method), out_path)


@task(name="report-table4")
def table4_task(result_paths: dict[str, Path], out_dir: Path, cfg: Stage3Config, title: str,
                n_candidates: int | None = None) -> dict:  # fmt: skip
    """Table 4 with the GAI row named by its Stage III setting (`row_labels`)."""
    out = write_ablation({m: pq.read_table(p) for m, p in result_paths.items()}, out_dir, n_boot=cfg.bootstrap,
                         seed=cfg.seed, title=title, labels=row_labels(cfg, n_candidates))  # fmt: skip
    create_markdown_artifact(key=_key(title) + "-table4", markdown=out["markdown"].read_text(), description=title)
    return {"summary": out["summary"].to_pylist(), "paired": out["paired"], "round1_paired": out["round1_paired"],
            "markdown": out["markdown"]}  # fmt: skip


@task(name="report-flywheel")
def flywheel_report_task(data: RoundData, ledger0: Path, ledger1: Path, out_dir: Path, title: str) -> dict:
    """Stage I+'s report: round-1 data counts and the Stage I yield of both rounds (+ an artifact)."""
    summary = write_round_report(data, ledger0, ledger1, out_dir)
    create_markdown_artifact(key=_key(title), markdown=(out_dir / "flywheel.md").read_text(), description=title)
    return summary


@task(name="report-fig5")
def fig5_task(points: list[tuple[int, str, Path]], out_dir: Path, cfg: Stage3Config) -> Path:
    rows = []
    for step, method, path in points:
        t = pq.read_table(path)
        m = metric_intervals(t, n_boot=cfg.bootstrap, seed=cfg.seed, metrics={"gsr": METRICS["gsr"]})
        rows.append({"step": step, "method": method, "gsr": m["gsr"], "gsr_lo": m["gsr_lo"], "gsr_hi": m["gsr_hi"],
                     "n_grasps": t.num_rows})  # fmt: skip
    png, _ = write_fig5(rows, out_dir)
    return png


def _key(title: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in title.lower()).strip("-")
