"""Grasp-sampler throughput benchmark (a command, not a test): `python -m ragrasp.bench.sampler`.

Measures `GraspFlowModel.sample` end to end on CPU -- encoding the object clouds, drawing ``n``
latents per (object, type), the exact flow inverse (bisection + Newton per Moebius layer) with its
log-likelihood, the top-``keep`` ranking and the heads on the kept grasps -- and reports candidate
grasps per second (every one of the ``n`` candidates is a full inverse pass with a likelihood, so
this is the rate the issue asks for), plus the kept grasps per second. The network is the ``demo``
preset's architecture (12 layers, K = 16; `ragrasp.models.train_settings.PRESETS`) with its flow
re-drawn far from the identity (`ConditionalSO3R3Flow.perturb_`), since an untrained flow is
nearly the identity and its inverse would be artificially easy; weights do not change the cost.
The spec's full-size flow (24 layers, K = 32, default encoder) is timed as well for reference.

Round trip on a *trained* model: the same architecture is trained for ``--train-iters``
iterations (batch ``--train-batch``) on the synthetic store of `ragrasp.testing.synthetic_fixture`
(about a minute on one core), then, under the training objects' conditioning:

* float64 (`latents_of` / `decode`, the exact copy): the model's own kept samples and Haar-random
  rotations near them, data -> latent -> data; ``inverse_roundtrip_max_rad`` / ``_max_m``.
* float32 (the sampling path itself): latent -> data -> latent on fresh latents
  (``float32_latent_roundtrip_max_rad``) and data -> latent -> data on the kept samples
  (``float32_roundtrip_max_rad`` / ``_max_m``).

Every Moebius inverse is solved to a checked tolerance (`default_inverse_tol`; the tolerances are
printed). A non-finite error is a failure: it is reported as NaN with a count
(``*_nonfinite``), never replaced, and the command exits with status 1.

The last line printed is one JSON object with ``grasps_per_s`` and ``inverse_roundtrip_max_rad``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from ragrasp.models.generators import GraspFlowModel, NFlowConfig
from ragrasp.models.nets.flow import default_inverse_tol
from ragrasp.models.nets.flow.so3 import geodesic_angle, random_rotation
from ragrasp.models.nets.heads import pose_to_rt
from ragrasp.models.train_config import TrainConfig


def box_clouds(n_objects: int, n_points: int, seed: int = 0) -> np.ndarray:
    """(n_objects, n_points, 3) float32 partial-looking clouds: visible faces of random boxes."""
    rng = np.random.default_rng(seed)
    out = np.empty((n_objects, n_points, 3), np.float32)
    for i in range(n_objects):
        half = rng.uniform(0.4, 1.0, 3)
        half = half / np.linalg.norm(half) * rng.choice([0.06, 0.08, 0.10, 0.12])
        cam = rng.normal(size=3)
        faces = []
        for ax in range(3):
            sgn = 1.0 if cam[ax] > 0 else -1.0
            p = rng.uniform(-1, 1, size=(n_points, 3)) * half
            p[:, ax] = sgn * half[ax]
            faces.append(p)
        pts = np.concatenate(faces)
        out[i] = pts[rng.integers(len(pts), size=n_points)]
    return out


def build(model_cfg: NFlowConfig, seed: int) -> GraspFlowModel:
    torch.manual_seed(seed)
    model = GraspFlowModel(model_cfg).eval()
    model.flow.perturb_(0.3, torch.Generator().manual_seed(seed))
    return model


def time_sampling(model, points, types, n, keep, repeats, seed) -> tuple[float, object]:
    gens = lambda: [torch.Generator().manual_seed(seed + i) for i in range(len(points))]  # noqa: E731
    out = model.sample(points, types, n=n, keep=keep, generator=gens())  # warm-up
    t0 = time.perf_counter()
    for _ in range(repeats):
        out = model.sample(points, types, n=n, keep=keep, generator=gens())
    return (time.perf_counter() - t0) / repeats, out


def worst(errors: list[torch.Tensor]) -> tuple[float, int]:
    """(max over all errors, number of non-finite ones); the max is NaN when any error is NaN."""
    flat = torch.cat([e.detach().reshape(-1).to(torch.float64) for e in errors])
    bad = int((~torch.isfinite(flat)).sum())
    return (float("nan") if bad else float(flat.max())), bad


def train_small(preset: str, iters: int, batch: int, seed: int, workdir: Path):
    """A model of the preset's architecture trained briefly on the synthetic store: (model, clouds, types)."""
    from ragrasp.models.checkpoints import load_model
    from ragrasp.models.training import train_model
    from ragrasp.perception.store import read_views
    from ragrasp.testing.fixtures import synthetic_fixture

    ds, pc = workdir / "ds", workdir / "pc"
    scenes = synthetic_fixture(ds, pc, n_objects=4, type_ids=(1, 2, 3), grasps_per_type=16, n_views=2,
                               n_points_view=1024, seed=seed)  # fmt: skip
    cfg = TrainConfig.preset_config(preset, model={"kind": "nflow"}, max_iter=iters, batch_size=batch,
                                    val_batches=0, ckpt_every=iters, held_out_fraction=0.0, seed=seed)  # fmt: skip
    t0 = time.perf_counter()
    path = train_model(cfg, ds, pc, workdir / "run", train_scenes=scenes, val_scenes=[], progress=False)
    model, _ = load_model(path)
    rng = np.random.default_rng(seed)
    clouds = np.stack([read_views(pc, s).points[0][rng.integers(1024, size=cfg.n_points)] for s in scenes]).astype(np.float32)
    types = torch.tensor([[1, 2, 3]] * len(scenes))
    return model, torch.from_numpy(clouds), types, time.perf_counter() - t0


def roundtrip(model: GraspFlowModel, points: torch.Tensor, types: torch.Tensor, n: int, keep: int, seed: int) -> dict:
    """Round-trip errors of a (trained) model in float64 and float32 (module docstring)."""
    gens = [torch.Generator().manual_seed(seed + i) for i in range(len(points))]
    out = model.sample(points, types, n=n, keep=keep, generator=gens)
    R_k, t_k, _ = pose_to_rt(out.squeeze)
    gen = torch.Generator().manual_seed(seed + 99)
    R_r = random_rotation(R_k.shape[:-2], gen, torch.float64)
    t_r = t_k + 0.02 * torch.randn(t_k.shape, generator=gen, dtype=torch.float64)
    rad64, m64 = [], []
    for R, t in ((R_k, t_k), (R_r, t_r)):
        dec = model.decode(model.latents_of((R, t), points, types), points, types)
        R2, t2, _ = pose_to_rt(dec.squeeze)
        rad64.append(geodesic_angle(R, R2))
        m64.append((t - t2).abs().amax(-1))
    with torch.no_grad():
        ctx = model.context(points, types)
        z = model.flow.sample_latent((n,) + tuple(ctx.shape[:-1]), torch.Generator().manual_seed(seed + 1))
        R32, t32 = model.flow.from_latent(z, ctx)
        z2 = model.flow.forward_to_latent(R32, t32, ctx)
        lat32 = geodesic_angle(z.rot.double(), z2.rot.double())
        Rk32, tk32 = R_k.float(), t_k.float()
        ctx_k = ctx[..., None, :]
        zk = model.flow.forward_to_latent(Rk32, tk32, ctx_k)
        Rb, tb = model.flow.from_latent(zk, ctx_k)
        rad32 = geodesic_angle(Rk32.double(), Rb.double())
        m32 = (tk32 - tb).abs().amax(-1).double()
    res = {}
    for name, errs in (("inverse_roundtrip_max_rad", rad64), ("inverse_roundtrip_max_m", m64),
                       ("float32_latent_roundtrip_max_rad", [lat32]), ("float32_roundtrip_max_rad", [rad32]),
                       ("float32_roundtrip_max_m", [m32])):  # fmt: skip
        res[name], res[name.replace("_max", "") + "_nonfinite"] = worst(errs)
    return res


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="demo", choices=("tiny", "demo", "full"), help="architecture to time")
    ap.add_argument("--objects", type=int, default=16)
    ap.add_argument("--types", type=int, default=2, help="grasp types per object")
    ap.add_argument("--n", type=int, default=100, help="candidates per (object, type)")
    ap.add_argument("--keep", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (default 1: on a shared machine extra threads spin against other jobs; "
                         "0 = torch's default)")
    ap.add_argument("--no-full", action="store_true", help="skip timing the spec's full-size flow")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--train-iters", type=int, default=120, help="iterations of the round-trip model")
    ap.add_argument("--train-batch", type=int, default=16)
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    cfg = TrainConfig.preset_config(args.preset)
    model = build(cfg.model, args.seed)
    points = torch.from_numpy(box_clouds(args.objects, cfg.n_points, args.seed))
    types = torch.tensor([[1 + (k % 33) for k in range(args.types)]] * args.objects)
    n_cand = args.objects * args.types * args.n
    print(f"model: preset {args.preset}, flow {cfg.model.flow_layers} layers K={cfg.model.flow_K}, "
          f"{sum(p.numel() for p in model.parameters()):,} parameters; {args.objects} objects x {args.types} types "
          f"x {args.n} candidates, {cfg.n_points} points, {torch.get_num_threads()} torch threads")  # fmt: skip

    with torch.no_grad():
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            ctx = model.context(points, types)
        t_enc = (time.perf_counter() - t0) / args.repeats
    dt, out = time_sampling(model, points, types, args.n, args.keep, args.repeats, args.seed)
    gps = n_cand / dt
    print(f"sample(): {dt * 1000:.0f} ms per call -> {gps:,.0f} candidate grasps/s incl. encoding, likelihood "
          f"ranking and heads ({n_cand / args.n * args.keep / dt:,.0f} kept grasps/s); encoder alone "
          f"{t_enc * 1000:.0f} ms")  # fmt: skip

    # round trip on a trained model of the same architecture
    with tempfile.TemporaryDirectory() as tmp:
        trained, pts_t, types_t, t_train = train_small(args.preset, args.train_iters, args.train_batch, args.seed,
                                                       Path(tmp))  # fmt: skip
    rt = roundtrip(trained, pts_t, types_t, args.n, args.keep, args.seed)
    tol32, tol64 = default_inverse_tol(torch.float32), default_inverse_tol(torch.float64)
    print(f"round trip on the model trained {args.train_iters} iterations ({t_train:.0f} s), Moebius inverse "
          f"tolerance {tol64:.0e} rad (float64) / {tol32:.0e} rad (float32): float64 latents_of -> decode "
          f"max {rt['inverse_roundtrip_max_rad']:.2e} rad, {rt['inverse_roundtrip_max_m']:.2e} m; float32 "
          f"data -> latent -> data max {rt['float32_roundtrip_max_rad']:.2e} rad, {rt['float32_roundtrip_max_m']:.2e} m; "
          f"float32 latent -> data -> latent max {rt['float32_latent_roundtrip_max_rad']:.2e} rad")  # fmt: skip
    nonfinite = {k: v for k, v in rt.items() if k.endswith("_nonfinite") and v}
    if nonfinite:
        print(f"FAILED: non-finite round-trip errors {nonfinite}", file=sys.stderr)

    summary = {
        "grasps_per_s": round(gps, 1),
        "kept_grasps_per_s": round(n_cand / args.n * args.keep / dt, 1),
        **rt,
        "inverse_tol_float64_rad": tol64,
        "inverse_tol_float32_rad": tol32,
        "roundtrip_train_iters": args.train_iters,
        "roundtrip_train_s": round(t_train, 1),
        "preset": args.preset,
        "flow_layers": cfg.model.flow_layers,
        "flow_K": cfg.model.flow_K,
        "n_points": cfg.n_points,
        "threads": torch.get_num_threads(),
        "encoder_ms_per_object": round(1000 * t_enc / args.objects, 2),
    }
    if not args.no_full and args.preset != "full":
        full = TrainConfig.preset_config("full")
        big = build(full.model, args.seed)
        pts = torch.from_numpy(box_clouds(args.objects, full.n_points, args.seed))
        dt_f, _ = time_sampling(big, pts, types, args.n, args.keep, 1, args.seed)
        summary["full_spec_grasps_per_s"] = round(n_cand / dt_f, 1)
        print(f"spec-size model (24 layers, K=32, default encoder): {n_cand / dt_f:,.0f} candidate grasps/s")
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    result = main()
    sys.exit(1 if any(v for k, v in result.items() if k.endswith("_nonfinite")) else 0)
