"""Completion + retrieval benchmark (a command, not a test): `python -m ragrasp.bench.completion`.

1. Builds a procedural object set and its (partial view -> complete surface) pairs
   (`ragrasp.models.pairs`), split by object id into train and held-out objects.
2. Trains a small PCN (`ragrasp.models.completion`) on the train pairs for a fixed time budget
   (the step count is calibrated from the measured step time so the cosine schedule completes).
3. Chamfer distance on held-out objects [mm] (½(mean a→b + mean b→a) of Euclidean nearest
   distances, vs the 2048-point complete surface sample): the completed cloud (1024 points) vs the
   trivial baseline, the partial cloud itself (1024 points).
4. Retrieval (RAGrasp §3.3: nearest neighbour by squared L2 on the global feature). Queries: every
   view of every held-out scene; gallery: *all other* views of all scenes (train and held-out).
   A hit: the nearest neighbour is another view of the same scene (same object, same scale).
   Fairness: "with" and "without" use the same encoder architecture, the same initial weights,
   the same objective (SupCon on train scenes, `ragrasp.models.contrastive.train_contrastive`), seed, steps and
   augmentation; they differ only in their input: the raw partial views ("without") or the PCN
   completions of those same views ("with"); each arm's encoder is trained and queried on its own
   kind of input (as in the paper, where the flow's backbone sees completed clouds and the Base
   baseline partial ones). Held-out objects are never seen by the completion net or the encoders.
   Extras: same-object-id rate (any scale), the untrained encoder (same init), the PCN's own
   global feature of the partial view (a "completion-derived" feature without decoding), and a
   translation-invariant control (encoder with `center=True` on partial views): does completion
   help beyond removing the view-dependent centroid offset?; and "merged" (the observed points
   plus the predicted ones, resampled to 1024), trained like the other arms.
   Caveat: the "with" encoder is trained on completions of *training* views, which the PCN has
   fitted (lower Chamfer than on held-out views), so that arm sees a train/test shift that the
   "without" arm does not.

`retrieval_gain_ci95` is a 95 % bootstrap interval of (with − without) that resamples whole
held-out objects (their views are not independent queries). Time-budgeted by default (step
counts calibrated from measured step times, so numbers vary with machine load);
`--completion-steps` / `--encoder-steps` fix them for a reproducible run.

The last line printed is one JSON object.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import numpy as np
import torch

from ragrasp.models.checkpoints import save_completion_checkpoint
from ragrasp.models.completion import CompletionTrainConfig, train_completion
from ragrasp.models.contrastive import ContrastiveConfig, train_contrastive
from ragrasp.models.nets.completion import CompletionConfig, CompletionNet, chamfer_distance, complete_points
from ragrasp.models.nets.encoder import (
    EncoderConfig,
    ObjectEncoder,
    encode_points,
    retrieval_hits,
    retrieval_rate,
)
from ragrasp.models.pairs import PairConfig, build_pairs
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.library import build_object_set


def _chamfer_mm(pred: np.ndarray, target: np.ndarray, batch: int = 32) -> np.ndarray:
    out = []
    for s in range(0, len(pred), batch):
        cd = chamfer_distance(torch.as_tensor(pred[s : s + batch]), torch.as_tensor(target[s : s + batch]),
                              reduction="none")  # fmt: skip
        out.append(cd.numpy() * 1e3)
    return np.concatenate(out)


def _calibrated_steps(model: CompletionNet, partial, complete, index, batch_size: int, budget_s: float) -> tuple[int, float]:
    """Completion steps that fit `budget_s`, from the timed steps of a throw-away copy of `model`."""
    probe = copy.deepcopy(model)
    train_completion(probe, partial, complete, CompletionTrainConfig(steps=1, batch_size=batch_size),
                     target_index=index)  # warm-up: first-call overhead  # fmt: skip
    n = 5
    t0 = time.perf_counter()
    train_completion(probe, partial, complete, CompletionTrainConfig(steps=n, batch_size=batch_size),
                     target_index=index)  # fmt: skip
    per_step = (time.perf_counter() - t0) / n
    return max(20, int(budget_s / per_step)), per_step


def _calibrated_encoder_steps(clouds, labels, seed: int, budget_s: float) -> int:
    torch.manual_seed(seed)
    probe = ObjectEncoder()
    train_contrastive(probe, clouds, labels, ContrastiveConfig(steps=1, seed=seed))  # warm-up
    n = 5
    t0 = time.perf_counter()
    train_contrastive(probe, clouds, labels, ContrastiveConfig(steps=n, seed=seed))
    return max(20, int(budget_s / ((time.perf_counter() - t0) / n)))


def _train_encoder(clouds, labels, cfg: ContrastiveConfig, enc_cfg: EncoderConfig, init_seed: int):
    torch.manual_seed(init_seed)
    enc = ObjectEncoder(enc_cfg)
    t0 = time.perf_counter()
    losses = train_contrastive(enc, clouds, labels, cfg)
    return enc, losses, time.perf_counter() - t0


def _cluster_bootstrap_ci(diff: np.ndarray, clusters: np.ndarray, seed: int, n_boot: int = 2000) -> tuple[float, float]:
    """95 % interval of mean(diff) resampling whole clusters (held-out objects) with replacement:
    the views of one object are not independent queries."""
    keys, inv = np.unique(clusters, return_inverse=True)
    sums = np.bincount(inv, weights=diff.astype(float), minlength=len(keys))
    counts = np.bincount(inv, minlength=len(keys)).astype(float)
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(keys), size=(n_boot, len(keys)))
    means = sums[pick].sum(1) / counts[pick].sum(1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(lo), float(hi)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-objects", type=int, default=54, help="procedural objects (9 kinds)")
    ap.add_argument("--scales", type=float, nargs="+", default=[0.06, 0.10])
    ap.add_argument("--views", type=int, default=8, help="rendered views per scene")
    ap.add_argument("--held-out-fraction", type=float, default=0.25)
    ap.add_argument("--completion-seconds", type=float, default=150.0, help="time budget (calibrates the steps)")
    ap.add_argument("--completion-steps", type=int, default=None, help="fixed step count (reproducible; overrides seconds)")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--encoder-seconds", type=float, default=35.0, help="per encoder arm")
    ap.add_argument("--encoder-steps", type=int, default=None, help="fixed SupCon steps per arm (overrides seconds)")
    ap.add_argument("--no-extras", action="store_true", help="skip the centred-partial and merged arms")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on a busy 2-core box)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="optional folder: checkpoint, loss history, summary JSON")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    t_start = time.perf_counter()
    objects = build_object_set(ObjectSetConfig(n_objects=args.n_objects, seed=args.seed, scales=tuple(args.scales)))
    pcfg = PairConfig(n_views=args.views, held_out_fraction=args.held_out_fraction, seed=args.seed)
    train, held = build_pairs(objects, pcfg)
    t_data = time.perf_counter() - t_start
    if len(held) == 0 or len(train) == 0:
        raise SystemExit(f"need train and held-out objects, got {len(set(train.object_ids))} / "
                         f"{len(set(held.object_ids))}: raise --n-objects (>= 2 per kind) or --held-out-fraction")  # fmt: skip
    print(f"[data] {len(set(train.object_ids))} train / {len(set(held.object_ids))} held-out objects, "
          f"{len(train)} / {len(held)} pairs, {t_data:.1f} s", flush=True)  # fmt: skip

    # ---- completion -------------------------------------------------------------------------
    torch.manual_seed(args.seed)
    model = CompletionNet(CompletionConfig())
    if args.completion_steps is not None:
        steps, budget = args.completion_steps, None
        print(f"[completion] {steps} steps of batch {args.batch_size}", flush=True)
    else:
        steps, per_step = _calibrated_steps(model, train.partial, train.complete, train.scene_index,
                                            args.batch_size, args.completion_seconds)  # fmt: skip
        budget = 1.5 * args.completion_seconds  # safety stop if the machine gets slower mid-run
        print(f"[completion] {per_step:.2f} s/step -> {steps} steps of batch {args.batch_size}", flush=True)
    tcfg = CompletionTrainConfig(steps=steps, batch_size=args.batch_size, seed=args.seed, time_budget_s=budget)
    res = train_completion(model, train.partial, train.complete, tcfg, target_index=train.scene_index,
                           log_every=max(1, steps // 10))  # fmt: skip
    print(f"[completion] {res.step} steps in {res.wall_s:.1f} s", flush=True)

    held_dense = complete_points(model, held.partial)
    train_dense = complete_points(model, train.partial)
    cd_held = _chamfer_mm(held_dense, held.targets)
    cd_held_base = _chamfer_mm(held.partial, held.targets)
    cd_train = _chamfer_mm(train_dense, train.targets)
    cd_train_base = _chamfer_mm(train.partial, train.targets)
    print(f"[chamfer] held-out: completed {cd_held.mean():.2f} mm vs partial {cd_held_base.mean():.2f} mm; "
          f"train: completed {cd_train.mean():.2f} mm vs partial {cd_train_base.mean():.2f} mm; "
          f"completion better on {np.mean(cd_held < cd_held_base):.0%} of held-out views", flush=True)  # fmt: skip

    # ---- retrieval --------------------------------------------------------------------------
    n_tr = len(train)
    all_partial = np.concatenate([train.partial, held.partial])
    all_dense = np.concatenate([train_dense, held_dense])
    # merged: the observed points plus the predicted ones, resampled back to 1024 (seeded)
    both = np.concatenate([all_partial, all_dense], axis=1)
    pick = np.random.default_rng(args.seed).integers(0, both.shape[1], size=(len(both), all_partial.shape[1]))
    all_merged = np.take_along_axis(both, pick[..., None], axis=1)
    scene_label = np.concatenate([train.scene_index, held.scene_index + len(train.scene_ids)])
    obj_names = np.array(train.object_ids + held.object_ids)
    obj_label = obj_names[scene_label]
    queries = np.arange(n_tr, len(all_partial))
    if args.encoder_steps is not None:
        enc_steps, enc_budget = args.encoder_steps, None
    else:
        enc_steps = _calibrated_encoder_steps(train.partial, train.scene_index, args.seed, args.encoder_seconds)
        enc_budget = 2.0 * args.encoder_seconds
    ccfg = ContrastiveConfig(steps=enc_steps, seed=args.seed, time_budget_s=enc_budget)
    print(f"[encoder] {enc_steps} SupCon steps per arm", flush=True)

    torch.manual_seed(args.seed + 1)  # the same initial weights as every trained arm
    untrained = ObjectEncoder()
    r_untr_without = retrieval_rate(encode_points(untrained, all_partial), scene_label, queries)
    r_untr_with = retrieval_rate(encode_points(untrained, all_dense), scene_label, queries)

    arms = [("without", all_partial, EncoderConfig()), ("with", all_dense, EncoderConfig())]
    if not args.no_extras:
        arms += [("without_centred", all_partial, EncoderConfig(center=True)), ("with_merged", all_merged, EncoderConfig())]
    hits, obj_hits, enc_losses = {}, {}, {}
    for name, clouds, ecfg in arms:
        enc, losses, wall = _train_encoder(clouds[:n_tr], train.scene_index, ccfg, ecfg, args.seed + 1)
        feats = encode_points(enc, clouds)
        hits[name] = retrieval_hits(feats, scene_label, queries)
        obj_hits[name] = retrieval_hits(feats, obj_label, queries)
        enc_losses[name] = losses
        print(f"[retrieval] {name}: {len(losses)} steps {wall:.0f} s, supcon {np.mean(losses[:10]):.3f} -> "
              f"{np.mean(losses[-10:]):.3f}; same-scene NN rate {hits[name].mean():.3f}, "
              f"same-object-id {obj_hits[name].mean():.3f}", flush=True)  # fmt: skip
    with torch.no_grad():
        model.eval()
        pcn_feat = np.concatenate([model.encode(torch.as_tensor(all_partial[s : s + 64])).numpy()
                                   for s in range(0, len(all_partial), 64)])  # fmt: skip
    r_pcn = retrieval_rate(pcn_feat, scene_label, queries)
    diff = hits["with"].astype(float) - hits["without"].astype(float)
    ci = _cluster_bootstrap_ci(diff, obj_label[queries], args.seed)
    chance = (args.views - 1) / (len(all_partial) - 1)

    def r(x: float | None, nd: int = 4):
        return None if x is None else round(float(x), nd)

    summary = {
        "held_out_chamfer_mm": r(cd_held.mean(), 3),
        "baseline_partial_chamfer_mm": r(cd_held_base.mean(), 3),
        "retrieval_same_object_rate_with_completion": r(hits["with"].mean()),
        "retrieval_same_object_rate_without": r(hits["without"].mean()),
        "retrieval_gain_ci95": [r(ci[0]), r(ci[1])],
        "held_out_views_improved_by_completion": r(np.mean(cd_held < cd_held_base)),
        "train_chamfer_mm": r(cd_train.mean(), 3),
        "train_baseline_partial_chamfer_mm": r(cd_train_base.mean(), 3),
        "retrieval_same_object_id_rate_with_completion": r(obj_hits["with"].mean()),
        "retrieval_same_object_id_rate_without": r(obj_hits["without"].mean()),
        "retrieval_rate_without_centred_encoder": None if args.no_extras else r(hits["without_centred"].mean()),
        "retrieval_rate_with_merged_partial_and_completion": None if args.no_extras else r(hits["with_merged"].mean()),
        "retrieval_rate_untrained_encoder_with": r(r_untr_with),
        "retrieval_rate_untrained_encoder_without": r(r_untr_without),
        "retrieval_rate_pcn_latent_of_partial": r(r_pcn),
        "retrieval_chance_rate": r(chance),
        "n_queries": int(len(queries)),
        "gallery_size": int(len(all_partial) - 1),
        "n_train_objects": len(set(train.object_ids)),
        "n_held_out_objects": len(set(held.object_ids)),
        "completion_steps": res.step,
        "completion_batch_size": args.batch_size,
        "completion_train_s": r(res.wall_s, 1),
        "encoder_steps_per_arm": enc_steps,
        "threads": args.threads,
        "seed": args.seed,
        "wall_s": r(time.perf_counter() - t_start, 1),
    }
    if args.out:
        import pyarrow as pa

        from ragrasp.atomic import write_parquet, write_text

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        save_completion_checkpoint(out / "completion.pt", model, result=res, train_cfg=tcfg)
        write_parquet(pa.Table.from_pylist(res.history), out / "completion_history.parquet")
        write_text(json.dumps({**summary, "encoder_losses": enc_losses}, indent=1), out / "summary.json")
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
