"""Small frozen input models shared by several tasks (what a task is asked to do, in one argument).

Why pydantic models and not positional lists: a task called with eleven positional arguments is
easy to call with two of them swapped, and its cache key is then silently wrong. A model names each
field, validates it once (a bad type fails in the flow, not inside a pool worker), and Prefect
hashes it through its JSON dump, so equal inputs give equal keys across runs and any changed field
changes the key.

What stays *outside* these models, at the task's top level: upstream futures (Prefect resolves
futures only in a task's own arguments, not inside a model), file parameters named in
``cached_options(reads=...)`` (keyed on content, looked up by parameter name), and object-set
configs (the key fingerprints the mesh folder of a top-level `ObjectSetConfig`).
"""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["SampleSpec", "TrainData"]


class TrainData(BaseModel):
    """The data one training run sees: the dataset store, the clouds, the object split, and the
    data key (config hash + content fingerprint of the training grasps, from `split`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    data_key: str
    dataset_root: Path
    pointcloud_root: Path
    train_scenes: tuple[str, ...]
    val_scenes: tuple[str, ...] = ()


class SampleSpec(BaseModel):
    """What to sample: every scene x type (or a per-scene plan {scene: {type: kept}} from a type
    selector), ``keep`` of ``n`` candidates each, from the clouds under ``pointcloud_root``.

    One spec serves the held-out evaluation, GAI and random sampling, so every ablation row is asked
    for the same budget in the same words."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    scene_ids: tuple[str, ...]
    types: tuple[int, ...] | dict[str, dict[int, int]]
    pointcloud_root: Path
    n: int = Field(ge=1)
    keep: int = Field(ge=1)

    def type_ids(self) -> list[int] | dict[str, dict[int, int]]:
        """The types in the form the library's samplers take (a list, or the plan mapping)."""
        return dict(self.types) if isinstance(self.types, dict) else list(self.types)
