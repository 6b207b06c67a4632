"""Grasp-sampler throughput benchmark (a command, not a test): `python -m ragrasp.bench.sampler`.

Measures `GraspFlowModel.sample` end to end on CPU -- encoding the object clouds, drawing ``n``
latents per (object, type), the exact flow inverse (bisection + Newton per Moebius layer) with its
log-likelihood, the top-``keep`` ranking and the heads on the kept grasps -- and reports candidate
grasps per second (every one of the ``n`` candidates is a full inverse pass with a likelihood, so
this is the rate the issue asks for), plus the kept grasps per second. The network is the ``demo``
preset's architecture (12 layers, K = 16; `ragrasp.models.training.PRESETS`) with its flow
re-drawn far from the identity (`ConditionalSO3R3Flow.perturb_`), since an untrained flow is
nearly the identity and its inverse would be artificially easy; weights do not change the cost.
The spec's full-size flow (24 layers, K = 32, default encoder) is timed as well for reference.

Round trip: the kept squeeze wrist poses (and Haar-random rotations) are mapped to their latents
and back under the same conditioning with `latents_of` / `decode` (the float64 copy); the largest
geodesic error is ``inverse_roundtrip_max_rad``. The float32 sampling path's own consistency
(latent -> data -> latent in float32) is reported separately.

The last line printed is one JSON object with ``grasps_per_s`` and ``inverse_roundtrip_max_rad``.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from ragrasp.models.flow.so3 import geodesic_angle, random_rotation
from ragrasp.models.grasp_model import GraspFlowModel, GraspModelConfig
from ragrasp.models.heads import pose_to_rt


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


def build(model_cfg: GraspModelConfig, seed: int) -> GraspFlowModel:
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
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    from ragrasp.models.training import TrainConfig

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

    # round trip data -> latent -> data (float64 copy), on kept samples and on Haar-random rotations
    R_k, t_k, _ = pose_to_rt(out.squeeze)
    gen = torch.Generator().manual_seed(args.seed + 99)
    R_r = random_rotation(R_k.shape[:-2], gen, torch.float64)
    t_r = t_k + 0.02 * torch.randn(t_k.shape, generator=gen, dtype=torch.float64)
    worst_rad, worst_m = 0.0, 0.0
    for R, t in ((R_k, t_k), (R_r, t_r)):
        lat = model.latents_of((R, t), points, types)
        dec = model.decode(lat, points, types)
        R2, t2, _ = pose_to_rt(dec.squeeze)
        worst_rad = max(worst_rad, float(geodesic_angle(R, R2).max()))
        worst_m = max(worst_m, float((t - t2).abs().max()))
    # float32 sampling path: latent -> data -> latent
    with torch.no_grad():
        z = model.flow.sample_latent((args.n,) + tuple(ctx.shape[:-1]), torch.Generator().manual_seed(1))
        R32, t32 = model.flow.from_latent(z, ctx)
        z2 = model.flow.forward_to_latent(R32, t32, ctx)
        f32_rad = float(geodesic_angle(z.rot.double(), z2.rot.double()).nan_to_num(0.0).max())
    print(f"inverse round trip (float64 latents_of -> decode): max {worst_rad:.2e} rad, {worst_m:.2e} m; "
          f"float32 latent -> data -> latent: max {f32_rad:.2e} rad")  # fmt: skip

    summary = {
        "grasps_per_s": round(gps, 1),
        "kept_grasps_per_s": round(n_cand / args.n * args.keep / dt, 1),
        "inverse_roundtrip_max_rad": worst_rad,
        "inverse_roundtrip_max_m": worst_m,
        "float32_latent_roundtrip_max_rad": f32_rad,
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
    main()
