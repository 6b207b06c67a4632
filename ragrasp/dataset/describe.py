"""A store's machine-readable self-description, ``<root>/meta/info.json``, and when it is (re)written.

Why: a store is Zarr shards and Parquet tables that only ragrasp's code explained; a person given
one asked which frame a pose is in, which joint a column is, whether a file is the one that was
written. `describe_store` answers that in one JSON file, in the spirit of LeRobot's
``meta/info.json``: the codebase and format version, every per-grasp feature (dtype, shape, unit,
frame, component names: the 22 Shadow Hand joints, the w-x-y-z quaternion), counts per object and
grasp type (from the manifest), a sha256 and size per data file, and the generating commit and
config. `write_description` writes it (and the human card, `ragrasp.dataset.card`) atomically after
the manifest, whenever a stage finishes writing a store (Stage 0, an import, D^succ, the flywheel's
union store, verdicts written back).

Determinism: a store whose files and generator config did not change keeps its description byte for
byte (the commit recorded is the one that wrote the data, not the last one that looked at it), so
tasks keyed on a store folder's content are not invalidated by a rerun served from the cache.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from pathlib import Path

import numpy as np

from ragrasp.atomic import write_text
from ragrasp.dataset.format_version import CARD_FILE, FORMAT_VERSION, INFO_FILE, META_DIR, read_info
from ragrasp.dataset.manifest import MANIFEST_FILE, SCENES_FILE, build_manifest
from ragrasp.dataset.schema import (
    METRIC_FIELDS,
    POSE_DTYPE,
    POSE_FIELDS,
    RECORD_FIELDS,
    REJECTED_FIELDS,
    SCHEMA_VERSION,
    TYPE_NAMES,
    UNTYPED,
)
from ragrasp.dataset.store import SHARDS_DIR
from ragrasp.errors import StoreError
from ragrasp.hand.constants import JOINT_NAMES, POSE_DIM

__all__ = ["CONVENTIONS", "POSE_NAMES", "count_summary", "data_files", "describe_store", "feature_dtype", "features",
           "generator_info", "sha256_file", "write_description"]  # fmt: skip

#: The 29 components of a stored pose, in order.
POSE_NAMES: tuple[str, ...] = ("wrist_x", "wrist_y", "wrist_z", "wrist_qw", "wrist_qx", "wrist_qy", "wrist_qz",
                               *JOINT_NAMES)  # fmt: skip
POSE_UNITS: tuple[str, ...] = ("m",) * 3 + ("1",) * 4 + ("rad",) * len(JOINT_NAMES)
assert len(POSE_NAMES) == POSE_DIM

CONVENTIONS = {
    "length_unit": "m",
    "angle_unit": "rad (joints); delta_angle in degrees",
    "pose_frame": "object frame: origin at the centre of the object's axis-aligned bounding box, axes of the "
                  "normalised mesh, metres (the object is scaled so its AABB half-diagonal equals 'scale')",
    "wrist_frame": "the gymnasium-robotics robot0:palm body frame: fingers point +z, the palm faces -y, origin at "
                   "the palm base (DexGraspBench/BODex roots sit 0.034 m below it along z)",
    "quaternion_order": "wxyz (scalar first), unit norm",
    "joint_order": "MuJoCo tree order (= DexGraspBench order), gymnasium-robotics names (J0 = distal)",
    "hand": "Shadow Dexterous Hand, right, floating wrist (gymnasium-robotics model)",
    "scene_id": "'<object_id>/scaleSSS', SSS = scale in millimetres",
}  # fmt: skip

_METRIC_INFO = {
    "delta_pos": ("m", "object displacement under the evaluator's disturbance (100 = penetration failure)"),
    "delta_angle": ("deg", "object rotation under the evaluator's disturbance (100 = penetration failure)"),
    "pd": ("m", "hand-object penetration depth at the grasp pose"),
    "spd": ("m", "hand self-penetration depth"),
    "contact_num": ("count", "hand bodies in contact (|dist| < 0.002 m); -1 = not evaluated"),
    "contact_dist": ("m", "mean over the 5 fingers of the clipped nearest contact distance"),
    "cdc": ("m", "contact distance consistency: max - min finger distance"),
}
_RECORD_INFO = {
    "type_id": "grasp type, Dexonomy / Feix numbering 1-33 (see grasp_types); 0 = untyped",
    "record_id": "provenance: the synthesis attempt id, the model sample, or '<file>#<index>' of an import",
    "source": "'synth' (Stage 0), 'model' (D^succ) or 'import:<format>'",
    "evaluated": "our MuJoCo evaluator judged this grasp",
    "success": "our evaluator's verdict (False when not evaluated)",
    "source_success": "the source's own success flag: 1 / 0, -1 = none",
    "fail_stage": "the evaluator stage that failed, '' when it passed or was not evaluated",
}
_REJECTED_INFO = {
    "record_id": "the attempt / record that did not become a stored grasp",
    "type_id": "its grasp type (0 = untyped)",
    "stage": "where it stopped, e.g. 'fit', 'refine', 'evaluator' (synthesis) or 'import'",
    "reason": "short code, e.g. 'joint_limits', 'penetration'",
    "detail": "human-readable detail ('' when none)",
}
_POSE_INFO = {
    "pregrasp": "the open hand before closing (where the evaluator starts)",
    "grasp": "the grasp pose (fingers on the surface)",
    "squeeze": "the squeeze target the controller drives to (the grasp closed further)",
}


def feature_dtype(kind: object) -> str:
    """The description's dtype name of a schema entry or a numpy dtype: 'string' for any text kind."""
    if kind == "str":
        return "string"
    dt = np.dtype(kind)  # type: ignore[arg-type]
    return "string" if dt.kind in "TOU" else str(dt)


def features() -> dict[str, dict]:
    """Every per-grasp array of a shard (and the ``rejected/`` sub-group's), with dtype, shape per row,
    unit, frame and names: the contract `ragrasp dataset validate` checks the arrays against."""
    out: dict[str, dict] = {}
    for key in POSE_FIELDS:
        out[key] = {"dtype": str(POSE_DTYPE), "shape": [POSE_DIM], "names": list(POSE_NAMES), "units": list(POSE_UNITS),
                    "frame": "object", "quaternion_order": "wxyz", "description": _POSE_INFO[key]}  # fmt: skip
    for key, kind in RECORD_FIELDS.items():
        out[key] = {"dtype": feature_dtype(kind), "shape": [], "description": _RECORD_INFO[key]}
    for key, (dtype, fill) in METRIC_FIELDS.items():
        unit, text = _METRIC_INFO[key]
        fill_value = None if isinstance(fill, float) and np.isnan(fill) else fill
        out[key] = {"dtype": str(dtype), "shape": [], "unit": unit, "fill_when_not_evaluated": fill_value,
                    "description": text}  # fmt: skip
    for key, kind in REJECTED_FIELDS.items():
        out[f"rejected/{key}"] = {"dtype": feature_dtype(kind), "shape": [], "description": _REJECTED_INFO[key]}
    return out


def sha256_file(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def data_files(root: str | os.PathLike) -> dict[str, dict]:
    """{relative path: {sha256, bytes}} of every data file of the store: all non-hidden files under
    ``shards/`` and the two manifests (the description and the card describe them, so are not listed)."""
    root = Path(root)
    found = [p for p in (root / SHARDS_DIR).rglob("*") if p.is_file()] if (root / SHARDS_DIR).is_dir() else []
    found += [root / name for name in (MANIFEST_FILE, SCENES_FILE) if (root / name).is_file()]
    out = {}
    for path in sorted(found):
        rel = path.relative_to(root)
        if any(part.startswith(".") for part in rel.parts):  # temporary leftovers of interrupted writes
            continue
        out[rel.as_posix()] = {"sha256": sha256_file(path), "bytes": path.stat().st_size}
    return out


def _jsonable(config: object) -> object:
    """A config (pydantic model, dataclass, dict, path) as plain JSON values."""
    if hasattr(config, "model_dump"):
        return config.model_dump(mode="json")  # type: ignore[union-attr]
    if dataclasses.is_dataclass(config) and not isinstance(config, type):
        return json.loads(json.dumps(dataclasses.asdict(config), default=str))
    return json.loads(json.dumps(config, default=str))


def generator_info(stage: str, config: object = None, *, license: str | None = None, **extra: object) -> dict:
    """What wrote a store: its stage ('stage0', 'dsucc', 'import:dgb', ...), the generating commit of
    the ragrasp checkout (None outside one), its config as JSON, the data licence and any extra keys."""
    from ragrasp.provenance import git_head

    head = git_head(Path(__file__).resolve().parents[2])
    lic = license or ("other" if stage.startswith("import") else "mit")
    return {"stage": stage, "commit": head[0] if head else None, "dirty": head[1] if head else None,
            "config": _jsonable(config), "license": lic, **{k: _jsonable(v) for k, v in extra.items()}}  # fmt: skip


def count_summary(manifest) -> dict:
    """Totals, per grasp type and per object x type, from a `build_manifest` result."""
    rows = manifest.objects.to_pylist()
    keys = ("n_grasps", "n_evaluated", "n_success", "n_valid", "n_rejected")
    per_type: dict[str, dict] = {}
    for r in rows:
        acc = per_type.setdefault(str(r["type_id"]), {"type_name": r["type_name"], **dict.fromkeys(keys, 0)})
        for k in keys:
            acc[k] += int(r[k])
    per_object = [{k: (int(r[k]) if k.startswith("n_") or k == "type_id" else r[k])
                   for k in ("object_id", "type_id", "type_name", "n_scenes", *keys)} for r in rows]  # fmt: skip
    return {
        "n_scenes": len(set(manifest.scenes.column("scene_id").to_pylist())),
        "n_objects": len({r["object_id"] for r in rows}),
        **{k: sum(v[k] for v in per_type.values()) for k in keys},
        "per_type": dict(sorted(per_type.items(), key=lambda kv: int(kv[0]))),
        "per_object_type": per_object,
    }


def describe_store(root: str | os.PathLike, generator: dict, *, manifest=None) -> dict:
    """The description of the store under `root` (nothing written): `manifest` is a `build_manifest`
    result of the same root (built here, not written, when not given)."""
    from ragrasp import __version__

    root = Path(root)
    manifest = manifest if manifest is not None else build_manifest(root, write=False)
    present = sorted({int(t) for t in manifest.objects.column("type_id").to_pylist()}) if manifest.objects.num_rows else []
    return {
        "codebase": "ragrasp",
        "codebase_version": __version__,
        "format_version": FORMAT_VERSION,
        "shard_schema_version": SCHEMA_VERSION,
        "layout": {"shards": f"{SHARDS_DIR}/<object_id>/scaleSSS.zarr (Zarr v3 group per scene, "
                             "rejected attempts in its 'rejected' sub-group)",
                   "manifest": MANIFEST_FILE, "manifest_scenes": SCENES_FILE, "info": INFO_FILE, "card": CARD_FILE},
        "conventions": CONVENTIONS,
        "features": features(),
        "grasp_types": {str(t): ("untyped" if t == UNTYPED else TYPE_NAMES[t]) for t in present},
        "counts": count_summary(manifest),
        "files": data_files(root),
        "generator": generator,
    }  # fmt: skip


def _same_data(old: dict | None, new: dict) -> bool:
    """The stored description already says everything `new` says, up to the commit that looked at it."""
    if not old:
        return False
    strip = lambda d: {**d, "generator": {k: v for k, v in d.get("generator", {}).items()  # noqa: E731
                                          if k not in ("commit", "dirty")}}  # fmt: skip
    return strip(old) == strip(new)


def _merged(old: dict | None, new: dict) -> dict:
    """`new`, remembering the generators of *other* stages that wrote into the same store (a Stage 0
    store with an import added) under ``earlier``, one per stage, so repeated writes do not grow it."""
    if not old:
        return new
    earlier = {k: v for k, v in {**old.get("earlier", {}), old.get("stage"): {k: v for k, v in old.items()
               if k != "earlier"}}.items() if k and k != new.get("stage")}  # fmt: skip
    return {**new, "earlier": dict(sorted(earlier.items()))} if earlier else new


def write_description(root: str | os.PathLike, generator: dict | None = None) -> dict:
    """Rebuild the manifests, then write ``meta/info.json`` and the card ``README.md`` atomically (each
    to a temporary sibling, then renamed); returns the description. `generator` None keeps the one the
    store already states (verdicts written back do not change what generated the grasps). A store
    whose description already matches (same files, same generator config) is left untouched."""
    from ragrasp.dataset.card import render_card

    root = Path(root)
    if not (root / SHARDS_DIR).is_dir():
        raise StoreError(f"{root}: no dataset store to describe (no {SHARDS_DIR}/ folder)")
    old = read_info(root)
    before = (old or {}).get("generator")
    generator = (before or generator_info("unknown")) if generator is None else _merged(before, generator)
    manifest = build_manifest(root)
    info = json.loads(json.dumps(describe_store(root, generator, manifest=manifest), allow_nan=False))
    if _same_data(old, info) and (root / CARD_FILE).is_file():
        return old  # type: ignore[return-value]
    (root / META_DIR).mkdir(exist_ok=True)
    write_text(json.dumps(info, indent=1, allow_nan=False) + "\n", root / INFO_FILE)
    write_text(render_card(info), root / CARD_FILE)
    return info
