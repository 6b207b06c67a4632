"""Peer-format fixture for the imported-dataset path (`tiny_import`), made offline from our own data.

    python -m ragrasp.testing.make_fixture --profile tiny --out storage/fixtures/tiny_import

writes ``<out>/meshes/<prefix><object_id>.obj`` (each object of the profile's set as a mesh file,
normalised like every ragrasp object) and ``<out>/dgb/graspdata/...`` (the profile's Stage 0 grasps
in DexGraspBench's layout, by `export_dgb`, with ``obj_path = meshes/<prefix><object_id>`` so each
grasp matches its mesh file). The grasps come from the profile's own Stage 0 store when its run has
one (CI runs the tiny pipeline first), else Stage 0 is synthesized here (minutes). Why a generator
and no committed files: no third-party data in the repository, and the fixture follows the code.

The object ids get a prefix (default ``peer_``) so the imported run's scenes never share point
clouds or caches with the run they were made from. A finished fixture (``fixture.json``) is left
alone unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
from pathlib import Path

from ragrasp.atomic import atomic_path
from ragrasp.errors import RagraspError

MARKER = "fixture.json"


def _stage0_store(prof, work: Path) -> Path:
    """The profile's Stage 0 store, or one synthesized into `work` when its run has none."""
    from ragrasp.dataset.store import list_shards, write_shard

    if list_shards(prof.dataset_root):
        return prof.dataset_root
    from ragrasp.objects.library import build_object_set
    from ragrasp.synthesis.shard import result_to_shard
    from ragrasp.synthesis.synthesizer import synthesize_scene
    from ragrasp.synthesis.templates import DEFAULT_TYPES

    cfg = prof.synthesis
    for asset in build_object_set(prof.objects):
        result = synthesize_scene(asset, cfg.types or DEFAULT_TYPES, cfg.n_inits, seed=cfg.seed,
                                  protocol=prof.evaluation.protocol, config=cfg.synthesizer)  # fmt: skip
        write_shard(work, result_to_shard(result, asset), overwrite=True)
        print(f"synthesized {asset.scene_id}: {len(result.grasps)} grasps", flush=True)
    return work


def make_fixture(profile: str, out: str | Path, *, prefix: str = "peer_", overwrite: bool = False) -> dict:
    """Write the mesh folder and the DGB files (module docstring); returns what `fixture.json` records."""
    from ragrasp.config import load_profile
    from ragrasp.dataset.exporters import export_shard_dgb
    from ragrasp.dataset.store import iter_shards
    from ragrasp.objects.library import build_object_set

    out = Path(out)
    if (out / MARKER).is_file() and not overwrite:
        info = json.loads((out / MARKER).read_text())
        print(f"fixture already made: {out} ({info['n_grasps']} grasps, {len(info['objects'])} meshes); --overwrite to redo")
        return info
    if out.exists() and any(out.iterdir()) and not (out / MARKER).is_file():
        raise RagraspError(f"--out {out}: exists and is not a fixture folder made by this command; choose another")
    prof = load_profile(profile)
    for sub in ("meshes", "dgb", ".stage0"):
        shutil.rmtree(out / sub, ignore_errors=True)
    (out / "meshes").mkdir(parents=True, exist_ok=True)
    objects = []
    for asset in build_object_set(prof.objects):
        target = out / "meshes" / f"{prefix}{asset.object_id}.obj"
        if not target.exists():
            with atomic_path(target) as tmp:
                asset.surface_mesh.export(tmp, file_type="obj")
            objects.append(f"{prefix}{asset.object_id}")
    store = _stage0_store(prof, out / ".stage0")
    n = 0
    for data in iter_shards(store):
        renamed = dataclasses.replace(data, object_id=f"{prefix}{data.object_id}")
        n += len(export_shard_dgb(renamed, out / "dgb", obj_path=f"meshes/{renamed.object_id}", only_valid=True))
    shutil.rmtree(out / ".stage0", ignore_errors=True)
    if not n:
        raise RagraspError(f"{store}: no valid Stage 0 grasp to export; the fixture would be empty")
    info = {"profile": prof.name, "from": str(store), "scales": list(prof.objects.scales), "objects": objects,
            "n_grasps": n, "format": "dgb"}  # fmt: skip
    with atomic_path(out / MARKER) as tmp:
        Path(tmp).write_text(json.dumps(info, indent=1))
    print(f"fixture: {len(objects)} meshes -> {out / 'meshes'}, {n} grasps (DexGraspBench layout) -> {out / 'dgb'}")
    return info


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="tiny", help="the profile whose objects and Stage 0 grasps to export")
    ap.add_argument("--out", required=True, help="fixture folder (meshes/, dgb/, fixture.json)")
    ap.add_argument("--prefix", default="peer_", help="object id prefix of the mesh files (default peer_)")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args(argv)
    try:
        make_fixture(args.profile, args.out, prefix=args.prefix, overwrite=args.overwrite)
    except RagraspError as exc:
        print(f"make_fixture: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
