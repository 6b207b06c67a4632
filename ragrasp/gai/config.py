"""Settings of the GAI stages, reachable from a profile (``completion``, ``stage1``, ``stage3``,
``flywheel`` keys)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["CompletionStageConfig", "FlywheelConfig", "Stage1Config", "Stage2Config", "Stage3Config"]


class CompletionStageConfig(BaseModel):
    """Completion network trained on the training split's views (PCN-style, `ragrasp.models.completion`).

    ``net``: keyword arguments of `CompletionConfig` (empty: its defaults). ``n_partial``: points per
    input view (use the grasp model's ``n_points``, the size it will see at sampling time)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = True
    steps: int = Field(1500, ge=1)
    batch_size: int = Field(16, ge=1)
    lr: float = Field(1e-3, gt=0)
    n_partial: int = Field(1024, ge=16)
    n_complete: int = Field(2048, ge=16)
    seed: int = 0
    net: dict[str, Any] = Field(default_factory=dict)


class Stage1Config(BaseModel):
    """Stage I: per training scene x type, ``n_pred`` grasps from the +Comp flow (each the top
    ``n_pred`` of ``n_pred * candidates_factor`` by likelihood, exactly how the deployed model samples),
    all evaluated; successes form D^succ."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = True
    n_pred: int = Field(20, ge=1)
    candidates_factor: int = Field(10, ge=1)
    seed: int = 0


class FlywheelConfig(BaseModel):
    """Stage I+ (the data flywheel, issue #23 item 4): with ``enabled``, after Stage I the Base and
    +Comp nflows are trained again from scratch (same configs, seed, schedule and object split) on
    Stage 0 ∪ D^succ of the training scenes, Stage I is run once more with the round-1 +Comp model
    (D^succ₁, its own ledger and retrieval index) and Table 4 gains the rows Base₁ and GAI₁ with their
    paired differences to round 0. Off by default: it roughly doubles training and Stage I.

    Its own section rather than a ``stage1`` key: Stage I's settings are an input of every round-0
    collection task, so a switch among them would re-collect round 0 whenever it is flipped."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = False


class Stage3Config(BaseModel):
    """Stage III (GAI sampling) and the ablation. The candidate budget is the learning section's
    (``n_candidates``, ``keep``), so every ablation row ranks the same number of candidates;
    ``n_retr``: retrieved successes per (test scene, type), capped at the budget (the rest are random
    latents); ``fill`` / ``jitter``: how the rest of the budget is filled (random latents, or perturbed
    retrieved latents: `ragrasp.gai.sampler`). The defaults (10 retrieved, jitter fill, σ = 0.25) were
    chosen on a validation split of the demo run's *training* objects among {100, 30} x random fill and
    {30, 10} x jitter (`python -m ragrasp.studies.gai_tune`; docs/results/history.md); the paper's reading, all
    100 candidates retrieved, is ``n_retr: 100, fill: random``. ``fig5_types``: types evaluated at every
    training snapshot for Fig. 5 (empty: the first two training types)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = True
    n_retr: int = Field(10, ge=0)
    fill: Literal["random", "jitter"] = "jitter"
    jitter: float = Field(0.25, ge=0)
    seed: int = 0
    fig5: bool = True
    fig5_types: tuple[int, ...] = ()
    bootstrap: int = Field(1000, ge=10)


class Stage2Config(BaseModel):
    """Stage II (DAS) and the type-conditioned evaluation (Table 2, Fig. 6). ``selector``: overrides of
    `ragrasp.das.SelectorConfig` for both the DAS net and the single-label baseline (same schedule);
    ``taus``: the DAS sweep; ``float32_tau_one``: also report DAS at tau = 1.0 with float32 sigmoids
    (the saturation behaviour of a plain float32 implementation, see `ragrasp.das.select`).
    ``operating_points``: also report the paper's "Ours(div)" and "Ours(succ)" rows, their τ chosen
    among ``taus`` on a validation split (``val_fraction`` of the training objects, no simulation,
    `ragrasp.das.validate`): succ = best expected success there, div = most types per object within
    ``tolerance`` points of single-label there."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = True
    selector: dict[str, Any] = Field(default_factory=dict)
    taus: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1)
    float32_tau_one: bool = True
    operating_points: bool = True
    val_fraction: float = Field(0.25, gt=0, lt=1)
    tolerance: float = Field(2.0, ge=0)
    seed: int = 0
