"""`ragrasp grasp` argparse wiring (kept here so `ragrasp/cli.py` only registers it).

    ragrasp grasp mesh.obj -o g.parquet                 most capable run in storage/, DAS or all types
    ragrasp grasp scan.ply --units mm --up -y -o g.npz  a captured partial cloud
    ragrasp grasp mug.stl --run storage/runs/demo --type 1 -k 20 --verify --table bottom -o g.parquet
    ragrasp grasp toy.obj --size 0.08 -o g.parquet      a mesh of unknown units, rescaled to 8 cm half-diagonal
    ragrasp grasp mug.obj --bundle models/mine -o g.parquet  the models of a bundle (`ragrasp bundle`)

Models: ``--bundle``, else ``--run``, else the most capable run in storage, else the bundle shipped in
``ragrasp/pretrained/demo/`` (`ragrasp.inference.sources`); the summary's ``models:`` line says which.

Order of work (`run`): every argument and output path is checked first (`check_args`: values, the
input file's kind, no output replacing an input or a file this command did not write), then the
input file is read and validated, then the run is found and its ledger / Stage III settings read,
and only then is the model loaded and anything rendered or sampled. Any problem on the way is one
line and exit 2 with nothing written.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["CheckedArgs", "add_parser", "check_args", "join_dash_values", "run"]

#: Options of `ragrasp grasp` whose values may start with '-' (``--up -z``, ``--table -inf``).
DASH_VALUE_OPTIONS = ("--up", "--table", "--tau", "--seed", "--size", "-k", "--type", "--types", "--units")


def join_dash_values(argv: list[str]) -> list[str]:
    """For `ragrasp grasp ...`: ``['--up', '-z']`` -> ``['--up=-z']`` (argparse takes any word that starts
    with one '-' and is not a negative number for an option, so the documented ``--up -z`` and
    ``--table -inf`` would not parse, or not reach the value checks); other commands are unchanged."""
    if not argv or argv[0] != "grasp":
        return list(argv)
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if a in DASH_VALUE_OPTIONS and nxt.startswith("-") and not nxt.startswith("--") and len(nxt) > 1:
            out.append(f"{a}={nxt}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``grasp`` on the ``ragrasp`` sub-command parser. Values are kept as given and checked by
    `check_args` (one-line errors naming the flag), not by argparse types."""
    p = subparsers.add_parser("grasp", help="grasps for your own mesh or captured point cloud (GAI inference)",
                              description=__doc__.splitlines()[0])  # fmt: skip
    p.add_argument("input", help="mesh (OBJ/STL/PLY/GLB/OFF) or partial cloud (PLY/PCD/NPY/XYZ)")
    p.add_argument("--out", "-o", required=True, help="grasp file (.parquet or .npz); sheet/summary/DGB next to it")
    p.add_argument("--run", help="run directory storage/runs/<profile> or its +Comp checkpoint (default: best in storage)")
    p.add_argument("--bundle", help="model bundle folder made by `ragrasp bundle` (default when no run is found: "
                                    "the shipped ragrasp/pretrained/demo)")  # fmt: skip
    p.add_argument("--storage", default=None, help="storage root searched when --run is not given (default: ./storage)")
    p.add_argument("--type", dest="type_id", help="one grasp type id for every grasp")
    p.add_argument("--types", help="'all' or distinct comma-separated type ids (grasps split evenly)")
    p.add_argument("-k", default="10", help="number of grasps, 1-1000 (default 10)")
    p.add_argument("--units", help="units of the input file: m, cm or mm (default m)")
    p.add_argument("--size", help="mesh only: rescale to this AABB half-diagonal [m] (for meshes of unknown units)")
    p.add_argument("--up", help="input axis that points up: x, y, z, -x, -y, -z (default z)")
    p.add_argument("--camera", help="cloud only: 4x4 camera-to-world pose (.npy / text file / 16 numbers, metres)")
    p.add_argument("--verify", action="store_true", help="MuJoCo six-force test of every grasp (needs a mesh)")
    p.add_argument("--table", help="drop grasps whose hand goes below this tabletop height [m] "
                                   "(input frame, after --up) or 'bottom' (the object's lowest point)")  # fmt: skip
    p.add_argument("--tau", default="0.5", help="DAS probability threshold τ >= 0 (default 0.5)")
    p.add_argument("--seed", default="0", help="random seed, 0-4294967295 (default 0)")
    p.add_argument("--no-sheet", action="store_true", help="skip the PNG contact sheet")
    p.add_argument("--no-dgb", action="store_true", help="skip the DexGraspBench layout")
    p.add_argument("--glb", metavar="DIR", help="also write one glTF binary 3D scene per grasp (hand + object) into DIR")
    p.set_defaults(fn=run)
    return p


@dataclass(frozen=True)
class CheckedArgs:
    """The command's arguments after `check_args`: input kind, the request, the output paths, and the
    files the command reads (never to be replaced)."""

    kind: str
    request: object  # GraspRequest
    paths: dict
    inputs: tuple[Path, ...]
    storage: Path


def _storage(value: str | None) -> Path:
    from ragrasp import PROJECT_ROOT
    from ragrasp.inference.errors import InputError

    if value is not None:
        if not Path(value).is_dir():
            raise InputError(f"--storage {value}: no such folder; expected a storage root holding runs/")
        return Path(value)
    return Path(os.getcwd()) / "storage" if os.path.isdir("storage") else PROJECT_ROOT / "storage"


def check_args(args) -> CheckedArgs:
    """Every argument and output path checked; reads no geometry (a PLY header at most)."""
    from ragrasp.inference.inputs import check_object_args
    from ragrasp.inference.outputs import check_outputs
    from ragrasp.inference.request import check_request

    kind = check_object_args(args.input, args.units, args.up, args.camera, args.size)
    req = check_request(args.k, args.type_id, args.types, args.tau, args.seed, args.table, args.verify, kind)
    inputs = [Path(args.input)]
    if args.camera is not None and Path(args.camera).is_file():
        inputs.append(Path(args.camera))
    paths = check_outputs(args.out, inputs, sheet=not args.no_sheet, dgb=not args.no_dgb, glb=args.glb)
    storage = _storage(args.storage)
    if args.run is not None and not Path(args.run).exists():
        from ragrasp.inference.errors import InputError

        raise InputError(f"--run {args.run}: no such run directory or checkpoint")
    if args.bundle is not None and args.run is not None:
        from ragrasp.inference.errors import InputError

        raise InputError(f"--run {args.run} and --bundle {args.bundle}: expected one of them")
    if args.bundle is not None and not (Path(args.bundle) / "manifest.json").is_file():
        from ragrasp.inference.errors import InputError

        raise InputError(f"--bundle {args.bundle}: no manifest.json there; expected a folder made by `ragrasp bundle`")
    return CheckedArgs(kind, req, paths, tuple(inputs), storage)


def _checked_object(companion, c: CheckedArgs):
    """The user's object, refused (InputError) when ``--table`` is at or above its top."""
    from ragrasp.inference.inputs import check_table

    obj = companion.object()
    check_table(obj, c.request.table_z)
    return obj


def _load_run(args, c: CheckedArgs, companion):
    """(run, request with the run's Stage III settings, loaded run): everything that does not need the object.
    Without a companion process reading the object, it is read (and checked) first, as the order of errors wants."""
    from ragrasp.inference.outputs import check_outputs
    from ragrasp.inference.request import check_run_types
    from ragrasp.inference.sources import load_source, resolve_source, source_settings, source_types

    if not companion.in_child:
        _checked_object(companion, c)
    run_ = resolve_source(args.run, args.bundle, c.storage)
    check_outputs(args.out, c.inputs, sheet=not args.no_sheet, dgb=not args.no_dgb, inside_forbidden=[run_.run_dir],
                  glb=args.glb)  # fmt: skip
    check_run_types(c.request, run_.name, source_types(run_))
    req = c.request.with_settings(source_settings(run_))

    import torch

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1") or 1))
    return run_, req, load_source(run_)


def run(args) -> int:
    """Check, read the input, find the run, compute, write; errors raise InputError (one line, nothing written).

    The object is read (and its view and the sheet's renderer readied) in a forked companion process
    while this one loads the run (`ragrasp.inference.companion`); a bad object file is reported before a
    bad run, as when it was read first."""
    c = check_args(args)
    from ragrasp.inference.companion import Companion
    from ragrasp.inference.errors import InputError

    companion = Companion((args.input, args.units, args.up, args.camera, args.size),
                          (c.request.n_view_points, c.request.seed), sheet=not args.no_sheet)  # fmt: skip
    try:
        try:
            run_, req, loaded = _load_run(args, c, companion)
            obj = _checked_object(companion, c)
        except InputError:
            _checked_object(companion, c)  # the object's own error, if it has one, comes first
            raise
        from ragrasp.inference.outputs import summary_text, write_outputs
        from ragrasp.inference.pipeline import grasp_object
        from ragrasp.inference.sources import storage_for

        res = grasp_object(loaded, obj, req, storage_root=storage_for(run_, c.storage))
        res.timings = {"load run": loaded.seconds, **res.timings}
        paths = write_outputs(res, args.out, sheet=not args.no_sheet, dgb=not args.no_dgb, inputs=c.inputs,
                              inside_forbidden=[run_.run_dir], draw_contact_sheet=companion.contact_sheet,
                              glb=args.glb)  # fmt: skip
    finally:
        companion.close()
    print(summary_text(res, paths))
    sys.stdout.flush()
    _skip_final_collection()
    return 0


def _skip_final_collection() -> None:
    """The process ends after this: freeze the garbage collector's objects so the interpreter's final
    collections do not walk torch's and MuJoCo's millions of them (0.5 s of every one-shot command,
    measured; atexit handlers, flushes and closes still run as usual)."""
    import gc

    gc.freeze()
