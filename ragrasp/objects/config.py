"""Configuration of an object set (pydantic v2, unknown keys rejected).

`extra="forbid"` because a misspelt key in a profile (say `n_object`) would otherwise be
ignored silently and the run would use a default the user did not ask for.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    field_validator,
    model_serializer,
    model_validator,
)

from ragrasp.validation import validate_config
from ragrasp.objects.procedural import ALL_KINDS

_KINDS = ALL_KINDS


class CoacdParams(BaseModel):
    """CoACD arguments; defaults are the fast settings of platform_notes §3 (0.05-16.5 s/mesh)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    threshold: float = Field(0.1, gt=0)
    max_convex_hull: int = 8
    preprocess_resolution: int = Field(30, ge=1)
    resolution: int = Field(1000, ge=1)
    mcts_iterations: int = Field(50, ge=1)
    mcts_nodes: int = Field(10, ge=1)
    seed: int = 0


class ObjectSetConfig(BaseModel):
    """Which objects, at which scales, with which mass.

    source: "procedural" (n_objects, seed, kinds), "mesh_folder" (mesh_dir, limit) or
        "pybullet_random_urdfs" (limit; needs the optional pybullet package).
    scales: AABB half-diagonals [m]; the protocol's floating scales by default.
    mass: every object's mass [kg] (the protocol fixes 0.1 through density).
    decomposition: non-convex meshes: "auto" (CoACD if installed, else convex hull), "coacd", "hull".
    decomposition_cache: folder of cached CoACD results; a profile sets `<storage_root>/cache/
        decomposition` (everything a run writes stays under its storage root).
    exclude: object ids left out of the set (every scale), e.g. another run's held-out objects, so
        that a validation run (`ragrasp.studies.gai_validation_run`) never sees them; an id the source does
        not produce is an error, not a silent no-op.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    source: Literal["procedural", "mesh_folder", "pybullet_random_urdfs"] = "procedural"
    n_objects: int = Field(18, ge=0)
    seed: int = Field(0, ge=0)
    kinds: tuple[str, ...] = _KINDS
    scales: tuple[float, ...] = (0.06, 0.08, 0.10, 0.12)
    mesh_dir: Path | None = None
    limit: int | None = Field(None, ge=0)
    mass: float = Field(0.1, gt=0)
    decomposition: Literal["auto", "coacd", "hull"] = "auto"
    coacd: CoacdParams = CoacdParams()
    decomposition_cache: Path | None = None
    exclude: tuple[str, ...] = ()

    @model_serializer(mode="wrap")
    def _omit_empty_exclude(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """Leave ``exclude`` out of the dump while it is empty: the dump keys every cache, so object
        sets that existed before the field keep their cache keys (and their finished runs)."""
        data = handler(self)
        if not self.exclude:
            data.pop("exclude", None)
        return data

    @field_validator("kinds")
    @classmethod
    def _known_kinds(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        if not v:
            raise ValueError("kinds must not be empty")
        unknown = [k for k in v if k not in _KINDS]
        if unknown:
            raise ValueError(f"unknown kind(s) {unknown}; valid kinds: {list(_KINDS)}")
        return v

    @field_validator("scales")
    @classmethod
    def _positive_unique_scales(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if not v:
            raise ValueError("scales must not be empty")
        if any(not (s > 0) for s in v):
            raise ValueError(f"scales must be > 0 m, got {list(v)}")
        mm = [int(round(s * 1000)) for s in v]
        if len(set(mm)) != len(mm):
            raise ValueError(f"scales must differ at millimetre resolution (scene ids), got {list(v)}")
        return v

    @model_validator(mode="after")
    def _mesh_dir_for_folder(self) -> "ObjectSetConfig":
        if self.source == "mesh_folder" and self.mesh_dir is None:
            raise ValueError("source='mesh_folder' needs mesh_dir")
        return self

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "ObjectSetConfig":
        """Validate a plain dict (from YAML); errors become ConfigError naming key and allowed keys."""
        return validate_config(cls, data, "object set config")
