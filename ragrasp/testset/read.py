"""The test set, read once per call: `python -m ragrasp.testset.read --profile P [--ledger PATH]`.

Why a separate test set: the in-run held-out split (`learning` split) is read by every development
step -- Table 4, Table 2, the τ diagnostics, and formerly the Stage III tuning -- so its figures are
development figures. The profile's ``test_objects`` (disjoint from the run's objects by id and by
origin, refused at profile load otherwise) are read only here, on a *finished* run: its models,
retrieval index, D^succ, selectors and validation-chosen τ, nothing trained or chosen anew.

One call runs `python -m flows.testset` in a subprocess (ragrasp never imports Prefect; every step is
cached, so a second call only re-reads the verdicts), then computes, over the test objects:

* Table 4's rows: Base, Base+Comp, Base+Comp+Ret (Stage 0 dataset retrieval), GAI at the profile's
  Stage III setting (named by it, e.g. "GAI (3 retrieved + jittered fill, σ 0.25)") and GAI at the
  paper's reading (100 retrieved, random fill), each with a 95 % object-bootstrap interval;
* paired per-object GSR differences with 95 % intervals: GAI − Base, GAI − +Comp, GAI − dataset
  retrieval, GAI − paper GAI;
* Table 2's selectors that use the run's data only: single-label, random, DAS at the "div" / "succ" τ
  chosen on the validation split of the training objects (no oracle: it reads the test verdicts);
* with ``flywheel.enabled`` (Stage I+): Base₁ and GAI₁ (the round-1 models, GAI₁ retrieving from
  D^succ₁) with the paired differences GAI₁ − GAI and Base₁ − Base (``base1_gsr``, ``gai1_gsr``,
  ``gai1_vs_gai_*``, ``base1_vs_base_*``).

* the GAI / Base ratio of pooled GSRs with a paired object-bootstrap interval (``gain_rel_ci_low/high``);
* DAS − single-label, paired per object, for each validation objective (``das_vs_single_<objective>_diff``,
  ``das_vs_single_<objective>_ci_low/high``, objective ``div`` / ``succ``);
* the headline rows by world: ``real_*`` over the test objects read from mesh files (pybullet_data
  meshes, mesh folders), ``procedural_*`` over generated shapes (procedural, random_urdfs blobs):
  ``<world>_gai_gsr``, ``<world>_base_gsr``, ``<world>_paired_diff/_ci_low/_ci_high``, ``<world>_n_objects``;
  and all of these (overall and per world) per scale under ``by_scale`` ({"0.060": {...}});
* a per-object file: (row, object, scale, world, grasps, successes) for every Table 4 row and Table 2
  selector, written beside the ledger (``<ledger stem>_objects/<date>_<commit>.parquet``, named by the
  line's ``per_object``), so any subset (real vs procedural, one kind, one scale) is recomputed from the
  committed file, never by a new read.

Every call appends one line to the ledger (default ``docs/results/<profile>/test_ledger.jsonl`` in the
repository): date, commit, profile and test-set hashes, the settings and the figures, so the number
of reads of a test set is on record (``n_test_reads``). The last line printed is the figures' JSON.
"""

from __future__ import annotations

import argparse
import datetime as dt
import fcntl
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

from ragrasp import PROJECT_ROOT
from ragrasp.config import Profile, load_profile
from ragrasp.errors import ConfigError
from ragrasp.validation import config_hash

__all__ = ["append_ledger", "breakdowns", "default_ledger", "figures", "gain_ratio_interval", "ledger_lines", "main",
           "object_worlds", "per_object_table", "testset_hash"]  # fmt: skip

#: (JSON prefix, row a, row b) of the paired per-object differences a − b.
PAIRS = (("paired", "GAI", "Base"), ("gai_vs_comp", "GAI", "Base+Comp"), ("gai_vs_gt_ret", "GAI", "Base+Comp+Ret"),
         ("gai_vs_paper", "GAI", "paper GAI"), ("paper_gai_vs_base", "paper GAI", "Base"))  # fmt: skip
#: With ``flywheel.enabled`` (Stage I+): does the second round help on the test set?
ROUND1_PAIRS = (("gai1_vs_gai", "GAI1", "GAI"), ("base1_vs_base", "Base1", "Base"))


#: The keys of one subset's headline figures (`_headline`), overall, per world and per scale.
HEADLINE_KEYS = ("gai_gsr", "base_gsr", "gain_rel", "gain_rel_ci_low", "gain_rel_ci_high", "paired_diff", "paired_ci_low",
                 "paired_ci_high", "n_objects")  # fmt: skip
#: Sources whose objects are generated shapes; every other source reads real objects' mesh files.
GENERATED_SOURCES = ("procedural", "pybullet_random_urdfs")


def default_ledger(prof: Profile) -> Path:
    return PROJECT_ROOT / "docs" / "results" / prof.name / "test_ledger.jsonl"


def _portable(cfg: dict) -> dict:
    """An object-set dump without the machine's cache folder (the same test set on every checkout)."""
    return {k: v for k, v in cfg.items() if k != "decomposition_cache"}


def testset_hash(prof: Profile) -> str:
    """Hash of what the test set *is* (its object-set config, cache folder left out)."""
    return config_hash(_portable(prof.test_objects.model_dump(mode="json")))


def profile_hash(prof: Profile) -> str:
    """Hash of the profile's settings, checkout-independent (storage and cache folders left out)."""
    data = prof.hash_payload()
    data = {**data, "objects": _portable(data["objects"]), "test_objects": _portable(data["test_objects"])}
    data.pop("storage_root", None)
    return config_hash(data)


def settings(prof: Profile, das_points: dict) -> dict:
    """What the read measured with: the Stage III settings of both GAI rows, the budget, the τ."""
    from ragrasp.gai.ablation import PAPER_STAGE3

    s3 = prof.stage3.model_dump(mode="json")
    keep = ("n_retr", "fill", "jitter", "seed")
    return {"gai": {k: s3[k] for k in keep}, "paper_gai": {**{k: s3[k] for k in keep}, **PAPER_STAGE3},
            "n_candidates": prof.learning.n_candidates, "keep": prof.learning.keep, "bootstrap": prof.stage3.bootstrap,
            "das_points": das_points, "flywheel": prof.flywheel.enabled}  # fmt: skip


def ledger_lines(path: Path) -> list[dict]:
    """The ledger's entries; ConfigError naming the line if one is not a JSON object (never rewritten then)."""
    if not path.exists():
        return []
    out = []
    for k, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError as e:
            raise ConfigError(f"--ledger {path}: line {k} is not JSON ({e.msg}); fix or move the file") from None
        if not isinstance(entry, dict):
            raise ConfigError(f"--ledger {path}: line {k} is not a JSON object")
        out.append(entry)
    return out


def append_ledger(path: Path, entry: dict) -> int:
    """Append ``entry`` as one line; the number of entries of its test set (``test_set_hash``) after it.

    Read + rewrite to a temporary sibling + rename, under an exclusive lock on the ledger's folder:
    a reader, a crash or a full disk never leaves a torn last line (an O_APPEND write can be cut
    mid-line, and a ledger that no longer parses would lose every read on record), and two calls at
    once cannot drop each other's line. The ledger is small (one line per read), so the rewrite is cheap."""
    from ragrasp.atomic import write_text

    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        old = path.read_text() if path.exists() else ""
        entries = ledger_lines(path)
        n = 1 + sum(e.get("test_set_hash") == entry["test_set_hash"] for e in entries)
        entry = {**entry, "figures": {**entry["figures"], "n_test_reads": n}}
        text = old + ("" if not old or old.endswith("\n") else "\n") + json.dumps(entry, sort_keys=True) + "\n"
        write_text(text, path)
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
    return n


def write_per_object(table_path: Path, ledger: Path, when: dt.datetime, commit: str | None) -> str:
    """Copy a read's per-object table beside the ledger, under a name no other read has; its path
    relative to the ledger's folder (what the ledger line's ``per_object`` says). Written before the
    line is appended, so a line never names a file that is not there."""
    import pyarrow.parquet as pq

    from ragrasp.atomic import write_parquet

    folder = ledger.parent / f"{ledger.stem}_objects"
    stem = f"{when.strftime('%Y%m%dT%H%M%SZ')}_{(commit or 'nocommit')[:7]}"
    path, k = folder / f"{stem}.parquet", 1
    while path.exists():
        k += 1
        path = folder / f"{stem}_{k}.parquet"
    folder.mkdir(parents=True, exist_ok=True)
    write_parquet(pq.read_table(table_path), path)
    return str(path.relative_to(ledger.parent))


def _git_commit() -> tuple[str | None, bool | None]:
    from ragrasp.provenance import git_head

    return git_head(PROJECT_ROOT) or (None, None)


def _f(x) -> float | None:
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else float(x)


def object_worlds(cfg) -> dict[str, str]:
    """{test object id: "real" | "procedural"} by the source that yields it (`GENERATED_SOURCES`)."""
    from ragrasp.objects.ids import check_unique_ids

    return {i: "procedural" if src.source in GENERATED_SOURCES else "real" for i, src in check_unique_ids(cfg.source_list()).items()}


def _scales(t):
    import numpy as np

    from ragrasp.models.sampling import parse_scene_id

    return np.array([f"{parse_scene_id(s)[1]:.3f}" for s in t.column("scene_id").to_pylist()])


def _subset(t, worlds: dict[str, str], world: str | None, scale: str | None):
    """The rows of results table ``t`` of one world and / or one scale (None: all)."""
    import numpy as np

    keep = np.ones(t.num_rows, dtype=bool)
    if world is not None:
        keep &= np.array([worlds.get(o) == world for o in t.column("object_id").to_pylist()], dtype=bool)
    if scale is not None:
        keep &= _scales(t) == scale
    return t.filter(keep)


def gain_ratio_interval(gai, base, *, n_boot: int, seed: int) -> tuple[float | None, float | None]:
    """95 % interval of GSR(GAI) / GSR(Base), objects resampled with both rows kept together (the
    object bootstrap of `ragrasp.sim.intervals` on the two tables stacked, the metric the ratio of
    their pooled GSRs). None where Base has no success in the sample."""
    import numpy as np
    import pyarrow as pa

    from ragrasp.sim.intervals import object_bootstrap

    cols = ["object_id", "scene_id", "success"]
    both = pa.concat_tables([gai.select(cols).append_column("row", pa.array(["gai"] * gai.num_rows)),
                             base.select(cols).append_column("row", pa.array(["base"] * base.num_rows))])  # fmt: skip

    def ratio(t) -> float:
        row = np.asarray(t.column("row").to_pylist())
        ok = t.column("success").to_numpy(zero_copy_only=False).astype(float)
        b = ok[row == "base"].mean() if (row == "base").any() else float("nan")
        return float(ok[row == "gai"].mean() / b) if b > 0 else float("nan")

    _, lo, hi = object_bootstrap(both, ratio, n_boot=n_boot, seed=seed)
    return _f(lo), _f(hi)


def _headline(gai, base, *, n_boot: int, seed: int) -> dict:
    """GAI and Base GSR, their paired per-object difference and the ratio's interval on one subset."""
    from ragrasp.sim.intervals import METRICS, paired_difference

    if gai.num_rows == 0 or base.num_rows == 0:  # no test object of this world: the keys stay, as None
        return dict.fromkeys(HEADLINE_KEYS, None) | {"n_objects": 0}
    p = paired_difference(gai, base, n_boot=max(n_boot, 2000), seed=seed)
    g, b = METRICS["gsr"](gai), METRICS["gsr"](base)
    lo, hi = gain_ratio_interval(gai, base, n_boot=n_boot, seed=seed)
    return {"gai_gsr": _f(g), "base_gsr": _f(b), "gain_rel": _f(g / b) if b else None, "gain_rel_ci_low": lo,
            "gain_rel_ci_high": hi, "paired_diff": _f(p["mean"]), "paired_ci_low": _f(p["lo"]),
            "paired_ci_high": _f(p["hi"]), "n_objects": p["n_objects"]}  # fmt: skip


def breakdowns(gai, base, worlds: dict[str, str], *, n_boot: int, seed: int) -> dict:
    """The headline rows by world (``real_*``, ``procedural_*``, a world without test objects left
    out) and everything per scale (``by_scale``: {scale: {gai_gsr, ..., real_gai_gsr, ...}})."""
    out: dict = {}

    def add(into: dict, scale: str | None) -> None:
        for world in ("real", "procedural"):
            h = _headline(_subset(gai, worlds, world, scale), _subset(base, worlds, world, scale), n_boot=n_boot, seed=seed)
            into.update({f"{world}_{k}": v for k, v in h.items()})

    add(out, None)
    out["by_scale"] = {}
    for scale in sorted(set(_scales(gai).tolist())):
        cell = _headline(_subset(gai, worlds, None, scale), _subset(base, worlds, None, scale), n_boot=n_boot, seed=seed)
        add(cell, scale)
        out["by_scale"][scale] = cell
    return out


def per_object_table(tables: dict, worlds: dict[str, str]):
    """One row per (row or selector, object, scale): world, grasps, successes -- enough to recompute
    any subset's GSR, paired difference or object-bootstrap interval without reading the test set."""
    import numpy as np
    import pyarrow as pa

    rows = []
    for method, t in tables.items():
        objs = np.asarray(t.column("object_id").to_pylist())
        scales = _scales(t)
        ok = t.column("success").to_numpy(zero_copy_only=False).astype(bool)
        for o, sc in sorted(set(zip(objs.tolist(), scales.tolist()))):
            sel = (objs == o) & (scales == sc)
            rows.append({"method": method, "object_id": o, "scale": float(sc), "world": worlds.get(o, "unknown"),
                         "n_grasps": int(sel.sum()), "n_success": int(ok[sel].sum())})  # fmt: skip
    return pa.Table.from_pylist(rows)


def _das_vs_single(selectors: dict, *, n_boot: int, seed: int) -> dict:
    """DAS at each validation objective's τ − the single-label classifier, paired per object."""
    from ragrasp.sim.intervals import paired_difference

    out: dict = {}
    if "single" not in selectors:
        return out
    for objective in ("div", "succ"):
        name = next((m for m in selectors if m.startswith(f"das_{objective}")), None)
        if name is None:
            continue
        p = paired_difference(selectors[name], selectors["single"], n_boot=max(n_boot, 2000), seed=seed)
        key = f"das_vs_single_{objective}"
        out.update({f"{key}_diff": _f(p["mean"]), f"{key}_ci_low": _f(p["lo"]), f"{key}_ci_high": _f(p["hi"]),
                    f"{key}_selector": name})  # fmt: skip
    return out


def figures(prof: Profile, manifest: dict, out_dir: Path) -> dict:
    """Table 4 and Table 2 on the test scenes (written to ``out_dir``) and the benchmark's figures."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ragrasp.atomic import write_parquet, write_text
    from ragrasp.das.tables import table2, table2_markdown
    from ragrasp.gai.ablation import (BASE, BASE1, BASE_COMP, GAI, GAI1, GT_RET, PAPER_GAI, ablation_markdown,
                                      ablation_summary, row_labels)  # fmt: skip
    from ragrasp.sim.intervals import paired_difference

    n_boot, seed = prof.stage3.bootstrap, prof.stage3.seed
    labels = row_labels(prof.stage3, prof.learning.n_candidates)
    results = {m: pq.read_table(p) for m, p in manifest["rows"].items()}
    summary = ablation_summary(results, n_boot=n_boot, seed=seed, labels=labels)
    rows = {r["method"]: r for r in summary.to_pylist()}
    short = {"GAI": GAI, "Base": BASE, "Base+Comp": BASE_COMP, "Base+Comp+Ret": GT_RET, "paper GAI": PAPER_GAI,
             "GAI1": GAI1, "Base1": BASE1}  # fmt: skip
    round1 = BASE1 in results and GAI1 in results
    paired = {name: {"label": f"{labels[short[a]]} − {labels[short[b]]}",
                     **paired_difference(results[short[a]], results[short[b]], n_boot=max(n_boot, 2000), seed=seed)}
              for name, a, b in (*PAIRS, *(ROUND1_PAIRS if round1 else ()))}  # fmt: skip
    write_parquet(summary, out_dir / "table4_test.parquet")
    write_parquet(pa.Table.from_pylist([{"pair": k, **v} for k, v in paired.items()]), out_dir / "table4_test_paired.parquet")
    md = ablation_markdown(summary, paired["paired"], f"{prof.name} GAI ablation on the test set (paper Table 4)",
                           objects="test objects")  # fmt: skip
    md += "\n" + "\n".join(f"- {v['label']}: {v['mean']:+.1f} points [{v['lo']:+.1f}, {v['hi']:+.1f}], "
                           f"{v['n_objects']} objects" for v in paired.values()) + "\n"  # fmt: skip
    selectors = {}
    sel_tables = {m: pq.read_table(p) for m, p in manifest["selectors"].items()}
    if sel_tables:
        t2 = table2(sel_tables, n_boot=n_boot, seed=seed)
        write_parquet(t2, out_dir / "table2_test.parquet")
        md += "\n" + table2_markdown(t2, f"{prof.name} type-conditioned selectors on the test set (Table 2)")
        selectors = {r["method"]: {k: _f(r[k]) for k in ("gsr", "gsr_lo", "gsr_hi", "d", "types_per_object")}
                     for r in t2.to_pylist()}  # fmt: skip
    write_text(md, out_dir / "test_report.md")
    gsr = {m: _f(rows[m]["gsr"]) for m in rows}
    out = {"base_gsr": gsr[BASE], "base_comp_gsr": gsr[BASE_COMP], "gt_ret_gsr": gsr[GT_RET], "gai_gsr": gsr[GAI],
           "paper_gai_gsr": gsr[PAPER_GAI],
           "gain_rel": _f(gsr[GAI] / gsr[BASE]) if gsr[BASE] else None, "gai_label": labels[GAI],
           "paper_gai_label": labels[PAPER_GAI]}  # fmt: skip
    keys = [(BASE, "base"), (BASE_COMP, "base_comp"), (GT_RET, "gt_ret"), (GAI, "gai"), (PAPER_GAI, "paper_gai")]
    if round1:
        out.update({"base1_gsr": gsr[BASE1], "gai1_gsr": gsr[GAI1], "base1_label": labels[BASE1],
                    "gai1_label": labels[GAI1]})  # fmt: skip
        keys += [(BASE1, "base1"), (GAI1, "gai1")]
    for m, key in keys:
        out[f"{key}_gsr_ci"] = [_f(rows[m]["gsr_lo"]), _f(rows[m]["gsr_hi"])]
    for name, v in paired.items():
        out[f"{name}_diff"], out[f"{name}_ci_low"], out[f"{name}_ci_high"] = _f(v["mean"]), _f(v["lo"]), _f(v["hi"])
    out["selectors"] = selectors
    res = results[GAI]
    out["n_test_objects"] = len(set(res.column("object_id").to_pylist()))
    out["n_test_scenes"] = len(set(res.column("scene_id").to_pylist()))
    out["gain_rel_ci_low"], out["gain_rel_ci_high"] = gain_ratio_interval(res, results[BASE], n_boot=n_boot, seed=seed)
    out.update(_das_vs_single(sel_tables, n_boot=n_boot, seed=seed))
    worlds = object_worlds(prof.test_objects)
    out.update(breakdowns(res, results[BASE], worlds, n_boot=n_boot, seed=seed))
    # Table 4 rows by their key (Base, Base+Comp+Data+Ret, ...), Table 2 selectors as "selector:<name>"
    per_object = per_object_table({**results, **{f"selector:{m}": t for m, t in sel_tables.items()}}, worlds)
    write_parquet(per_object, out_dir / "per_object.parquet")
    return out


def _check(prof: Profile, ledger: Path) -> None:
    """Everything that can be refused before any work (exit 2, nothing written)."""
    from ragrasp.objects.ids import disjointness_problem

    if prof.test_objects is None:
        raise ConfigError(f"profile {prof.name!r} defines no test_objects (a test object set disjoint from its "
                          "objects; see ragrasp/profiles/tiny.yaml)")  # fmt: skip
    problem = disjointness_problem(prof.objects, prof.test_objects)  # mesh folders included (needs their listing)
    if problem:
        raise ConfigError(f"profile {prof.name!r}: {problem}")
    done = prof.run_dir / "gai" / "table4.parquet"
    if not done.exists():
        raise ConfigError(f"profile {prof.name!r}: no finished run ({done} is missing); the test set is read on a "
                          f"finished run only: python -m flows.full_pipeline --profile {prof.name}")  # fmt: skip
    if prof.flywheel.enabled and not _has_round1(done):  # else the reader would train the round-1 models itself
        raise ConfigError(f"profile {prof.name!r}: flywheel.enabled, but the finished run has no round-1 rows in "
                          f"{done}; run python -m flows.full_pipeline --profile {prof.name} first")  # fmt: skip
    ledger_lines(ledger)
    # by shape too, last (it builds every raw object, seconds): a test object whose normalised shape is a
    # run object's (ragrasp/objects/twins.py)
    from ragrasp.errors import AssetNotFoundError
    from ragrasp.objects.packages import check_installed
    from ragrasp.objects.twins import set_twin_problem

    try:  # the measure reads every mesh: a source's missing package is one line, not a traceback
        check_installed(prof.objects)
        check_installed(prof.test_objects, "test_objects")
    except AssetNotFoundError as e:
        raise ConfigError(f"profile {prof.name!r}: {e}") from None
    problem = set_twin_problem(prof.objects, prof.test_objects)
    if problem:
        raise ConfigError(f"profile {prof.name!r}: {problem}")


def _has_round1(table4: Path) -> bool:
    import pyarrow.parquet as pq

    from ragrasp.gai.ablation import BASE1, GAI1

    return {BASE1, GAI1} <= set(pq.read_table(table4, columns=["method"]).column("method").to_pylist())


def run_test_flow(profile: str, manifest: Path) -> int:
    """`python -m flows.testset --profile P --out manifest` in a subprocess (cached steps reused)."""
    env = dict(os.environ)
    env.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "180")
    proc = subprocess.run([sys.executable, "-m", "flows.testset", "--profile", profile, "--out", str(manifest)],
                          cwd=PROJECT_ROOT, env=env)  # fmt: skip
    if proc.returncode != 0:
        print(f"testset.read: the test-set flow failed (exit {proc.returncode})", file=sys.stderr)
    return proc.returncode


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="tiny")
    ap.add_argument("--ledger", default=None, help="ledger to append to (default docs/results/<profile>/test_ledger.jsonl)")
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    try:
        prof = load_profile(a.profile)
        ledger = Path(a.ledger) if a.ledger else default_ledger(prof)
        _check(prof, ledger)
    except ConfigError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out_dir = prof.run_dir / "test"
    manifest = out_dir / "manifest.json"
    if (rc := run_test_flow(a.profile, manifest)) != 0:
        return rc
    paths = json.loads(manifest.read_text())
    figs = figures(prof, paths, out_dir)
    figs["minutes"] = round((time.perf_counter() - t0) / 60.0, 2)
    commit, dirty = _git_commit()
    now = dt.datetime.now(dt.timezone.utc)
    per_object = write_per_object(out_dir / "per_object.parquet", ledger, now, commit)
    entry = {"date": now.isoformat(timespec="seconds"), "commit": commit, "dirty": dirty,
             "profile": prof.name, "profile_hash": profile_hash(prof), "test_set_hash": testset_hash(prof),
             "settings": settings(prof, paths.get("das_points") or {}), "per_object": per_object, "figures": figs}  # fmt: skip
    figs["n_test_reads"] = append_ledger(ledger, entry)
    print((out_dir / "test_report.md").read_text())
    for k, v in figs.items():
        print(f"{k:>22}: {v}")
    print(f"ledger: {ledger} ({figs['n_test_reads']} reads of this test set)")
    print(json.dumps(figs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
