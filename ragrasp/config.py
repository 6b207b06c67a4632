"""Named run profiles (tiny / demo / full): one validated object per run.

A profile is YAML (a built-in name, `ragrasp/profiles/<name>.yaml`, or an existing .yaml path; see
`ragrasp.profiles.find_profile`) validated by `Profile`; unknown
keys anywhere fail with a ConfigError that lists the allowed keys. Flows and the CLI take the same
object, and its `version_hash()` goes into every cache key so a changed number recomputes.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ragrasp import PROJECT_ROOT
from ragrasp.errors import ConfigError
from ragrasp.gai.config import CompletionStageConfig, FlywheelConfig, Stage1Config, Stage2Config, Stage3Config
from ragrasp.models.train_settings import PresetName, TrainOverrides
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.profiles import builtin_profiles, find_profile
from ragrasp.sim.protocol import EvalProtocol
from ragrasp.synthesis.config import TEMPLATED_TYPES, SynthesisConfig
from ragrasp.validation import Versioned, deep_merge, validate_config


class PerceptionConfig(BaseModel):
    """Partial point clouds: views per scene, points per view, ray/render backend."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_views: int = Field(4, ge=1)
    n_points: int = Field(4096, ge=1)
    backend: Literal["auto", "egl", "multiray", "embree"] = "auto"
    seed: int = 0


class BuiltinGraspConfig(BaseModel):
    """The built-in heuristic grasp set evaluated by the foundation pipeline."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    per_scene: int = Field(4, ge=1)
    seed: int = 0


class EvaluationConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    workers: int = Field(2, ge=1)
    grasps_per_task: int = Field(16, ge=1)  # cache/resume granularity of the evaluation fan-out
    protocol: EvalProtocol = Field(default_factory=EvalProtocol)


class SynthesisStageConfig(BaseModel):
    """Stage 0: which grasp types, how many fitted inits per (scene, type), seed, and the
    synthesizer's own settings (`synthesizer`: fit / refine / pregrasp / thresholds, YAML-reachable)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = True
    types: tuple[int, ...] | None = None  # None: every type the synthesizer has templates for
    n_inits: int = Field(8, ge=1)
    seed: int = 0
    synthesizer: SynthesisConfig = Field(default_factory=SynthesisConfig)

    @field_validator("types")
    @classmethod
    def _templated_types(cls, v: tuple[int, ...] | None) -> tuple[int, ...] | None:
        """Stage 0 can only synthesise a type it has a template for; an unknown id would otherwise
        fail deep inside the first synthesis task (or, listed next to good ones, just yield nothing)."""
        if v is None:
            return v
        if not v:
            raise ValueError(f"must not be empty (leave it out for every templated type {sorted(TEMPLATED_TYPES)})")
        bad = [t for t in v if t not in TEMPLATED_TYPES]
        if bad:
            raise ValueError(f"no grasp template for type(s) {bad}; templated types: {sorted(TEMPLATED_TYPES)}")
        if len(set(v)) != len(v):
            raise ValueError(f"type ids repeat: {list(v)}")
        return v


class DatasetConfig(BaseModel):
    """Where the training dataset comes from (every later stage reads it from `Profile.dataset_root`).

    ``source: synthesize`` (default): Stage 0 synthesizes typed grasps for the profile's objects.
    ``source: import``: the peer files under ``path`` (``format``: dgb | dexonomy | bodex, read by
    `ragrasp.dataset.formats`) are imported into the run's store and every grasp is evaluated once by
    our evaluator (`ragrasp.dataset.verdicts`), replacing Stage 0. Each grasp's object id (its
    obj_path / scene_path basename) must be a mesh ``<objects.mesh_dir>/<object_id>.<ext>`` and its
    scale one of ``objects.scales`` (`ragrasp.dataset.object_match`). ``type``: the grasp type id
    (1-33) of grasps whose files carry no type label (DGB without ``tmpl_name``, BODex; not allowed for
    Dexonomy, whose folders name the type), else they stay untyped (0). ``clip``: clip joints onto our limits instead of
    rejecting them (such grasps are judged by our evaluator like every other)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    source: Literal["synthesize", "import"] = "synthesize"
    format: Literal["dgb", "dexonomy", "bodex"] | None = None
    path: Path | None = None
    type: int | None = Field(None, ge=1, le=33)
    clip: bool = False

    @model_validator(mode="after")
    def _import_needs_format_and_path(self) -> "DatasetConfig":
        if self.source == "import" and (self.format is None or self.path is None):
            raise ValueError("dataset.source 'import' needs dataset.format (dgb, dexonomy or bodex) and dataset.path "
                             "(the folder of peer files)")  # fmt: skip
        if self.type is not None and self.format == "dexonomy":
            raise ValueError("dataset.type is for dgb / bodex files; Dexonomy files carry their type in their "
                             "'<id>_<Type>' folders")  # fmt: skip
        if self.source == "synthesize" and (self.format is not None or self.path is not None):
            raise ValueError("dataset.format / dataset.path are for source 'import'; source is 'synthesize'")
        return self


class LearningConfig(BaseModel):
    """The learning core: which models, which training preset, how they are sampled and judged."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = True
    preset: PresetName = "tiny"
    methods: tuple[Literal["nflow", "diffusion"], ...] = ("nflow", "diffusion")
    train_overrides: TrainOverrides = Field(default_factory=TrainOverrides)  # typed; unset = the preset's
    n_candidates: int = Field(100, ge=1)
    keep: int = Field(10, ge=1)
    mode: Literal["base", "completion"] = "base"
    # torch threads of round 0's +Comp training. It waits for the completion net, so it starts last; more
    # than one thread pays only while it trains alone: next to a running evaluation two threads on one
    # free core were 3x slower than one (the demo's profile notes). Fixed per profile (`TrainSettings.threads`).
    comp_threads: int = Field(1, ge=1, le=64)
    # where training, sampling, inversion and DAS training compute: "auto" = CUDA when torch sees a GPU.
    # "cpu" is the tested default and is left out of the profile hash (`Profile.hash_payload`); the
    # resolved device goes into each training / selector config (`ragrasp.models.device`).
    device: Literal["auto", "cpu", "cuda"] = "cpu"


class ExecutionConfig(BaseModel):
    """Where the CPU-heavy fan-outs run (flows.runners.task_runner): ``process`` = a local process
    pool of ``workers``; ``dask`` = Prefect's Dask task runner on the cluster at ``dask_address``
    (``tcp://host:8786``) or, without one, a local cluster of ``workers`` single-threaded processes.
    Not part of `Profile.version_hash`: where a task runs never changes its result, so caches are shared."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    runner: Literal["process", "dask"] = "process"
    workers: int = Field(2, ge=1)
    dask_address: str | None = None


_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


class Profile(Versioned, BaseModel):
    """Everything one pipeline run needs."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    name: str
    storage_root: Path = Path("storage")
    objects: ObjectSetConfig = Field(default_factory=ObjectSetConfig)
    perception: PerceptionConfig = Field(default_factory=PerceptionConfig)
    builtin_grasps: BuiltinGraspConfig = Field(default_factory=BuiltinGraspConfig)
    evaluation: EvaluationConfig = Field(default_factory=EvaluationConfig)
    synthesis: SynthesisStageConfig = Field(default_factory=SynthesisStageConfig)
    dataset: DatasetConfig = Field(default_factory=DatasetConfig)
    learning: LearningConfig = Field(default_factory=LearningConfig)
    completion: CompletionStageConfig = Field(default_factory=CompletionStageConfig)
    stage1: Stage1Config = Field(default_factory=Stage1Config)
    stage2: Stage2Config = Field(default_factory=Stage2Config)
    stage3: Stage3Config = Field(default_factory=Stage3Config)
    flywheel: FlywheelConfig = Field(default_factory=FlywheelConfig)
    execution: ExecutionConfig = Field(default_factory=ExecutionConfig)
    # The test object set (`python -m ragrasp.testset.read` only): never trained on, retrieved from,
    # validated or chosen on; its ids must not meet the run's (checked below).
    test_objects: ObjectSetConfig | None = None

    @field_validator("name")
    @classmethod
    def _safe_name(cls, v: str) -> str:
        """The name is a folder under `<storage_root>/runs/`: one plain path component, nothing else."""
        if not _NAME.fullmatch(v):
            raise ValueError(f"profile name {v!r} must be 1-64 letters, digits, '_', '-', '.' starting with a letter "
                             "or digit (it names the run folder storage_root/runs/<name>)")  # fmt: skip
        return v

    @model_validator(mode="before")
    @classmethod
    def _caches_under_storage_root(cls, data):
        """Put the CoACD cache under this profile's storage root unless the YAML says otherwise."""
        if not isinstance(data, dict):
            return data
        root = Path(data.get("storage_root", "storage"))
        root = root if root.is_absolute() else PROJECT_ROOT / root
        objects = data.get("objects", {})
        if isinstance(objects, ObjectSetConfig):
            if objects.decomposition_cache is None:
                objects = objects.model_copy(update={"decomposition_cache": root / "cache" / "decomposition"})
        elif isinstance(objects, dict):
            objects = {"decomposition_cache": root / "cache" / "decomposition", **objects}
        return {**data, "objects": objects}

    @model_validator(mode="before")
    @classmethod
    def _test_cache_under_storage_root(cls, data):
        """The test set's CoACD cache goes where the run's goes (the storage root), like `objects`'."""
        if not isinstance(data, dict) or not isinstance(data.get("test_objects"), dict):
            return data
        root = Path(data.get("storage_root", "storage"))
        root = root if root.is_absolute() else PROJECT_ROOT / root
        return {**data, "test_objects": {"decomposition_cache": root / "cache" / "decomposition", **data["test_objects"]}}

    @model_validator(mode="after")
    def _test_set_disjoint(self) -> "Profile":
        """A test object that is also a run object would be trained on (and would share its views in
        the point-cloud store, keyed by scene id): refuse any shared id, naming some of them."""
        if self.test_objects is None:
            return self
        from ragrasp.objects.ids import disjointness_problem

        problem = disjointness_problem(self.objects, self.test_objects, files_too=False)
        if problem:
            raise ValueError(problem)
        return self

    @model_validator(mode="after")
    def _flywheel_has_its_stages(self) -> "Profile":
        """Stage I+ retrains the Base and +Comp nflows and re-runs Stages I and III: without any of
        them it would silently do nothing (or fail deep in the pipeline), so refuse it here."""
        if not self.flywheel.enabled:
            return self
        missing = [name for name, ok in (("learning.enabled", self.learning.enabled),
                                         ("'nflow' in learning.methods", "nflow" in self.learning.methods),
                                         ("completion.enabled", self.completion.enabled),
                                         ("stage1.enabled", self.stage1.enabled),
                                         ("stage3.enabled", self.stage3.enabled)) if not ok]  # fmt: skip
        if missing:
            raise ValueError(f"flywheel.enabled needs {', '.join(missing)} (it retrains the Base and +Comp nflows "
                             "and re-runs Stages I and III)")  # fmt: skip
        return self

    def hash_payload(self) -> dict:
        """Every setting except `execution` (where tasks run never changes what they compute); the
        default `dataset` / `flywheel` sections and an unset `test_objects` are left out, so profiles
        from before them keep their hash."""
        exclude = {"execution"} | ({"dataset"} if self.dataset == DatasetConfig() else set())
        if self.flywheel == FlywheelConfig():
            exclude.add("flywheel")
        if self.test_objects is None:
            exclude.add("test_objects")
        payload = self.model_dump(mode="json", exclude=exclude)
        if payload["learning"].get("device") == "cpu":  # profiles from before `learning.device` keep their hash
            payload["learning"].pop("device")
        return payload

    @property
    def root(self) -> Path:
        """Absolute artifact root (relative roots are taken from the project directory)."""
        return self.storage_root if self.storage_root.is_absolute() else PROJECT_ROOT / self.storage_root

    @property
    def run_dir(self) -> Path:
        return self.root / "runs" / self.name

    @property
    def dataset_root(self) -> Path:
        """The profile's own grasp dataset (shards/ + manifests): profiles never share shards. Stage 0
        writes it (``dataset.source: synthesize``) or the import + validation does (``import``: the
        peer files stay where they are, read-only); every later stage reads it from here."""
        return self.run_dir / "dataset"

    @property
    def pointcloud_root(self) -> Path:
        return self.root / "pointclouds"


def load_profile(name_or_path: str | Path, overrides: dict | None = None) -> Profile:
    """Load a built-in profile by name or a YAML file by path (`ragrasp.profiles.find_profile` says
    which); `overrides` merge on top (nested)."""
    src = find_profile(name_or_path)
    text, where = src.read_text(), src.label
    try:
        data = yaml.safe_load(text) or {}
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: not valid YAML ({exc})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level, got {type(data).__name__}")
    data = deep_merge(data, overrides or {})
    prof = validate_config(Profile, data, where)
    if (not src.builtin or overrides) and prof.name in builtin_profiles():
        _refuse_builtin_name_clash(prof, where)
    return prof


def _flat(d: dict, prefix: str = "") -> dict:
    return {k2: v2 for k, v in d.items()
            for k2, v2 in (_flat(v, f"{prefix}{k}.").items() if isinstance(v, dict) else [(f"{prefix}{k}", v)])}  # fmt: skip


def _refuse_builtin_name_clash(prof: Profile, where: str) -> None:
    """A custom profile named like a built-in one would write into that run's folder: refuse.

    Allowed when it is identical to the built-in profile, or keeps its outputs under another
    storage root (the run folders then differ).
    """
    builtin = load_profile(prof.name)
    if prof.root != builtin.root or prof.version_hash() == builtin.version_hash():
        return
    mine, theirs = _flat(prof.model_dump(mode="json")), _flat(builtin.model_dump(mode="json"))
    differ = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
    raise ConfigError(f"{where}: name {prof.name!r} is a built-in profile's, but this profile differs from it "
                      f"({', '.join(differ[:4])}{', ...' if len(differ) > 4 else ''}); its outputs would overwrite "
                      f"{prof.run_dir}. Give it its own name")  # fmt: skip
