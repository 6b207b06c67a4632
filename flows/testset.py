"""Flow `test-set`: a finished run's models on the profile's test object set (`test_objects`).

    python -m flows.testset --profile tiny --out results.json   # called by python -m ragrasp.testset.read

Only `ragrasp.testset.read` should call this: every call is a read of the test set, and the benchmark
records each one in the profile's test ledger. Everything is cached and resumable like the pipeline:
objects -> views -> the Table 4 rows (Base, +Comp, Stage 0 dataset retrieval, GAI at the profile's
Stage III setting, GAI at the paper's reading; with ``flywheel.enabled`` also Base₁ and GAI₁, the
round-1 models of Stage I+) -> Table 2's selectors (single-label, random, DAS at the
τ chosen on the validation split of the training objects) -> verdicts. Nothing here trains or chooses:
the models, the retrieval index, D^succ, the selectors and their τ are the run's, reused from the cache.
The oracle selector is not evaluated: its plan is read off the test verdicts themselves.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from prefect import flow

from flows.collect import sample_spec
from flows.entry import entry_flow, run_cli
from flows.flywheel import round1_models
from flows.gai import stage1_stage, trained_run
from flows.learning import COMP_METHOD
from flows.perception import chunks
from flows.progress import gather
from ragrasp.atomic import write_text
from ragrasp.config import Profile, load_profile
from ragrasp.das import SelectorConfig
from ragrasp.das.validate import can_validate
from ragrasp.gai.ablation import BASE, BASE1, BASE_COMP, GAI, GAI1, GT_RET, PAPER_GAI, PAPER_STAGE3
from ragrasp.models.device import resolve_device
from ragrasp.models.sampling import parse_scene_id
from ragrasp.stage2.plans import plan_hash
from ragrasp.validation import validate_config
from tasks.bound import stage_tasks

#: Table 2's rows read on the test set: the selectors that choose from the run's data alone.
TEST_SELECTORS = ("single", "random", "das_div", "das_succ")


def testset_dir(prof: Profile) -> Path:
    """Outputs of the test reads, apart from the run's own (``<run>/test/``)."""
    return prof.run_dir / "test"


def testset_stage(prof: Profile) -> dict:
    """Every Table 4 row and Table 2 selector of the run on the test scenes; {rows, selectors: {name:
    results path}, scenes, types, das_points}."""
    test = prof.test_objects
    run = trained_run(prof)
    s1 = stage1_stage(prof, run)
    out = testset_dir(prof)
    t = stage_tasks(prof.root)
    _, scenes = t.build_objects(test, out / "objects_manifest.parquet")
    views = [t.render_views.submit(test, c, prof.perception, prof.pointcloud_root) for c in chunks(scenes, 4)]
    gather(views, f"{prof.name} test views", unit="chunks")
    ckpt, cfg = run.checkpoints[COMP_METHOD], prof.stage3
    spec = sample_spec(prof, scenes, run.types)
    samples = {
        BASE: t.random_sample.submit(run.checkpoints["nflow"], spec=spec, cfg=cfg, mode=prof.learning.mode,
                                     out_root=out / "samples_base"),
        BASE_COMP: t.random_sample.submit(ckpt, spec=spec, cfg=cfg, mode="completion", out_root=out / "samples_base_comp"),
        GT_RET: t.gai_sample.submit(ckpt, s1.index, bank_root=prof.dataset_root, spec=spec, cfg=cfg,
                                    source_name="stage0", out_root=out / "samples_gt_ret"),
        GAI: t.gai_sample.submit(ckpt, s1.index, bank_root=s1.succ_root, spec=spec, cfg=cfg, source_name="dsucc",
                                 out_root=out / "samples_gai"),
        PAPER_GAI: t.gai_sample.submit(ckpt, s1.index, bank_root=s1.succ_root, spec=spec,
                                       cfg=cfg.model_copy(update=PAPER_STAGE3), source_name="dsucc",
                                       out_root=out / "samples_paper_gai"),
    }  # fmt: skip
    if prof.flywheel.enabled:  # Stage I+: the round-1 models and D^succ₁ (the run's, from the cache)
        r1 = round1_models(prof, run, s1)
        samples[BASE1] = t.random_sample.submit(r1.checkpoints["nflow"], spec=spec, cfg=cfg, mode=prof.learning.mode,
                                                out_root=out / "samples_base1")  # fmt: skip
        samples[GAI1] = t.gai_sample.submit(r1.checkpoints[COMP_METHOD], r1.s1.index, bank_root=r1.s1.succ_root,
                                            spec=spec, cfg=cfg, source_name="dsucc1", out_root=out / "samples_gai1")  # fmt: skip
    evals = {m: t.evaluate_samples.submit(f, scenes, test, prof.evaluation.protocol, out / f"results_{_tag(m)}.parquet")
             for m, f in samples.items()}  # fmt: skip
    rows = dict(zip(evals, gather(list(evals.values()), f"{prof.name} test rows", unit="methods")))
    selectors, points = selector_results(prof, run, s1, scenes, rows[GAI])
    return {"rows": {m: str(p) for m, p in rows.items()}, "selectors": {m: str(p) for m, p in selectors.items()},
            "scenes": scenes, "types": run.types, "das_points": points}  # fmt: skip


def selector_results(prof: Profile, run, s1, scenes: list[str], gai_results: Path) -> tuple[dict[str, Path], dict]:
    """Table 2's selectors (`TEST_SELECTORS`) on the test scenes: the run's selectors (same cached
    training as Stage II) and its validation-chosen τ; their plans GAI-sampled and evaluated."""
    cfg = prof.stage2
    if not cfg.enabled or len({parse_scene_id(s)[0] for s in run.train_scenes}) < 2:
        return {}, {}
    out, t = prof.run_dir / "das", stage_tasks(prof.root)
    sel = {kind: validate_config(SelectorConfig, {**cfg.selector, "kind": kind, "seed": cfg.seed,
                                                  "device": resolve_device(prof.learning.device)}, "stage2.selector")
           for kind in ("das", "single")}  # fmt: skip
    ckpts = {k: t.train_selector.submit(c, s1.index, s1.ledger, out / k) for k, c in sel.items()}
    points = None
    if cfg.operating_points and can_validate([parse_scene_id(s)[0] for s in run.train_scenes], cfg.val_fraction):
        points = t.operating_points(sel["das"], s1.index, s1.ledger, out / "validate", cfg, prof.learning.keep)
    ckpt = run.checkpoints[COMP_METHOD]
    # the oracle's plan is computed by the task (it needs a verdict table) but never evaluated here
    plans = t.type_plans(ckpts["das"], ckpts["single"], comp_ckpt=ckpt, index_dir=s1.index, ledger_path=s1.ledger,
                         oracle_results=gai_results, test_scenes=scenes, pointcloud_root=prof.pointcloud_root, cfg=cfg,
                         keep=prof.learning.keep, points=points)  # fmt: skip
    wanted = {n: p for n, p in plans.items() if n in ("single", "random") or n.startswith(("das_div_", "das_succ_"))}
    test_out = testset_dir(prof) / "das"
    futures = {}
    for name, plan in wanted.items():
        key = plan_hash(plan)
        if key not in futures:
            samples = t.gai_sample.submit(ckpt, s1.index, bank_root=s1.succ_root, spec=sample_spec(prof, scenes, plan),
                                          cfg=prof.stage3, source_name="dsucc", out_root=test_out / "samples" / key)  # fmt: skip
            futures[key] = t.evaluate_samples.submit(samples, scenes, prof.test_objects, prof.evaluation.protocol,
                                                     test_out / "results" / f"{key}.parquet")  # fmt: skip
    done = dict(zip(futures, gather(list(futures.values()), f"{prof.name} test selectors", unit="plans")))
    return {name: done[plan_hash(plan)] for name, plan in wanted.items()}, dict(points or {})


def _tag(method: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in method.lower()).strip("_")


@flow(name="testset-run", log_prints=True)
def testset_run(profile: str = "tiny") -> dict:
    prof = load_profile(profile)
    if prof.test_objects is None:
        raise ValueError(f"profile {prof.name!r} defines no test_objects")
    return testset_stage(prof)


testset = entry_flow(testset_run, "testset")


def _out_arg(ap: argparse.ArgumentParser) -> None:
    ap.add_argument("--out", required=True, help="JSON file: the result paths of every row and selector")


if __name__ == "__main__":
    a, summary = run_cli("A finished run's rows and selectors on the profile's test set", testset, prog="flows.testset",
                         extra=_out_arg)  # fmt: skip
    write_text(json.dumps(summary, indent=1) + "\n", Path(a.out))
