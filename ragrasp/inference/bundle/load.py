"""A model bundle opened for inference: checked first (`verified_manifest`), then read without pickle.

`open_bundle` returns a `Bundle`, which stands where a `TrainedRun` stands in `ragrasp grasp` /
`serve` (the same attributes the inference code reads: name, folder, model / D^succ / ledger paths);
`load_bundle` builds the same `LoadedRun` that `load_trained` builds from a run folder, from the
bundle's safetensors, ``.npy`` and JSON files. The shipped bundle lives in `DEFAULT_BUNDLE`
(``ragrasp/pretrained/demo/``, package data), used when no run is given or found.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ragrasp.inference.bundle.files import FILES, BundleError, verified_manifest
from ragrasp.gai.retrieve import GraspBank

__all__ = ["DEFAULT_BUNDLE", "Bundle", "PackedBank", "load_bundle", "open_bundle"]

#: The bundle that ships with ragrasp (made by `ragrasp bundle` from a finished demo run).
DEFAULT_BUNDLE = Path(__file__).resolve().parents[1] / "pretrained" / "demo"


@dataclass(frozen=True)
class Bundle:
    """A verified bundle folder: its manifest, config, and the paths inference reads."""

    run_dir: Path
    manifest: dict
    config: dict

    @property
    def name(self) -> str:
        return f"bundle {self.manifest.get('profile')}"

    @property
    def checkpoint(self) -> Path:
        return self.run_dir / FILES["model"]

    @property
    def dsucc_root(self) -> Path:
        return self.run_dir / FILES["dsucc"]

    @property
    def ledger(self) -> Path:
        return self.run_dir / FILES["ledger"]

    @property
    def index_dir(self) -> Path:
        return self.run_dir / "index"

    @property
    def das_checkpoint(self) -> Path | None:
        return self.run_dir / FILES["das"] if "das" in self.config else None

    def describe(self) -> str:
        m = self.manifest
        return (f"bundle {self.run_dir} (profile {m.get('profile')}, run commit {m.get('run_commit') or 'unknown'}, "
                f"format v{m.get('format_version')})")  # fmt: skip


def open_bundle(bundle_dir: str | os.PathLike) -> Bundle:
    """The bundle at ``bundle_dir`` after every file's sha256 is checked; BundleError (one line) otherwise."""
    root = Path(bundle_dir)
    manifest = verified_manifest(root)
    path = root / FILES["config"]
    try:
        config = json.loads(path.read_text())
        for key in ("model", "types", "stage3"):
            config[key]  # noqa: B018 - presence check
    except (ValueError, KeyError, TypeError) as exc:
        raise BundleError(f"{path}: unreadable bundle config ({type(exc).__name__}: {exc}); expected the "
                          "config.json `ragrasp bundle` writes") from None  # fmt: skip
    if "das" not in config and FILES["das"] in manifest["files"]:
        raise BundleError(f"{path}: the bundle has {FILES['das']} but its config has no 'das' section")
    return Bundle(root, manifest, config)


class PackedBank(GraspBank):
    """D^succ's valid grasps from the bundle's arrays, served as `GraspBank` serves a store."""

    def __init__(self, path: Path, index, squeeze: np.ndarray, type_id: np.ndarray, offsets: np.ndarray):
        super().__init__(path, index)
        if len(offsets) != len(index.scene_ids) + 1 or offsets[-1] != len(type_id) or len(squeeze) != len(type_id):
            raise BundleError(f"{path}: {len(offsets)} offsets for {len(index.scene_ids)} indexed scenes and "
                              f"{len(type_id)} grasps; expected one offset per scene plus one")  # fmt: skip
        for i, sid in enumerate(index.scene_ids):
            a, b = int(offsets[i]), int(offsets[i + 1])
            self._cache[sid] = (squeeze[a:b], type_id[a:b])


def _model(bundle: Bundle):
    from safetensors.torch import load_file

    from ragrasp.models.checkpoints import model_from_state

    cfg = bundle.config["model"]
    net = model_from_state({"model_config": cfg["model_config"], "completion_config": cfg["completion_config"],
                            "model": load_file(str(bundle.checkpoint))})  # fmt: skip
    net.eval()
    return net, int(cfg["n_points"]), str(cfg["tag"])


def _das(bundle: Bundle):
    from safetensors.torch import load_file

    from ragrasp.das.train import selector_from_parts

    d = bundle.config["das"]
    return selector_from_parts(d["config"], d["feature_dim"], d["type_ids"], load_file(str(bundle.das_checkpoint)))


def _views(bundle: Bundle, path: Path) -> dict[str, np.ndarray]:
    from ragrasp.inference.bundle.codec import unpack_views

    stack = unpack_views(path.read_bytes(), bundle.config["views"]["shape"])
    sids = bundle.config["views"]["scene_ids"]
    if len(sids) != len(stack):
        raise ValueError(f"{len(stack)} scenes of views for {len(sids)} scene ids in config.json")
    return dict(zip(sids, stack))


def load_bundle(bundle: Bundle):
    """The `LoadedRun` of a bundle: what `load_trained` gives for the run it was made from."""
    from safetensors.numpy import load_file as load_arrays

    from ragrasp.inference.pipeline import LoadedRun, _load, _warm_up
    from ragrasp.retrieval.index import RetrievalIndex

    t0 = time.perf_counter()
    types = tuple(int(t) for t in bundle.config["types"])
    net, n_points, tag = _load("+Comp model", bundle.checkpoint, lambda: _model(bundle))
    index = _load("retrieval index", bundle.index_dir, lambda: RetrievalIndex.load(bundle.index_dir))
    das = _load("DAS selector", bundle.das_checkpoint, lambda: _das(bundle)) if bundle.das_checkpoint else None
    arrays = _load("D^succ arrays", bundle.dsucc_root, lambda: load_arrays(str(bundle.dsucc_root)))
    bank = _load("D^succ arrays", bundle.dsucc_root,
                 lambda: PackedBank(bundle.dsucc_root, index, arrays["squeeze"], arrays["type_id"], arrays["offsets"]))  # fmt: skip
    views_file = bundle.run_dir / FILES["views"]
    views = _load("training views", views_file, lambda: _views(bundle, views_file))

    def views_for(scene_id: str) -> np.ndarray:
        if scene_id not in views:
            raise BundleError(f"{views_file}: no views of the training scene {scene_id}; expected every scene "
                              "D^succ retrieves from (make the bundle again)")  # fmt: skip
        return views[scene_id]

    _warm_up()
    _load("+Comp model", bundle.checkpoint, net.exact_copy)
    return LoadedRun(bundle, net, tag, n_points, index, bank, types, das, views_for, time.perf_counter() - t0)
