"""A model bundle's layout, its manifest and the sha256 check every load runs first.

A bundle is a folder of plain files, none of them a pickle: safetensors weights, ``.npy`` arrays
(read with ``allow_pickle=False``), xz-compressed raw bytes (`codec`), Parquet, JSON. ``manifest.json`` lists every other file with its
size and sha256; `verified_manifest` refuses a bundle whose format it does not know, a missing file, a
file of another size or hash, or an unlisted file, before anything is read, so a tampered or
half-copied bundle never reaches the model code.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from ragrasp.inference.errors import InputError

__all__ = ["BundleError", "FILES", "FORMAT", "FORMAT_VERSION", "MANIFEST", "sha256_file", "verified_manifest"]

FORMAT = "ragrasp.inference.bundle"
FORMAT_VERSION = 1
MANIFEST = "manifest.json"
#: Every file of a bundle (format version 1), by role; the DAS selector is the only optional one.
FILES = {
    "config": "config.json",  # model / selector configs, run types, Stage III, hand and evaluator settings
    "model": "model.safetensors",  # +Comp generator with its completion network (state dict)
    "das": "das.safetensors",  # DAS type selector (state dict)
    "index_features": "index/features.npy",  # retrieval index (`RetrievalIndex.save`)
    "index_meta": "index/index.json",
    "dsucc": "dsucc.safetensors",  # D^succ's valid grasps per indexed scene (squeeze, type_id, offsets)
    "views": "views.xz",  # the partial views of the scenes D^succ retrieves from (inversion), `codec`
    "ledger": "stage1_ledger.parquet",  # Stage I per-type counts: run types, DAS's retrieved success
}
OPTIONAL = ("das",)


class BundleError(InputError):
    """A bundle that cannot be used: unknown format, missing / tampered / unlisted file. One line."""


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _listed(root: Path) -> set[str]:
    return {p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file()} - {MANIFEST}


def verified_manifest(bundle_dir: str | os.PathLike) -> dict:
    """The bundle's manifest after checking its format version and every file's size and sha256."""
    root = Path(bundle_dir)
    path = root / MANIFEST
    if not root.is_dir():
        raise BundleError(f"--bundle {root}: no such folder; expected a model bundle made by `ragrasp bundle`")
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError:
        raise BundleError(f"{path}: missing; expected the manifest of a bundle made by `ragrasp bundle`") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise BundleError(f"{path}: not JSON ({exc}); expected the manifest `ragrasp bundle` writes") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise BundleError(f"{path}: field 'format' is {manifest.get('format') if isinstance(manifest, dict) else None!r}; "
                          f"expected {FORMAT!r}")  # fmt: skip
    if manifest.get("format_version") != FORMAT_VERSION:
        raise BundleError(f"{path}: field 'format_version' is {manifest.get('format_version')!r}; this ragrasp reads "
                          f"version {FORMAT_VERSION} (make the bundle again with this version's `ragrasp bundle`)")  # fmt: skip
    files = manifest.get("files")
    if not isinstance(files, dict) or not all(isinstance(v, dict) for v in files.values()):
        raise BundleError(f"{path}: field 'files' must map each file to its bytes and sha256")
    for role in FILES:
        if FILES[role] not in files and role not in OPTIONAL:
            raise BundleError(f"{path}: field 'files' lacks {FILES[role]}; expected every file of format {FORMAT_VERSION}")
    extra = sorted(_listed(root) - set(files))
    if extra:
        raise BundleError(f"{root / extra[0]}: not listed in {MANIFEST}; a bundle holds only the files its manifest names")
    for name, entry in sorted(files.items()):
        f = root / name
        if not f.is_file():
            raise BundleError(f"{f}: missing; the manifest lists it ({entry.get('bytes')} bytes)")
        digest = sha256_file(f)
        if f.stat().st_size != entry.get("bytes") or digest != entry.get("sha256"):
            raise BundleError(f"{f}: sha256 {digest[:16]}… ({f.stat().st_size} bytes) does not match the "
                              f"manifest's {str(entry.get('sha256'))[:16]}… ({entry.get('bytes')} bytes); the file was "
                              "changed or damaged after `ragrasp bundle` wrote it")  # fmt: skip
    return manifest
