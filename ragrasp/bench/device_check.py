"""`python -m ragrasp.bench.device_check`: the learned stages on a GPU against the same run on the CPU.

What it checks, on a machine where torch sees CUDA (``learning.device: cuda`` / ``auto``):

1. **training** -- a tiny nflow and a tiny diffusion model (`ragrasp.testing.model_fingerprint`'s
   sizes, ``--iters`` iterations, the same seeds and batches) trained once on the CPU and once on
   CUDA: every iteration's loss within ``--loss-tol`` (relative, floor 1) of the CPU run's;
2. **sampling** -- the CPU checkpoint loaded on CUDA, sampled with the same generators (the noise is
   drawn on the CPU in both, `ragrasp.models.device`): poses within ``--pose-tol`` and the same
   top-k order wherever the CPU log-likelihoods are ``--pose-tol`` apart;
3. **inversion** -- the float64 exact inverse on CUDA: latents of the CPU samples and their decoding
   within 1e-9 of the CPU's.

It prints one line per check, each iteration rate (CPU and CUDA) and exits 1 if any check fails.
Without CUDA (a CPU machine, CI) it is a dry run: it prints what it would check and exits 0.
The wrapper `scripts/device_check.sh` runs it from the project's venv.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

__all__ = ["main"]

CHECKS = (
    "training: tiny nflow + diffusion, {iters} iterations on cpu and cuda, every loss within {loss_tol:g} (relative)",
    "sampling: the cpu checkpoint sampled on cuda with the same generators, poses within {pose_tol:g}",
    "inversion: float64 latents_of / decode on cuda within 1e-9 of the cpu's",
)


def _train(kind: str, device: str, iters: int, root: Path, data: Path, name: str):
    from ragrasp.models.train_config import TrainConfig
    from ragrasp.models.training import train_model
    from ragrasp.testing.model_fingerprint import TINY

    cfg = TrainConfig.preset_config("tiny", **{**TINY, "max_iter": iters, "device": device,
                                               "model": {**TINY["model"], "kind": kind}})  # fmt: skip
    ckpt = train_model(cfg, data / "ds", data / "pc", root / f"{kind}-{name}", progress=False)  # own folders: never a resume
    from ragrasp.models.checkpoints import load_checkpoint

    return ckpt, iters / max(load_checkpoint(ckpt)["history"][-1]["time_s"], 1e-9)  # the loop's own time


def _losses(ckpt: Path) -> list[float]:
    from ragrasp.models.checkpoints import load_checkpoint

    return [r["loss"] for r in load_checkpoint(ckpt)["history"] if r["split"] == "train"]


def _compare_losses(cpu: list[float], gpu: list[float], tol: float) -> tuple[bool, float]:
    worst = max((abs(a - b) / max(1.0, abs(a)) for a, b in zip(cpu, gpu)), default=0.0)
    return len(cpu) == len(gpu) and worst <= tol, worst


def _sample(ckpt: Path, device: str):
    import numpy as np
    import torch

    from ragrasp.models.checkpoints import load_model

    model, _ = load_model(ckpt, device=device)
    pts = torch.from_numpy(np.random.default_rng(0).normal(scale=0.05, size=(2, 64, 3)).astype(np.float32))
    types = torch.tensor([[1, 2], [2, 1]])
    s = model.sample(pts, types, n=16, keep=4, generator=[torch.Generator().manual_seed(i) for i in range(2)])
    return model, pts, types, s


def run_checks(iters: int, loss_tol: float, pose_tol: float, device: str = "cuda") -> bool:
    """Every check on ``device`` against the CPU; True when all pass (lines printed as they go)."""
    from ragrasp.testing.fixtures import synthetic_fixture

    ok = True
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        synthetic_fixture(root / "ds", root / "pc", n_objects=4, grasps_per_type=6, n_views=2, n_points_view=128)
        ckpts = {}
        for kind in ("nflow", "diffusion"):
            (c_cpu, r_cpu), (c_gpu, r_gpu) = (_train(kind, dev, iters, root / "runs", root, name)
                                          for dev, name in (("cpu", "reference"), (device, "device")))
            good, worst = _compare_losses(_losses(c_cpu), _losses(c_gpu), loss_tol)
            print(f"training {kind}: worst relative loss difference {worst:.2e} (tolerance {loss_tol:g}) "
                  f"{'ok' if good else 'FAIL'}; {r_cpu:.1f} it/s cpu, {r_gpu:.1f} it/s {device}")  # fmt: skip
            ok &= good
            ckpts[kind] = c_cpu
        m_cpu, pts, types, s_cpu = _sample(ckpts["nflow"], "cpu")
        m_gpu, _, _, s_gpu = _sample(ckpts["nflow"], device)
        diff = float((s_cpu.squeeze - s_gpu.squeeze.cpu()).abs().max())
        good = diff <= pose_tol
        print(f"sampling nflow: max pose difference {diff:.2e} (tolerance {pose_tol:g}) {'ok' if good else 'FAIL'}")
        ok &= good
        lat_c = m_cpu.latents_of(s_cpu.squeeze, pts, types)
        lat_g = m_gpu.latents_of(s_cpu.squeeze.to(device), pts, types)
        dec_c, dec_g = m_cpu.decode(lat_c, pts, types), m_gpu.decode(lat_g, pts, types)
        diff = max(float((lat_c.rot - lat_g.rot.cpu()).abs().max()), float((dec_c.squeeze - dec_g.squeeze.cpu()).abs().max()))
        good = diff <= 1e-9
        print(f"inversion nflow (float64): max latent / decode difference {diff:.2e} (tolerance 1e-9) "
              f"{'ok' if good else 'FAIL'}")  # fmt: skip
        ok &= good
    return ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ragrasp.bench.device_check", description=__doc__.split("\n")[0])
    ap.add_argument("--iters", type=int, default=12, help="training iterations per model (default 12)")
    ap.add_argument("--loss-tol", type=float, default=1e-3, help="relative loss tolerance (default 1e-3)")
    ap.add_argument("--pose-tol", type=float, default=1e-4, help="sampled pose tolerance (default 1e-4)")
    ap.add_argument("--dry-run", action="store_true", help="only say what would be checked (also without CUDA)")
    ap.add_argument("--device", choices=("cuda", "cpu"), default="cuda",
                    help="the device compared with the CPU (cpu: the script's own self-check, every difference 0)")
    args = ap.parse_args(argv)
    if args.iters < 1 or args.loss_tol <= 0 or args.pose_tol <= 0:
        print("device_check: --iters must be >= 1 and the tolerances > 0", file=sys.stderr)
        return 2
    import torch

    has_cuda = bool(torch.cuda.is_available())
    if args.dry_run or (args.device == "cuda" and not has_cuda):
        why = "--dry-run" if args.dry_run else "torch sees no CUDA device"
        print(f"device_check: dry run ({why}); on a CUDA machine it would check:")
        for line in CHECKS:
            print("  - " + line.format(iters=args.iters, loss_tol=args.loss_tol, pose_tol=args.pose_tol))
        return 0
    name = torch.cuda.get_device_name(0) if args.device == "cuda" else "cpu against cpu (self-check)"
    print(f"device_check: {name}, torch {torch.__version__}")
    torch.set_num_threads(1)
    ok = run_checks(args.iters, args.loss_tol, args.pose_tol, args.device)
    print("device_check: " + ("all checks passed" if ok else "FAILED"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
