"""Behaviour fingerprint of ragrasp.models: `python -m ragrasp.testing.model_fingerprint OUT_DIR`.

Trains tiny nflow and diffusion models (12 iterations) on `synthetic_fixture` and writes their loss
histories (``history.json``) and, for fixed seeds, their samples, latents, round trips and
log-likelihoods (``samples.npz``). Uses only import paths that existed before the models refactor,
so the same file runs on an old checkout (copy it there) and a new one: equal files = the same
losses and samples. Compare with `compare`: ``python -m ragrasp.testing.model_fingerprint --compare A B``.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

from ragrasp.models.checkpoints import load_checkpoint, load_model
from ragrasp.models.nets.heads import pose_to_rt
from ragrasp.models.train_config import TrainConfig
from ragrasp.models.training import train_model
from ragrasp.testing.fixtures import synthetic_fixture

TINY = dict(batch_size=8, n_points=64, val_every=3, val_batches=1, ckpt_every=4,
            model={"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
                   "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                               "sa2_widths": (16,), "global_widths": (16,)}, "diffusion_hidden": (16, 16)})


def compare(a: Path, b: Path) -> bool:
    """True when two fingerprints have identical histories and bitwise-equal sample arrays."""
    ha, hb = json.loads((a / "history.json").read_text()), json.loads((b / "history.json").read_text())
    same = all(ha[k]["history"] == hb.get(k, {}).get("history") for k in ha)
    A, B = np.load(a / "samples.npz"), np.load(b / "samples.npz")
    equal = sorted(A.files) == sorted(B.files) and all(np.array_equal(A[f], B[f]) for f in A.files)
    print(f"loss histories identical: {same}; sample arrays bitwise equal: {equal} ({len(A.files)} arrays)")
    return same and equal


def fingerprint(dest: Path) -> None:
    """Write history.json and samples.npz for the fixed seeds to ``dest``."""
    out = {}
    arrays = {}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        scenes = synthetic_fixture(d / "ds", d / "pc", n_objects=4, grasps_per_type=6, n_views=2, n_points_view=128)
        for kind in ("nflow", "diffusion"):
            c = TrainConfig.preset_config("tiny", **{**TINY, "max_iter": 12, "model": {**TINY["model"], "kind": kind}})
            p = train_model(c, d / "ds", d / "pc", d / kind, progress=False)
            hist = load_checkpoint(p)["history"]
            keys = ("step", "split", "loss", "nll", "diffusion", "trans", "rot", "joint", "lr")
            out[kind] = {"history": [{k: r.get(k) for k in keys} for r in hist], "config_hash": c.version_hash()}
            model, _ = load_model(p)
            pts = torch.from_numpy(np.random.default_rng(0).normal(scale=0.05, size=(2, 64, 3)).astype(np.float32))
            types = torch.tensor([[1, 2], [2, 1]])
            s = model.sample(pts, types, n=16, keep=4, generator=[torch.Generator().manual_seed(i) for i in range(2)])
            for k, v in s.numpy().items():
                arrays[f"{kind}_{k}"] = v
            s1 = model.sample(pts, torch.tensor([1, 2]), n=8, keep=3, generator=torch.Generator().manual_seed(5))
            for k, v in s1.numpy().items():
                arrays[f"{kind}_single_{k}"] = v
            if kind == "nflow":
                lat = model.latents_of(s.squeeze, pts, types)
                dec = model.decode(lat, pts, types)
                arrays["nflow_rt_squeeze"] = dec.squeeze.numpy()
                arrays["nflow_lat_rot"] = lat.rot.numpy()
                R, t, _ = pose_to_rt(s.squeeze.float())
                arrays["nflow_logprob"] = model.log_prob(pts, types, R, t).detach().numpy()
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "history.json").write_text(json.dumps(out, indent=1))
    np.savez(dest / "samples.npz", **arrays)
    print("wrote", dest, file=sys.stderr)


if __name__ == "__main__":
    torch.set_num_threads(1)
    if len(sys.argv) == 4 and sys.argv[1] == "--compare":
        sys.exit(0 if compare(Path(sys.argv[2]), Path(sys.argv[3])) else 1)
    fingerprint(Path(sys.argv[1]))
