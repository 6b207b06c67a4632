"""Where the learned stages' time goes (issue #34, item 1): `python -m ragrasp.bench.learning`.

A command, not a test. On the demo profile's training shapes (its preset and ``train_overrides``:
the demo model, batch 64, 512 points; the +Comp flow on the 1024-point completions of a demo-size
completion network), a short run of each learned stage on a synthetic grasp store
(`ragrasp.testing.fixtures.synthetic_fixture`), timed by part:

- **training step** (``train`` Base nflow on raw views, ``train_comp`` the +Comp nflow): seconds per
  iteration and the share of data (batch assembly: view pick + point sampling, the I/O part),
  completion (the frozen network), encoder, flow (log-likelihood), heads and the rest (backward,
  clipping, optimiser); ``train_it_per_s`` from the loop's own step times (iteration 0, the
  data-initialisation batch, left out);
- **sampling** (Base: ``n_candidates`` of ``keep`` per scene x type): seconds per candidate and the
  share of encoder, flow (latent -> pose), heads and the rest (draws, top-k);
- **Stage III model part** (inversion of retrieved grasps + decoding under the test scene, the float64
  exact copy): seconds per candidate and the share of completion, encoder, flow inverse / forward, heads;
- **Stage I** (``--run PROFILE``, a finished run's own +Comp model and objects: generate -> simulate ->
  write one D^succ shard per scene, `ragrasp.gai.collect.collect_scene`): seconds per generated grasp
  and the share of clouds (view read + completion), model (sampling), MuJoCo (the evaluator) and
  I/O (the shard write). Stage III's simulation is the same evaluator per grasp.

"Waiting" is zero by construction here (one process, nothing queued); the pipeline's own waiting is in a
run's timing table. ``--baseline DIR`` (a checkout of another revision, e.g. ``git worktree add /tmp/base
main``) first runs *this file's* training measurement on DIR's library (a subprocess with DIR first on
``PYTHONPATH``; the measurement uses only import paths every revision since the models refactor has),
then on this code, and adds ``baseline_train_it_per_s``, ``train_speedup`` (ours / baseline, same run)
and ``identical_to_baseline`` (the two checkpoints' weights and loss histories hash alike). On a
loaded machine wall time says more about the load than the code: ``*_cpu_it_per_s`` (iterations per
second of the process's own CPU time, one torch thread) and ``train_cpu_speedup`` compare the work. The last
line is JSON (record it with ``python -m ragrasp.docs_render.sync --record learning``).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

__all__ = ["main"]


class Timers:
    """Seconds per named part; `wrap` times a callable (nesting subtracts inner parts from outer ones)."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self._stack: list[list[float]] = []

    def wrap(self, name: str, fn):
        @functools.wraps(fn)
        def timed(*a, **k):
            inner = [0.0]
            self._stack.append(inner)
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                dt = time.perf_counter() - t0
                self._stack.pop()
                self.seconds[name] += dt - inner[0]
                if self._stack:
                    self._stack[-1][0] += dt

        return timed

    def shares(self, total: float) -> dict[str, float]:
        parts = {k: v for k, v in self.seconds.items() if v > 0}
        parts["other"] = max(total - sum(parts.values()), 0.0)
        return {k: round(v / total, 4) if total > 0 else 0.0 for k, v in sorted(parts.items())}


def _instrument(model, timers: Timers) -> None:
    """Time the model's parts in place (instance attributes: a deep copy made *afterwards* would call
    the original's methods, so instrument an exact copy itself, never the model before copying)."""
    if getattr(model, "completion", None) is not None:
        model.completion.forward = timers.wrap("completion", model.completion.forward)
    model.encoder.forward = timers.wrap("encoder", model.encoder.forward)
    for name in ("log_prob", "from_latent", "forward_to_latent"):
        if hasattr(model.flow, name):
            setattr(model.flow, name, timers.wrap("flow", getattr(model.flow, name)))
    for name in ("loss", "predict"):
        setattr(model.heads, name, timers.wrap("heads", getattr(model.heads, name)))


def _demo_train_config(iters: int, comp_ckpt: str | None):
    from ragrasp.config import load_profile
    from ragrasp.models.train_config import TrainConfig

    prof = load_profile("demo")
    ov = prof.learning.train_overrides.as_dict()
    over = {**ov, "max_iter": iters, "val_batches": 0, "val_every": 10**6, "ckpt_every": 10**6,
            "model": {**ov.get("model", {}), "kind": "nflow"}}  # fmt: skip
    if comp_ckpt:
        over["completion_checkpoint"] = comp_ckpt
    return TrainConfig.preset_config(prof.learning.preset, **over)


def _fixture(root: Path) -> list[str]:
    from ragrasp.testing.fixtures import synthetic_fixture

    return synthetic_fixture(root / "ds", root / "pc", n_objects=8, type_ids=(1, 2, 3, 4), grasps_per_type=8,
                             n_views=4, n_points_view=4096)  # fmt: skip


def _completion_checkpoint(path: Path) -> str:
    """A demo-size completion network (the profile's `CompletionConfig`, seed 0, untrained: its cost
    does not depend on its weights)."""
    import torch

    from ragrasp.config import load_profile
    from ragrasp.models.checkpoints import save_completion_checkpoint
    from ragrasp.models.nets.completion import CompletionConfig, CompletionNet

    torch.manual_seed(0)
    net = CompletionNet(CompletionConfig(**load_profile("demo").completion.net))
    path.parent.mkdir(parents=True, exist_ok=True)
    return str(save_completion_checkpoint(path, net))


def _digest(ckpt: Path) -> str:
    from ragrasp.models.checkpoints import load_checkpoint

    state = load_checkpoint(ckpt)
    h = hashlib.sha256()
    for k in sorted(state["model"]):
        h.update(k.encode())
        h.update(state["model"][k].detach().cpu().contiguous().numpy().tobytes())
    h.update(json.dumps([r["loss"] for r in state["history"]]).encode())
    return h.hexdigest()[:16]


def measure_training(iters: int, root: Path, out: Path, comp: bool) -> dict:
    """One short demo-shaped training (Base nflow, or +Comp with ``comp``): it/s, shares, digest."""
    import ragrasp.models.training as training

    timers = Timers()
    build = training.build_model

    def build_timed(cfg):
        model = build(cfg)
        set_completion = model.set_completion

        def set_and_time(net):
            set_completion(net)
            _instrument(model, timers)

        model.set_completion = set_and_time
        _instrument(model, timers)  # the encoder, flow, heads (the completion, if any, once it is set)
        return model

    training.build_model = build_timed
    batches = training.GraspBatches
    cpu_marks: list[float] = []  # process CPU time at each batch request = the start of each iteration
    timed_batch = timers.wrap("data", batches.batch)

    def batch(self, step):
        cpu_marks.append(time.process_time())
        return timed_batch(self, step)

    batch.__wrapped__ = batches.batch
    batches.batch = batch
    cfg = _demo_train_config(iters, _completion_checkpoint(out / "completion.pt") if comp else None)
    try:
        ckpt = training.train_model(cfg, root / "ds", root / "pc", out / ("comp" if comp else "base"), progress=False)
    finally:
        training.build_model = build
        batches.batch = batches.batch.__wrapped__
    hist = [r for r in training.load_checkpoint(ckpt)["history"] if r["split"] == "train"]
    step_s = hist[-1]["time_s"] - hist[0]["time_s"]  # iterations 1..n-1: iteration 0 is the init batch
    total = hist[-1]["time_s"]  # the shares are of every iteration's time, iteration 0 (forward only) included
    cpu_s = cpu_marks[-1] - cpu_marks[1]  # iterations 1 .. n-2, whole (the last one ends with the save)
    return {"it_per_s": round((len(hist) - 1) / step_s, 4), "s_per_it": round(step_s / (len(hist) - 1), 4),
            "cpu_it_per_s": round((len(cpu_marks) - 2) / cpu_s, 4) if len(cpu_marks) > 2 else None,
            "shares": timers.shares(total), "digest": _digest(ckpt), "iters": iters, "checkpoint": str(ckpt)}  # fmt: skip


def measure_sampling(ckpt: str, root: Path, sids: list[str], n: int, keep: int, types: int = 4) -> dict:
    """Base sampling of the scenes ``sids`` x ``types`` rows, ``n`` candidates each; s/candidate and shares."""
    import numpy as np
    import torch

    from ragrasp.models.sampling import load_scene_points
    from ragrasp.models.checkpoints import load_model
    from ragrasp.perception.store import read_views

    model, cfg = load_model(ckpt)
    pts = np.stack([load_scene_points(read_views(root / "pc", s), s, cfg.n_points) for s in sids])
    exact = model.exact_copy()  # before instrumenting: a copy of an instrumented model would call the original
    timers = Timers()
    _instrument(model, timers)
    tids = torch.tensor([[1, 2, 3, 4][:types]] * len(sids))
    gens = [torch.Generator().manual_seed(i) for i in range(len(sids))]
    t0 = time.perf_counter()
    model.sample(pts, tids, n=n, keep=keep, generator=gens)
    wall = time.perf_counter() - t0
    cands = len(sids) * tids.shape[1] * n
    out = {"s_per_candidate": round(wall / cands, 7), "candidates": cands, "shares": timers.shares(wall)}
    # Stage III's model part: invert the kept grasps under one scene, decode under another (float64 copy)
    s = model.sample(pts[:1], tids[:1, :1], n=n, keep=keep, generator=[torch.Generator().manual_seed(9)])
    t3 = Timers()
    _instrument(exact, t3)
    t0 = time.perf_counter()
    lat = exact.latents_context(exact.context(pts[:1], tids[:1, 0]), *_rt(s.squeeze[:, 0]))
    zr = lat.rot.repeat_interleave(n // keep, dim=1)
    zt = lat.trans.repeat_interleave(n // keep, dim=1)
    exact.decode_context(exact.context(pts[1:2], tids[:1, 0]), (zr, zt))
    wall3 = time.perf_counter() - t0
    out["stage3_model_s_per_candidate"] = round(wall3 / zr.shape[1], 7)
    out["stage3_model_shares"] = t3.shares(wall3)
    return out


def _rt(squeeze):
    from ragrasp.models.nets.heads import pose_to_rt

    R, t, _ = pose_to_rt(squeeze.double())
    return R, t


def measure_stage1(profile: str, scenes: int) -> dict:
    """Stage I on a finished run: ``scenes`` training scenes through `collect_scene` (temporary D^succ)."""
    import ragrasp.gai.collect as collect
    import ragrasp.gai.conditioning as cond
    from ragrasp.config import load_profile
    from ragrasp.dataset.store import list_shards
    from ragrasp.objects.library import build_object_set

    prof = load_profile(profile)
    ckpts = sorted((prof.run_dir / "models").glob("nflow_comp/**/checkpoint.pt"))
    succ = prof.run_dir / "gai" / "dsucc"
    if not ckpts or not succ.is_dir():
        raise SystemExit(f"--run {profile}: no finished run at {prof.run_dir} (needs models/nflow_comp and gai/dsucc)")
    net, tag, clouds = cond.model_and_clouds(ckpts[-1], prof.pointcloud_root)
    timers = Timers()
    _instrument(net.exact_copy(), timers)  # clouds complete on the exact copy
    _instrument(net, timers)
    call = cond.SceneClouds.__call__
    objects = build_object_set(prof.objects)
    sids = list_shards(succ)[:scenes]
    judge, write = collect.judge, collect.write_shard
    collect.judge = timers.wrap("mujoco", judge)
    collect.write_shard = timers.wrap("io", write)
    cond.SceneClouds.__call__ = timers.wrap("clouds", call)
    n = 0
    try:
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            for sid in sids:
                rows = collect.collect_scene(net, tag, clouds, objects.by_scene_id(sid), prof_types(succ, sid), prof.stage1,
                                             d, prof.evaluation.protocol, overwrite=True)  # fmt: skip
                n += sum(r["n_generated"] for r in rows)
            wall = time.perf_counter() - t0
    finally:
        collect.judge, collect.write_shard, cond.SceneClouds.__call__ = judge, write, call
    return {"profile": profile, "scenes": len(sids), "grasps": n, "s_per_grasp": round(wall / max(n, 1), 5),
            "shares": timers.shares(wall)}  # fmt: skip


def prof_types(succ_root: Path, sid: str) -> list[int]:
    """The types the run's Stage I generated for a scene (its shard's ledger)."""
    from ragrasp.dataset.store import read_shard

    return [int(r["type_id"]) for r in read_shard(succ_root, sid).attrs["ledger"]]


def _train_only(argv: list[str]) -> int:
    """``--train-only ITERS DATA_ROOT OUT_DIR``: the training measurements as one JSON line (the baseline's entry)."""
    import torch

    iters, root, dest = int(argv[0]), Path(argv[1]), Path(argv[2])
    torch.set_num_threads(1)
    import ragrasp

    out = {"train": measure_training(iters, root, dest, comp=False),
           "train_comp": measure_training(iters, root, dest, comp=True), "library": str(Path(ragrasp.__file__).parent)}
    print(json.dumps(out))
    return 0


def _baseline(checkout: Path, iters: int, root: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(checkout)}
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--train-only", str(iters), str(root), str(root / "baseline")],
                          cwd=str(checkout), env=env, capture_output=True, text=True)  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"baseline {checkout} failed:\n{proc.stderr[-2000:]}")
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    head = subprocess.run(["git", "-C", str(checkout), "rev-parse", "--short=12", "HEAD"], capture_output=True, text=True)
    out["commit"] = head.stdout.strip() or None
    if Path(out["library"]).resolve() != (checkout / "ragrasp").resolve():
        raise SystemExit(f"baseline ran {out['library']}, not {checkout / 'ragrasp'} (an installed ragrasp shadows it?)")
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--train-only"]:
        return _train_only(argv[1:])
    ap = argparse.ArgumentParser(prog="python -m ragrasp.bench.learning", description=__doc__.split("\n")[0])
    ap.add_argument("--iters", type=int, default=12, help="training iterations per model (default 12)")
    ap.add_argument("--n-candidates", type=int, default=100, help="sampling candidates per scene x type (default 100)")
    ap.add_argument("--keep", type=int, default=10)
    ap.add_argument("--run", default=None, metavar="PROFILE", help="also time Stage I on this finished run (e.g. tiny)")
    ap.add_argument("--scenes", type=int, default=2, help="Stage I scenes of --run (default 2)")
    ap.add_argument("--baseline", type=Path, default=None, metavar="DIR",
                    help="first run the training measurement on the ragrasp checkout DIR and print the ratio")
    args = ap.parse_args(argv)
    if args.iters < 2 or args.n_candidates < 1 or not 1 <= args.keep <= args.n_candidates or args.scenes < 1:
        ap.error("--iters must be >= 2, --scenes >= 1 and 1 <= --keep <= --n-candidates")
    if args.baseline is not None and not (args.baseline / "ragrasp" / "models" / "training.py").is_file():
        ap.error(f"--baseline {args.baseline}: expected a ragrasp checkout (no ragrasp/models/training.py under it)")
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        sids = _fixture(root)
        base = _baseline(args.baseline, args.iters, root) if args.baseline is not None else None
        train = measure_training(args.iters, root, root / "ours", comp=False)
        comp = measure_training(args.iters, root, root / "ours", comp=True)
        sampling = measure_sampling(train["checkpoint"], root, sids[:4], args.n_candidates, args.keep)
    stage1 = measure_stage1(args.run, args.scenes) if args.run else None
    out = {"train_it_per_s": train["it_per_s"], "train_comp_it_per_s": comp["it_per_s"],
           "train_cpu_it_per_s": train["cpu_it_per_s"], "train_comp_cpu_it_per_s": comp["cpu_it_per_s"], "train": train,
           "train_comp": comp, "sampling": sampling, "stage1": stage1, "iters": args.iters, "threads": 1}  # fmt: skip
    for part in ("train", "train_comp"):
        out[part].pop("checkpoint")
    if base is not None:
        out.update(baseline_commit=base["commit"], baseline_train_it_per_s=base["train"]["it_per_s"],
                   baseline_train_comp_it_per_s=base["train_comp"]["it_per_s"],
                   train_speedup=round(train["it_per_s"] / base["train"]["it_per_s"], 3),
                   train_comp_speedup=round(comp["it_per_s"] / base["train_comp"]["it_per_s"], 3),
                   baseline_train_cpu_it_per_s=base["train"]["cpu_it_per_s"],
                   baseline_train_comp_cpu_it_per_s=base["train_comp"]["cpu_it_per_s"],
                   train_cpu_speedup=round(train["cpu_it_per_s"] / base["train"]["cpu_it_per_s"], 3),
                   train_comp_cpu_speedup=round(comp["cpu_it_per_s"] / base["train_comp"]["cpu_it_per_s"], 3),
                   baseline_shares={"train": base["train"]["shares"], "train_comp": base["train_comp"]["shares"]},
                   identical_to_baseline=base["train"]["digest"] == train["digest"]
                   and base["train_comp"]["digest"] == comp["digest"])  # fmt: skip
    _print_table(out)
    print(json.dumps(out))
    return 0


def _print_table(out: dict) -> None:
    print("| stage | per unit | shares |\n|---|---|---|")
    fmt = lambda sh: ", ".join(f"{k} {100 * v:.0f} %" for k, v in sh.items())  # noqa: E731
    print(f"| training (Base nflow) | {out['train']['s_per_it']:.3f} s/it | {fmt(out['train']['shares'])} |")
    print(f"| training (+Comp nflow) | {out['train_comp']['s_per_it']:.3f} s/it | {fmt(out['train_comp']['shares'])} |")
    s = out["sampling"]
    print(f"| sampling (Base) | {1e3 * s['s_per_candidate']:.3f} ms/candidate | {fmt(s['shares'])} |")
    print(f"| Stage III model part | {1e3 * s['stage3_model_s_per_candidate']:.3f} ms/candidate | "
          f"{fmt(s['stage3_model_shares'])} |")  # fmt: skip
    if out["stage1"]:
        s1 = out["stage1"]
        print(f"| Stage I ({s1['profile']}) | {s1['s_per_grasp']:.3f} s/grasp | {fmt(s1['shares'])} |")
    if "train_speedup" in out:
        print(f"train_it_per_s {out['train_it_per_s']} vs baseline_train_it_per_s {out['baseline_train_it_per_s']}: "
              f"{out['train_speedup']}x (+Comp {out['train_comp_speedup']}x); per CPU second "
              f"{out['train_cpu_speedup']}x (+Comp {out['train_comp_cpu_speedup']}x); identical {out['identical_to_baseline']}")


if __name__ == "__main__":
    sys.exit(main())
