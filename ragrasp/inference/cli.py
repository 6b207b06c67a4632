"""`ragrasp grasp` argparse wiring (kept here so `ragrasp/cli.py` only registers it).

    ragrasp grasp mesh.obj -o g.parquet                 most capable run in storage/, DAS or all types
    ragrasp grasp scan.ply --units mm --up y -o g.npz   a captured partial cloud
    ragrasp grasp mug.stl --run storage/runs/demo --type 1 -k 20 --verify --table bottom -o g.parquet
"""

from __future__ import annotations

import argparse
import os
import sys

__all__ = ["add_parser", "object_and_request", "run"]


def _types(value: str) -> str | list[int]:
    if value == "all":
        return value
    try:
        return [int(v) for v in value.split(",") if v]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--types {value!r}: expected 'all' or comma-separated type ids") from None


def _table(value: str) -> float | str:
    if value == "bottom":
        return value
    try:
        return float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--table {value!r}: expected a height in metres or 'bottom'") from None


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``grasp`` on the ``ragrasp`` sub-command parser."""
    p = subparsers.add_parser("grasp", help="grasps for your own mesh or captured point cloud (GAI inference)",
                              description=__doc__.splitlines()[0])  # fmt: skip
    p.add_argument("input", help="mesh (OBJ/STL/PLY/GLB) or partial cloud (PLY/PCD/NPY/XYZ)")
    p.add_argument("--out", "-o", required=True, help="grasp file (.parquet or .npz); sheet/summary/DGB next to it")
    p.add_argument("--run", help="run directory storage/runs/<profile> or its +Comp checkpoint (default: best in storage)")
    p.add_argument("--storage", default=None, help="storage root searched when --run is not given (default: ./storage)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--type", type=int, dest="type_id", help="one grasp type id for every grasp")
    g.add_argument("--types", type=_types, help="'all' or comma-separated type ids (grasps split evenly)")
    p.add_argument("-k", type=int, default=10, help="number of grasps (default 10)")
    p.add_argument("--units", default="m", choices=("m", "cm", "mm"), help="units of the input file")
    p.add_argument("--up", help="input axis that points up: x, y, z, -x, -y, -z (default z)")
    p.add_argument("--camera", help="cloud only: 4x4 camera-to-world pose (.npy / text file / 16 numbers, metres)")
    p.add_argument("--verify", action="store_true", help="MuJoCo six-force test of every grasp (needs a mesh)")
    p.add_argument("--table", type=_table, help="drop grasps whose hand goes below this tabletop height [m] "
                                                "(input frame, after --up) or 'bottom' (the object's lowest point)")  # fmt: skip
    p.add_argument("--tau", type=float, default=0.5, help="DAS threshold τ (default 0.5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-sheet", action="store_true", help="skip the PNG contact sheet")
    p.add_argument("--no-dgb", action="store_true", help="skip the DexGraspBench layout")
    p.set_defaults(fn=run)
    return p


def object_and_request(args):
    """The validated user object and the request, from parsed ``grasp`` arguments: the one place both
    `ragrasp grasp` and `ragrasp serve` (per HTTP request) turn options into work, so they check alike."""
    from ragrasp.inference.inputs import load_user_object
    from ragrasp.inference.pipeline import GraspRequest

    obj = load_user_object(args.input, args.units, args.up, args.camera)
    req = GraspRequest(k=args.k, type_id=args.type_id, types=args.types, tau=args.tau, seed=args.seed,
                       table_z=args.table, verify=args.verify)  # fmt: skip
    return obj, req


def run(args) -> int:
    """Validate the input, compute, write; errors raise InputError (one line, nothing written)."""
    import torch

    from ragrasp.config import PROJECT_ROOT
    from ragrasp.inference.outputs import output_paths, summary_text, write_outputs
    from ragrasp.inference.pipeline import grasp_object, load_trained
    from ragrasp.inference.runs import resolve_run

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1") or 1))
    output_paths(args.out)  # bad -o before any work
    obj, req = object_and_request(args)
    storage = args.storage or (os.path.join(os.getcwd(), "storage") if os.path.isdir("storage") else PROJECT_ROOT / "storage")
    run_ = resolve_run(args.run, storage)
    loaded = load_trained(run_)
    res = grasp_object(loaded, obj, req, storage_root=run_.run_dir.parent.parent)
    res.timings = {"load run": loaded.seconds, **res.timings}
    paths = write_outputs(res, args.out, sheet=not args.no_sheet, dgb=not args.no_dgb)
    print(summary_text(res, paths))
    sys.stdout.flush()
    return 0
