"""The `ragrasp` command. Library calls only (no Prefect); `pipeline` runs the Prefect flow.

Every heavy library is imported inside the sub-command that needs it, and arguments and `--profile`
are checked before that, so `ragrasp --help` and argument errors cost a fraction of a second.

    ragrasp objects  --profile tiny                 build the object set, write its manifest
    ragrasp views    --profile tiny                 render partial point clouds into storage/
    ragrasp heuristic-grasps --profile tiny -o g.parquet  the built-in heuristic grasp set (not `grasp`)
    ragrasp evaluate g.parquet --profile tiny       physics test + metrics -> results Parquet
    ragrasp render   g.parquet --index 0 -o a.png   PNG of a grasp (hand + object)
    ragrasp import dgb SRC --root R [--profile P --revalidate N|all]  peer files -> store (+ verdicts)
    ragrasp evaluate ROOT --profile P                judge a store's unjudged grasps, verdicts -> its shards
    ragrasp export --root R -o OUT [--format dgb]   store -> DexGraspBench layout
    ragrasp export --root R -o OUT --format hf      store -> Parquet + card (datasets.load_dataset reads it)
    ragrasp dataset validate|upgrade|describe ROOT  check a store against meta/info.json / convert / re-describe
    ragrasp grasp mesh.obj -o g.parquet             grasps for your own object (ragrasp.inference)
    ragrasp serve --run R --port 8765               the same over local HTTP, run loaded once (robot cells)
    ragrasp pipeline --profile tiny [--runner dask --dask-address ADDR]   python -m flows.full_pipeline
    ragrasp bench evaluator                         python -m ragrasp.bench.evaluator
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

from ragrasp.errors import RagraspError, one_line


def _profile(args):
    from ragrasp.config import load_profile
    from ragrasp.objects.packages import check_installed

    prof = load_profile(args.profile)
    check_installed(prof.objects)  # a source's missing package: one line and exit 2 before any work
    return prof


def cmd_objects(args) -> int:
    from ragrasp.objects.library import build_object_set
    from ragrasp.objects.manifest import write_manifest

    prof = _profile(args)
    objects = build_object_set(prof.objects)
    out = Path(args.out) if args.out else prof.run_dir / "objects_manifest.parquet"
    write_manifest(objects.manifest, out)
    print(f"{len(objects.object_ids)} objects, {len(objects)} scenes, {len(objects.bad)} bad -> {out}")
    for bad in objects.bad[:10]:
        print(f"  bad: {bad.object_id}: {bad.reason}")
    return 0


def cmd_views(args) -> int:
    from ragrasp.objects.library import build_object_set
    from ragrasp.perception.store import ensure_views

    prof = _profile(args)
    root = Path(args.out) if args.out else prof.pointcloud_root
    for asset in build_object_set(prof.objects):
        v = ensure_views(root, asset, n_views=prof.perception.n_views, n_points=prof.perception.n_points,
                         seed=prof.perception.seed, backend=prof.perception.backend)  # fmt: skip
        print(f"{asset.scene_id}: {v.points.shape} via {v.backend}")
    print(f"views in {root}")
    return 0


def cmd_heuristic_grasps(args) -> int:
    from ragrasp.objects.library import build_object_set
    from ragrasp.sim.grasp_set import GraspSet, save_grasp_set
    from ragrasp.synthesis.heuristic import power_grasps

    prof = _profile(args)
    cfg = prof.builtin_grasps
    sets = [power_grasps(a, cfg.per_scene, seed=cfg.seed + k) for k, a in enumerate(build_object_set(prof.objects))]
    out = save_grasp_set(GraspSet.concatenate(sets), args.out)
    print(f"{sum(len(s) for s in sets)} grasps -> {out}")
    return 0


def cmd_evaluate(args) -> int:
    if _is_dataset_root(Path(args.grasps)):
        return _evaluate_store(args)
    start = time.perf_counter()
    out = _results_path(_grasp_path(args.grasps), Path(args.out) if args.out else None)  # before heavy imports
    from ragrasp.atomic import write_parquet
    from ragrasp.objects.library import build_object_set
    from ragrasp.sim.evaluator import evaluate_grasp_set
    from ragrasp.sim.grasp_set import load_grasp_set
    from ragrasp.sim.metrics import aggregate, per_scene
    from ragrasp.sim.report import metrics_markdown

    prof = _profile(args)
    grasps = load_grasp_set(args.grasps)
    objects = build_object_set(prof.objects).get
    with _progress_bar(len(grasps), "evaluate", quiet=args.quiet) as bar:
        results = evaluate_grasp_set(grasps, objects, prof.evaluation.protocol,
                                     workers=args.workers or prof.evaluation.workers,
                                     progress=None if bar.disable else bar.update)  # fmt: skip
    write_parquet(results, out)
    print(metrics_markdown(f"evaluation of {args.grasps}", aggregate(results), per_scene(results)))
    print(evaluate_summary(results, time.perf_counter() - start, out))
    return 0


def _is_dataset_root(path: Path) -> bool:
    """A grasp store (``shards/`` or a manifest) rather than a grasp file / folder."""
    return path.is_dir() and ((path / "shards").is_dir() or (path / "manifest.parquet").is_file())


def _evaluate_store(args) -> int:
    """`evaluate ROOT`: judge the store's unjudged grasps, verdicts written back into its shards."""
    from ragrasp.dataset.verdicts import evaluate_store_objects

    prof = _profile(args)
    out = _results_path(Path(args.grasps), Path(args.out)) if args.out else None
    report = evaluate_store_objects(args.grasps, prof.objects, prof.evaluation.protocol, n=args.sample,
                                    seed=args.seed, workers=args.workers or prof.evaluation.workers)  # fmt: skip
    results = report.results()
    if out is not None and results is not None:
        from ragrasp.atomic import write_parquet

        write_parquet(results, out)
    print(report.line() + (f"; per-grasp results -> {out}" if out is not None and results is not None else ""))
    return 0


def _progress_bar(total: int, desc: str, *, quiet: bool):
    """A tqdm bar on stderr with counts and ETA; off with `quiet` or when stderr is not a terminal
    (logs and pipes get the summary line only, not carriage-return noise)."""
    from tqdm import tqdm

    show = not quiet and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit="grasp", file=sys.stderr, disable=not show, dynamic_ncols=True)


def evaluate_summary(results, wall_s: float, out: Path) -> str:
    """The one line `ragrasp evaluate` ends with: grasps, GSR, wall time, where the rows went."""
    n = results.num_rows
    ok = sum(bool(v) for v in results.column("success").to_pylist())
    gsr = f"GSR {ok / n:.1%} ({ok}/{n})" if n else "GSR n/a"
    return f"evaluated {n} grasps: {gsr}, wall {wall_s:.1f} s; per-grasp results -> {out}"


def _grasp_path(value: str) -> Path:
    """A missing grasp file fails before the profile and the simulator load (`load_grasp_set`'s message)."""
    path = Path(value)
    if not path.exists():
        raise RagraspError(f"{path}: grasp file does not exist")
    return path


def _results_path(grasps: Path, out: Path | None) -> Path:
    """Where `evaluate` writes; refuses paths that would overwrite or pollute its input."""
    out = out if out is not None else grasps.with_suffix("").with_name(grasps.stem + "_results.parquet")
    src, dst = grasps.resolve(), out.resolve()
    if dst == src:
        raise RagraspError(f"-o {out}: is the grasp file being evaluated; choose another output file")
    if src.is_dir() and src in dst.parents:
        raise RagraspError(f"-o {out}: is inside the grasp folder {grasps} (it would be read as grasps next time)")
    if dst.is_dir():
        raise RagraspError(f"-o {out}: is a directory; expected a .parquet file path")
    if dst.suffix != ".parquet":
        raise RagraspError(f"-o {out}: expected a .parquet file name for the per-grasp results")
    return out


def _render_out(value: str) -> Path:
    """`render -o`: the format comes from the suffix (.png picture, .glb 3D scene); anything else fails first."""
    out = Path(value)
    if out.suffix.lower() not in (".png", ".glb"):
        raise RagraspError(f"-o {out}: expected a .png (picture) or .glb (glTF binary 3D scene) file name")
    if out.is_dir():
        raise RagraspError(f"-o {out}: is a directory; expected a .png or .glb file name")
    return out


def cmd_render(args) -> int:
    _grasp_path(args.grasps)
    out_path = _render_out(args.out)
    from ragrasp.objects.library import build_object_set
    from ragrasp.sim.grasp_set import load_grasp_set

    prof = _profile(args)
    grasps = load_grasp_set(args.grasps)
    if args.record is not None:
        matches = [i for i, r in enumerate(grasps.record_ids) if r == args.record]
        if not matches:
            raise RagraspError(f"{args.grasps}: no record {args.record!r}; first ids: {grasps.record_ids[:5].tolist()}")
        index = matches[0]
    else:
        index = args.index
        if not 0 <= index < len(grasps):
            raise RagraspError(f"{args.grasps}: index {index} out of range (0..{len(grasps) - 1})")
    asset = build_object_set(prof.objects).get(str(grasps.object_ids[index]), float(grasps.scales[index]))
    pose = getattr(grasps, args.pose)[index]
    if out_path.suffix.lower() == ".glb":
        from ragrasp.sim.grasp_mesh import save_grasp_glb

        meta = {"record_id": str(grasps.record_ids[index]), "object_id": asset.object_id, "scale": asset.scale,
                "pose": args.pose, "source": str(args.grasps), "units": "m", "frame": "object frame, +z up"}  # fmt: skip
        out = save_grasp_glb(asset, pose, out_path, meta)
    else:
        from ragrasp.sim.render import save_grasp_png

        out = save_grasp_png(asset, pose, out_path, size=(args.size, args.size))
    print(f"{grasps.record_ids[index]} ({args.pose}) -> {out}")
    return 0


def cmd_import(args) -> int:
    from ragrasp.dataset.importers import import_dataset

    if args.revalidate and args.profile is None:
        raise RagraspError("--revalidate needs --profile: the profile whose objects (mesh folder and scales) the "
                           "grasps belong to; nothing written")  # fmt: skip
    prof = _profile(args) if args.profile is not None else None
    report = import_dataset(args.format, args.src, args.root, clip=args.clip, overwrite=args.overwrite,
                            type_id=args.type, objects=prof.objects if prof else None)  # fmt: skip
    print(report.summary())
    for rej in report.rejected[:10]:
        print(f"  rejected: {rej.file}: {rej.reason}" + (f" ({rej.key})" if rej.key else ""))
    if args.revalidate:
        from ragrasp.dataset.verdicts import evaluate_store_objects

        n = None if args.revalidate == "all" else int(args.revalidate)
        verdicts = evaluate_store_objects(args.root, prof.objects, prof.evaluation.protocol, n=n, seed=args.seed,
                                          scene_ids=report.shards, workers=prof.evaluation.workers)  # fmt: skip
        print(verdicts.line())
    return 0


def cmd_export(args) -> int:
    if args.format == "hf":
        from ragrasp.dataset.hf_export import export_hf

        info = export_hf(args.root, args.out, only_valid=args.only_valid)
        print(f"{info['counts']['n_rows']} grasps from {info['counts']['n_scenes']} scenes -> {args.out} "
              "(Parquet + card: datasets.load_dataset('parquet', data_files=OUT/data/grasps-*.parquet))")  # fmt: skip
        return 0
    from ragrasp.dataset.exporters import export_dgb

    written = export_dgb(args.root, args.out, only_valid=args.only_valid)
    print(f"{sum(len(v) for v in written.values())} grasps from {len(written)} shards -> {args.out} (DexGraspBench layout)")
    return 0


def cmd_dataset(args) -> int:
    """validate: exit 2 with the first mismatch; upgrade: convert an old format; describe: re-describe."""
    if args.action == "validate":
        from ragrasp.dataset.validate import validate_store

        print(validate_store(args.root).line())
        return 0
    from ragrasp.dataset.upgrade import describe, upgrade_store

    print(upgrade_store(args.root) if args.action == "upgrade" else describe(args.root))
    return 0


def _count_or_all(text: str) -> int | str:
    if text == "all":
        return text
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"expected a number of grasps or 'all', got {text!r}")
    return int(text)


def pipeline_argv(args) -> list[str]:
    """The `python -m flows.full_pipeline` command line; runner flags as `flows.runners.add_runner_args`
    names them, passed only when given (the profile's ``execution`` section decides otherwise)."""
    argv = [sys.executable, "-m", "flows.full_pipeline", "--profile", args.profile]
    if args.runner:
        argv += ["--runner", args.runner]
    if args.dask_address:
        argv += ["--dask-address", args.dask_address]
    return argv


def cmd_pipeline(args) -> int:
    _profile(args)  # a bad profile: one line and exit 2 here, not a traceback from the flow process
    return subprocess.call(pipeline_argv(args))


def cmd_bench(args) -> int:
    if args.which == "evaluator":
        from ragrasp.bench.evaluator import main as bench_main

        bench_main(args.rest)
    return 0


def build_parser() -> argparse.ArgumentParser:
    from ragrasp.profiles import profile_help  # light: the names of the YAML files, nothing parsed

    ap = argparse.ArgumentParser(prog="ragrasp", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)

    def add(name, fn, help_):
        p = sub.add_parser(name, help=help_)
        p.set_defaults(fn=fn)
        if name not in ("bench", "dataset"):  # a store carries its own description: no profile to read
            p.add_argument("--profile", default="tiny", help=profile_help())
        return p

    add("objects", cmd_objects, "build the object set and its Parquet manifest").add_argument("--out", "-o")
    add("views", cmd_views, "render partial point clouds").add_argument("--out", "-o", help="point-cloud root")
    p = add("heuristic-grasps", cmd_heuristic_grasps, "write the built-in heuristic grasp set (close-until-contact power grasps)")
    p.add_argument("--out", "-o", required=True)
    p = add("evaluate", cmd_evaluate, "evaluate a grasp file/folder, or a dataset root (verdicts written back), in MuJoCo")
    p.add_argument("grasps", help="grasp file/folder, or a dataset root (shards/): its unjudged grasps are evaluated once")
    p.add_argument("--out", "-o")
    p.add_argument("--workers", type=int)
    p.add_argument("--sample", type=int, help="dataset root only: evaluate a seeded sample of N unjudged grasps")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", "-q", action="store_true", help="no progress bar (it is also off when stderr is not a terminal)")
    p = add("render", cmd_render, "render a grasp to PNG, or write it as a glTF 3D scene (-o x.glb)")
    p.add_argument("grasps")
    p.add_argument("--index", type=int, default=0)
    p.add_argument("--record")
    p.add_argument("--pose", choices=("pregrasp", "grasp", "squeeze"), default="squeeze")
    p.add_argument("--size", type=int, default=320, help="PNG only: pixels per view")
    p.add_argument("--out", "-o", required=True, help="a.png (4 views side by side) or a.glb (hand + object, glTF binary)")
    p = add("import", cmd_import, "import DexGraspBench / Dexonomy / BODex grasp files into a dataset root")
    p.add_argument("format", choices=("dgb", "dexonomy", "bodex"))
    p.add_argument("src")
    p.add_argument("--root", required=True, help="dataset root (holds shards/ and the manifests)")
    p.add_argument("--clip", action="store_true", help="clip joints to our limits instead of rejecting")
    p.add_argument("--overwrite", action="store_true")
    p.add_argument("--revalidate", type=_count_or_all, default=0, metavar="N|all",
                   help="evaluate N sampled (or all) imported grasps in our evaluator, verdicts written back; needs --profile")
    p.add_argument("--type", type=int, help="grasp type id (1-33) for grasps whose files carry no type label")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(profile=None)
    p = add("export", cmd_export, "export a dataset root: DexGraspBench layout (dgb) or Parquet + dataset card (hf)")
    p.add_argument("--root", required=True)
    p.add_argument("--out", "-o", required=True)
    p.add_argument("--format", choices=("dgb", "hf"), default="dgb",
                   help="dgb (default): DexGraspBench per-grasp .npy files; hf: Parquet + card for datasets.load_dataset")
    p.add_argument("--only-valid", action="store_true")
    p.set_defaults(profile=None)
    p = add("dataset", cmd_dataset, "check a dataset store against its description, convert an old format, re-describe")
    p.add_argument("action", choices=("validate", "upgrade", "describe"),
                   help="validate: sha256, counts, dtypes and shapes vs meta/info.json (exit 2 on a mismatch); "
                        "upgrade: convert an old format version; describe: rewrite meta/info.json + README.md")
    p.add_argument("root", help="dataset root (holds shards/, the manifests, meta/info.json)")
    from ragrasp.inference.cli import add_parser as add_grasp_parser

    add_grasp_parser(sub)
    from ragrasp.inference.serve import add_parser as add_serve_parser

    add_serve_parser(sub)
    from ragrasp.inference.bundle.cli import add_parser as add_bundle_parser

    add_bundle_parser(sub)
    p = add("pipeline", cmd_pipeline, "run the Prefect full pipeline")
    p.add_argument("--runner", choices=("process", "dask"), help="override the profile's execution.runner")
    p.add_argument("--dask-address", metavar="ADDR", help="run the fan-outs on this Dask scheduler (tcp://host:8786)")
    p = add("bench", cmd_bench, "benchmarks")
    p.add_argument("which", choices=("evaluator",))
    p.add_argument("rest", nargs=argparse.REMAINDER)
    return ap


def main(argv: list[str] | None = None) -> int:
    from ragrasp.inference.cli import join_dash_values  # `--up -z`: a value starting with '-'

    args = build_parser().parse_args(join_dash_values(list(sys.argv[1:] if argv is None else argv)))
    try:
        if getattr(args, "profile", None) is not None:  # a bad --profile fails here, before any heavy import
            from ragrasp.profiles import find_profile

            find_profile(args.profile)
        return args.fn(args)
    except RagraspError as exc:
        print(f"ragrasp {args.command}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file where a folder is expected, permissions, a full disk: name the path
        where = " -> ".join(str(f) for f in (exc.filename, exc.filename2) if f is not None)
        print(f"ragrasp {args.command}: error: {where + ': ' if where else ''}{exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
