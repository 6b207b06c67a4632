"""`ragrasp bundle` argparse wiring (stdlib imports only, so `ragrasp --help` stays fast).

    ragrasp bundle --run storage/runs/demo -o ragrasp/pretrained/demo --max-mb 25

Packs a finished run's inference models into a checksummed bundle (`ragrasp.inference.bundle.pack`) that
`ragrasp grasp --bundle DIR` / `ragrasp serve --bundle DIR` read, and prints its size and contents.
"""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``bundle`` on the ``ragrasp`` sub-command parser."""
    p = subparsers.add_parser("bundle", help="pack a finished run's inference models into a checksummed bundle",
                              description="Pack what `ragrasp grasp` / `serve` need from a finished run (+Comp model, "
                                          "DAS selector, retrieval index, D^succ and its training views, Stage III, "
                                          "hand and evaluator settings) into a new folder: safetensors / .npy / JSON "
                                          "files and a manifest.json with every file's sha256.")  # fmt: skip
    p.add_argument("--run", required=True, help="the finished run's folder, storage/runs/<profile>")
    p.add_argument("--out", "-o", required=True, help="new (or empty) folder for the bundle")
    p.add_argument("--max-mb", type=float, help="refuse (nothing written) a bundle over this many MB (10^6 bytes), "
                                                "e.g. 25 for the shipped one")  # fmt: skip
    p.set_defaults(fn=run)
    return p


def run(args) -> int:
    from ragrasp.inference.bundle.pack import make_bundle

    out, manifest = make_bundle(args.run, args.out, args.max_mb)
    c, size = manifest["contents"], manifest["total_bytes"]
    print(f"ragrasp bundle: {out} ({size / 1e6:.2f} MB, {len(manifest['files'])} files + manifest.json): profile "
          f"{manifest['profile']}, run commit {manifest['run_commit'] or 'unknown'}, types {c['types']}, "
          f"DAS {'yes' if c['das'] else 'no'}, {c['indexed_scenes']} indexed scenes, {c['dsucc_grasps']} D^succ grasps, "
          f"views of {c['scenes_with_views']} scenes")  # fmt: skip
    for name, f in sorted(manifest["files"].items(), key=lambda kv: -kv[1]["bytes"]):
        print(f"  {f['bytes'] / 1e6:8.3f} MB  {name}  sha256 {f['sha256'][:16]}")
    return 0
