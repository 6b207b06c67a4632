"""Stage I's collection wiring, shared by round 0 (`flows.gai.stage1_stage`) and the flywheel's round 1
(`flows.flywheel.flywheel_stage`): one cached, resumable collect task per training scene (+Comp flow ->
evaluator -> D^succ), the attempt ledger and the retrieval index of the training scenes; and the
sampling spec every Stage III row shares.

Why a module of its own: the flywheel re-runs exactly this collection with another model into another
folder, and `flows.gai` (Stage III) wires the flywheel in; both import it from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flows.progress import gather
from ragrasp.config import Profile
from tasks.bound import stage_tasks
from tasks.gai import ledger_task
from tasks.synthesis import manifest
from tasks.inputs import SampleSpec

__all__ = ["Stage1Outputs", "collect_stage", "gai_dir", "sample_spec"]


@dataclass
class Stage1Outputs:
    succ_root: Path
    ledger: Path
    index: Path


def gai_dir(prof: Profile) -> Path:
    return prof.run_dir / "gai"


def sample_spec(prof: Profile, scenes: list[str], types, pointcloud_root: Path | None = None) -> SampleSpec:
    """``scenes`` x ``types`` (or a type plan) with the learning stage's budget (candidates, kept per
    (scene, type)), shared by every ablation row and selector."""
    return SampleSpec(scene_ids=tuple(scenes), types=types, pointcloud_root=pointcloud_root or prof.pointcloud_root,
                      n=prof.learning.n_candidates, keep=prof.learning.keep)  # fmt: skip


def collect_stage(prof: Profile, ckpt, train_scenes: list[str], types: list[int], out: Path, title: str) -> Stage1Outputs:
    """Stage I with the +Comp checkpoint ``ckpt`` (a path or an upstream future) into ``out``: D^succ
    (``out/dsucc``), the ledger (``out/stage1_ledger.parquet``, its yield artifact named by ``title``)
    and the index of the training scenes (``out/index``, that model's encoder)."""
    succ_root = out / "dsucc"
    t = stage_tasks(prof.root)
    futures = [t.collect_scene.submit(ckpt, objects_cfg=prof.objects, scene_id=sid, types=types, cfg=prof.stage1,
                                      pointcloud_root=prof.pointcloud_root, succ_root=succ_root,
                                      protocol=prof.evaluation.protocol)
               for sid in train_scenes]  # fmt: skip
    index = t.build_index.submit(ckpt, train_scenes, prof.pointcloud_root, out / "index")
    ledger = ledger_task(gather(futures, f"{title} stage I collection", unit="scenes"), out / "stage1_ledger.parquet",
                         title)  # fmt: skip
    manifest(succ_root, "dsucc", prof.stage1, prof.name)  # D^succ's manifests, description and card
    return Stage1Outputs(succ_root, ledger, index.result())
