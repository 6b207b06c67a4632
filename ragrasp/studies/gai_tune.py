"""Stage III's retrieval settings, chosen on a validation split of the *training* objects.

Held-out objects are for the final measurement only, so a retrieval setting (``n_retr``, the fill
rule of `ragrasp.gai.sampler`) is chosen here, on a finished run, without touching them:

1. a seeded ``val_fraction`` of the run's training objects becomes the validation split V;
2. every validation scene is GAI-sampled as if it were a test scene, retrieving only from the other
   training objects (V is excluded from retrieval, so no scene retrieves its own or a sibling's
   grasps), with the same model, candidate budget and seed as Stage III;
3. the kept grasps are simulated, and each setting's GSR is compared with +Comp random latents on the
   same scenes (paired per-object difference with a bootstrap interval).

Caveat, stated in every table: the flow was trained on V's Stage 0 grasps and D^succ holds V's Stage I
grasps, so V is easier than held-out objects for every row alike; the rows are comparable with each
other, not with Table 4.

``python -m ragrasp.studies.gai_tune --profile demo [--storage-root DIR] [--settings 100 30 30:jitter:0.25]``
writes ``<run>/gai/tune/validation.{md,parquet}`` and prints JSON (last line) with the rows and the
best setting. Each setting's per-grasp results are kept (``<name>/results.parquet``), so a rerun
only simulates new settings. There is no mode that measures a setting on the run's own held-out
objects: choices are made on validation splits or validation runs only (issue #20).

``--unseen`` removes the caveat at the price of a second run: on a validation run
(`ragrasp.studies.gai_validation_run`: the parent's training objects only, split again), the settings are
compared on that run's held-out objects, which its flow and D^succ never saw
(``unseen_validation.{md,parquet}``, best setting in the JSON).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ragrasp.atomic import write_parquet, write_text
from ragrasp.dataset.store import is_complete, list_shards, read_shard
from ragrasp.sim.intervals import object_bootstrap, paired_difference

__all__ = ["RetrievalSetting", "TunedRun", "compare", "parse_setting", "validation_split"]


@dataclass(frozen=True)
class RetrievalSetting:
    """One Stage III retrieval configuration (the `Stage3Config` fields it varies)."""

    n_retr: int
    fill: str = "random"
    jitter: float = 0.25

    @property
    def spec(self) -> str:
        """The command-line form `parse_setting` reads back."""
        return f"{self.n_retr}" + (f":jitter:{self.jitter:g}" if self.fill == "jitter" else "")

    @property
    def name(self) -> str:
        return f"retr{self.n_retr}" + (f"_jitter{self.jitter:g}" if self.fill == "jitter" else "")


def parse_setting(text: str) -> RetrievalSetting:
    """``N`` (random fill) or ``N:jitter[:SIGMA]``, e.g. ``30:jitter:0.25``."""
    from ragrasp.gai.sampler import FILL_RULES

    parts = text.split(":")
    try:
        n_retr = int(parts[0])
        fill = parts[1] if len(parts) > 1 else "random"
        jitter = float(parts[2]) if len(parts) > 2 else 0.25
    except ValueError as exc:
        raise ValueError(f"setting {text!r}: expected N or N:jitter[:SIGMA] (N an integer)") from exc
    if fill not in FILL_RULES or n_retr < 0 or jitter < 0 or len(parts) > 3:
        raise ValueError(f"setting {text!r}: expected N >= 0, fill in {FILL_RULES}, SIGMA >= 0")
    return RetrievalSetting(n_retr, fill, jitter)


DEFAULT_SETTINGS = ("100", "30", "30:jitter:0.25", "10:jitter:0.25")


def validation_split(object_ids, fraction: float, seed: int = 0) -> tuple[str, ...]:
    """A seeded ``fraction`` (at least one, never all) of the distinct training objects."""
    objects = sorted(set(object_ids))
    if len(objects) < 2:
        raise ValueError(f"a validation split needs at least 2 training objects, got {len(objects)}")
    n = min(max(1, round(fraction * len(objects))), len(objects) - 1)
    rng = np.random.default_rng([seed, 7319])
    return tuple(sorted(rng.choice(objects, size=n, replace=False).tolist()))


class TunedRun:
    """A finished run's Stage III inputs: +Comp model, index, D^succ, types, budget, objects."""

    def __init__(self, prof, workers: int = 2):
        from ragrasp.gai.collect import read_ledger
        from ragrasp.gai.conditioning import comp_model_with_tag
        from ragrasp.gai.retrieve import GraspBank
        from ragrasp.objects.library import build_object_set
        from ragrasp.retrieval.index import RetrievalIndex

        self.prof, self.workers = prof, int(workers)
        self.gai = prof.run_dir / "gai"
        self.succ_root = self.gai / "dsucc"
        done = [s for s in list_shards(self.succ_root) if is_complete(self.succ_root, s)]
        if not done:
            raise FileNotFoundError(f"{self.succ_root}: no Stage I shards; run the profile first")
        tag = read_shard(self.succ_root, done[0]).attrs["model"]
        self.checkpoint, self.net, self.tag, self.clouds = comp_model_with_tag(prof.run_dir / "models", tag,
                                                                              prof.pointcloud_root)  # fmt: skip
        self.index = RetrievalIndex.load(self.gai / "index")
        self.bank = GraspBank(self.succ_root, self.index)
        self.types = sorted(set(read_ledger(self.succ_root).column("type_id").to_pylist()))
        self.objects = build_object_set(prof.objects)
        self.n, self.keep, self.seed = prof.learning.n_candidates, prof.learning.keep, prof.stage3.seed

    def held_out_scenes(self) -> list[str]:
        root = self.gai / "samples_gai"
        return sorted(s for s in list_shards(root) if is_complete(root, s))

    def evaluate_to(self, samples: Path, scenes: list[str], out: Path) -> pa.Table:
        """Simulate the kept grasps of ``samples`` under the run's protocol; per-grasp results -> ``out``."""
        from ragrasp.models.evaluation import evaluate_store

        table = evaluate_store(samples, scenes, self.objects, protocol=self.prof.evaluation.protocol,
                               workers=self.workers)  # fmt: skip
        write_parquet(table, out)
        return table

    def cached_results(self, out_dir: Path, meta: dict) -> pa.Table | None:
        """``out_dir``'s results when its ``meta.json`` records the same inputs, else None (re-simulate)."""
        path, meta_path = out_dir / "results.parquet", out_dir / "meta.json"
        if path.exists() and meta_path.exists() and json.loads(meta_path.read_text()) == meta:
            return pq.read_table(path)
        return None

    def gai_results(self, setting: RetrievalSetting, scenes: list[str], exclude: tuple[str, ...], out_dir: Path,
                    plan: dict[str, dict[int, int]] | None = None) -> pa.Table:  # fmt: skip
        """Per-grasp results of GAI sampling with ``setting`` on ``scenes`` (retrieving from D^succ minus
        ``exclude``), simulated; reused when ``out_dir`` holds them for the same inputs. ``plan``: a type
        selector's {scene: {type: kept}} (`gai_sample_to_store`); None = every type, type-unconditioned."""
        from ragrasp.gai.conditioning import scene_features
        from ragrasp.gai.sampler import gai_sample_to_store

        meta = {"setting": asdict(setting), "scenes": scenes, "exclude": list(exclude), "tag": self.tag,
                "n": self.n, "keep": self.keep, "seed": self.seed, "types": self.types}  # fmt: skip
        if plan is not None:  # JSON keys are strings: compare the plan in that form
            meta["plan"] = {sid: {str(t): int(c) for t, c in p.items()} for sid, p in plan.items()}
        hit = self.cached_results(out_dir, meta)
        if hit is not None:
            return hit
        feats = dict(zip(scenes, scene_features(self.net, self.clouds, scenes)))
        gai_sample_to_store(self.net, self.tag, self.clouds, self.bank, feats, plan or self.types, out_dir / "samples",
                            n=self.n, keep=self.keep, n_retr=setting.n_retr, seed=self.seed, source_name="dsucc",
                            fill=setting.fill, jitter=setting.jitter, exclude_objects=exclude, overwrite=True)  # fmt: skip
        table = self.evaluate_to(out_dir / "samples", scenes, out_dir / "results.parquet")
        write_text(json.dumps(meta), out_dir / "meta.json")
        return table

    def random_results(self, scenes: list[str], out_dir: Path) -> pa.Table:
        """+Comp random latents on ``scenes`` (the reference row), same budget and seed as Stage III."""
        from ragrasp.models.sampling import sample_to_store

        meta = {"setting": "random", "scenes": scenes, "tag": self.tag, "n": self.n, "keep": self.keep,
                "seed": self.seed, "types": self.types}  # fmt: skip
        hit = self.cached_results(out_dir, meta)
        if hit is not None:
            return hit
        sample_to_store(self.checkpoint, scenes, out_dir / "samples", self.prof.pointcloud_root, type_ids=self.types,
                        n=self.n, keep=self.keep, mode="completion", seed=self.seed, overwrite=True)  # fmt: skip
        table = self.evaluate_to(out_dir / "samples", scenes, out_dir / "results.parquet")
        write_text(json.dumps(meta), out_dir / "meta.json")
        return table


def _kept_retrieved(samples: Path) -> float:
    """Share of kept grasps that are retrieved latents or jittered copies (the shards' origin records)."""
    from ragrasp.gai.origin import kept_origins

    origin = list(kept_origins(samples).values())
    return sum(o != "random" for o in origin) / len(origin) if origin else float("nan")


def compare(rows: dict[str, tuple[pa.Table, dict]], reference: str, n_boot: int = 1000) -> pa.Table:
    """One row per method: GSR with its object-bootstrap interval and the paired per-object GSR
    difference to ``reference``; ``rows`` maps method -> (per-grasp results, extra columns)."""
    from ragrasp.sim.intervals import METRICS

    ref = rows[reference][0]
    out = []
    for name, (table, extra) in rows.items():
        gsr, lo, hi = object_bootstrap(table, METRICS["gsr"], n_boot=n_boot)
        diff = paired_difference(table, ref, n_boot=2 * n_boot)
        out.append({"method": name, **extra, "n_grasps": table.num_rows, "gsr": gsr, "gsr_lo": lo, "gsr_hi": hi,
                    f"diff_vs_{reference}": diff["mean"], "diff_lo": diff["lo"], "diff_hi": diff["hi"],
                    "n_objects": diff["n_objects"]})  # fmt: skip
    return pa.Table.from_pylist(out)


def _markdown(table: pa.Table, title: str, note: str) -> str:
    cols = table.column_names
    two = {"jitter", "kept_retrieved"}  # fractions and sigmas: two decimals; GSR points: one

    def fmt(col: str, v) -> str:
        return (f"{v:.2f}" if col in two else f"{v:.1f}") if isinstance(v, float) else str(v)

    lines = [f"# {title}", "", note, "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(fmt(c, r[c]) for c in cols) + " |" for r in table.to_pylist()]
    return "\n".join(lines) + "\n"


def run_validation(run: TunedRun, settings: list[RetrievalSetting], val_fraction: float, seed: int, out: Path) -> pa.Table:
    val_objects = validation_split(run.index.object_ids, val_fraction, seed)
    scenes = sorted(s for s, o in zip(run.index.scene_ids, run.index.object_ids) if o in val_objects)
    rows = {"comp_random": (run.random_results(scenes, out / "comp_random"), {"n_retr": 0, "fill": "-", "jitter": 0.0,
                                                                               "kept_retrieved": 0.0})}  # fmt: skip
    for s in settings:
        res = run.gai_results(s, scenes, val_objects, out / s.name)
        rows[s.name] = (res, {"n_retr": s.n_retr, "fill": s.fill, "jitter": s.jitter if s.fill == "jitter" else 0.0,
                              "kept_retrieved": _kept_retrieved(out / s.name / "samples")})  # fmt: skip
    table = compare(rows, "comp_random")
    note = (f"Validation split: {len(val_objects)} of {len(set(run.index.object_ids))} training objects "
            f"({len(scenes)} scenes, seed {seed}), retrieving only from the other training objects; budget "
            f"{run.keep} of {run.n} per scene x type over types {run.types}. The flow saw these objects' Stage 0 "
            "grasps in training, so every row is optimistic alike: compare rows, not with Table 4.")  # fmt: skip
    write_parquet(table, out / "validation.parquet")
    write_text(_markdown(table, f"{run.prof.name}: Stage III retrieval settings on a validation split", note),
               out / "validation.md")  # fmt: skip
    return table


def run_rows(run: TunedRun, settings: list[RetrievalSetting], out: Path, stem: str, title: str, note: str) -> pa.Table:
    """The run's own Base, Base+Comp and GAI rows next to GAI with each of ``settings`` on the run's
    held-out scenes (paired differences vs Base and vs Base+Comp) -> ``out/<stem>.{md,parquet}``."""
    scenes = run.held_out_scenes()
    models = run.prof.run_dir / "models"
    rows = {"Base": (pq.read_table(models / "nflow" / "eval" / "nflow_grasps.parquet"), {}),
            "Base+Comp": (pq.read_table(models / "nflow_comp" / "eval" / "nflow_grasps.parquet"), {}),
            "GAI (run)": (pq.read_table(run.gai / "results_base_comp_data_ret.parquet"), {})}  # fmt: skip
    for setting in settings:
        rows[f"GAI {setting.name}"] = (run.gai_results(setting, scenes, (), out / f"held_out_{setting.name}"), {})
    table = compare(rows, "Base")
    vs_comp = compare(rows, "Base+Comp")  # GAI's own effect: the same model without retrieval
    for col, new_col in (("diff_vs_Base+Comp", "diff_vs_Base+Comp"), ("diff_lo", "comp_diff_lo"), ("diff_hi", "comp_diff_hi")):
        table = table.append_column(new_col, vs_comp.column(col))
    write_parquet(table, out / f"{stem}.parquet")
    write_text(_markdown(table, f"{run.prof.name}: {title}", f"{len(scenes)} held-out scenes; {note}"), out / f"{stem}.md")
    return table


def run_unseen(run: TunedRun, settings: list[RetrievalSetting], out: Path) -> pa.Table:
    """Settings compared on a validation run's held-out objects (`ragrasp.studies.gai_validation_run`): objects
    of the parent's training split that none of this run's models or D^succ has seen."""
    excluded = len(run.prof.objects.exclude)
    note = (f"this is a validation run ({excluded} objects of the parent profile excluded, "
            "`ragrasp.studies.gai_validation_run`): its held-out objects are training objects of the parent that none of "
            "this run's models, D^succ or retrieval index has seen, so settings are compared as they would act on "
            "the parent's held-out objects, which are never read. Base, Base+Comp and GAI (run) are this run's own rows.")
    return run_rows(run, settings, out, "unseen_validation", "Stage III retrieval settings on a validation run", note)


def best_setting(table: pa.Table, settings: list[RetrievalSetting]) -> dict:
    """The declared rule: the setting with the highest GSR (first listed on a tie) among ``settings``;
    a setting's row is named after it (validation split) or ``GAI <name>`` (the unseen table)."""
    specs = {s.name: s.spec for s in settings}
    named = {**{n: n for n in specs}, **{f"GAI {n}": n for n in specs}}
    best = named[max((r for r in table.to_pylist() if r["method"] in named), key=lambda r: r["gsr"])["method"]]
    return {"best": best, "best_setting": specs[best]}


def main(argv: list[str] | None = None) -> int:
    import torch

    from ragrasp.config import load_profile

    torch.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="gai")
    ap.add_argument("--storage-root", default=None, help="the finished run's storage root (default: the profile's)")
    ap.add_argument("--settings", nargs="+", default=list(DEFAULT_SETTINGS), help="N or N:jitter[:SIGMA]")
    ap.add_argument("--val-fraction", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=0, help="seed of the validation split")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--unseen", action="store_true",
                    help="the profile is a validation run (ragrasp.studies.gai_validation_run): compare --settings on its "
                         "held-out objects")  # fmt: skip
    a = ap.parse_args(argv)
    try:
        settings = [parse_setting(s) for s in a.settings]
    except ValueError as exc:
        ap.error(str(exc))
    prof = load_profile(a.profile, {"storage_root": a.storage_root} if a.storage_root else None)
    if a.unseen and not prof.objects.exclude:
        ap.error(f"--unseen: profile {prof.name!r} excludes no objects, so it is not a validation run; write one with "
                 "python -m ragrasp.studies.gai_validation_run")  # fmt: skip
    run = TunedRun(prof, a.workers)
    out = run.gai / "tune"
    if a.unseen:
        table = run_unseen(run, settings, out)
        print((out / "unseen_validation.md").read_text())
        print(json.dumps({"rows": table.to_pylist(), **best_setting(table, settings)}))
        return 0
    table = run_validation(run, settings, a.val_fraction, a.seed, out)
    print((out / "validation.md").read_text())
    print(json.dumps({"rows": table.to_pylist(), **best_setting(table, settings)}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
