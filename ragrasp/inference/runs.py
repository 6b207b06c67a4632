"""Which trained run serves `ragrasp grasp`: given explicitly, or the most capable one in storage.

A run directory (``storage/runs/<profile>``) is usable for GAI inference when it has the +Comp model
(``models/nflow_comp/[data-<fingerprint>/]checkpoint.pt``, completion net attached), the retrieval index
(``gai/index``) and D^succ (``gai/dsucc``); DAS adds ``das/das/checkpoint.pt``. "Most capable" =
the most of those stages, then the largest Stage I ledger (more evaluated attempts), then the newest
checkpoint, so `ragrasp grasp mesh.obj -o g.parquet` picks up the run the README's main command made.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ragrasp.inference.errors import InputError

__all__ = ["Stage3Settings", "TrainedRun", "find_runs", "resolve_run", "run_types", "stage3_settings"]

COMP_CKPT = Path("models") / "nflow_comp" / "checkpoint.pt"
DAS_CKPT = Path("das") / "das" / "checkpoint.pt"
#: Stage III's GAI samples store (`flows.gai.stage3_stage`): its shards record the settings they were sampled with.
STAGE3_SAMPLES = Path("gai") / "samples_gai"


@dataclass(frozen=True)
class TrainedRun:
    """The files of one trained run that inference reads."""

    run_dir: Path
    checkpoint: Path
    index_dir: Path
    dsucc_root: Path
    ledger: Path
    das_checkpoint: Path | None

    @property
    def name(self) -> str:
        return self.run_dir.name

    @property
    def pointcloud_root(self) -> Path:
        """The storage root's view store (``storage/pointclouds``): the training scenes' views."""
        return self.run_dir.parent.parent / "pointclouds"

    def describe(self) -> str:
        """Which models serve the grasps (printed by `ragrasp grasp` / `serve`)."""
        return f"run {self.run_dir} (model {self.checkpoint.name}, D^succ {self.dsucc_root.name})"

    def missing(self) -> list[str]:
        need = {"+Comp checkpoint": self.checkpoint, "retrieval index": self.index_dir / "index.json",
                "D^succ": self.dsucc_root, "Stage I ledger": self.ledger}  # fmt: skip
        return [f"{k} ({p})" for k, p in need.items() if not p.exists()]

    def capability(self) -> tuple:
        rows, readable = 0, True
        if self.ledger.exists():
            import pyarrow.parquet as pq

            try:
                rows = pq.ParquetFile(self.ledger).metadata.num_rows
            except Exception:  # noqa: BLE001 - an unreadable ledger ranks last; `run_types` names the problem
                readable = False
        mtime = self.checkpoint.stat().st_mtime if self.checkpoint.exists() else 0.0
        return (len(self.missing()) == 0 and readable, self.das_checkpoint is not None, rows, mtime)


def comp_checkpoint(run_dir: Path) -> Path:
    """The run's +Comp checkpoint: ``models/nflow_comp/checkpoint.pt``, or, where training folders are
    keyed on the data (``models/nflow_comp/data-<fingerprint>/``), the most recently written one."""
    flat = run_dir / COMP_CKPT
    keyed = sorted(flat.parent.glob("data-*/checkpoint.pt"), key=lambda p: p.stat().st_mtime)
    return keyed[-1] if keyed else flat


def _from_run_dir(run_dir: Path, checkpoint: Path | None = None) -> TrainedRun:
    das = run_dir / DAS_CKPT
    return TrainedRun(run_dir, checkpoint or comp_checkpoint(run_dir), run_dir / "gai" / "index",
                      run_dir / "gai" / "dsucc", run_dir / "gai" / "stage1_ledger.parquet",
                      das if das.exists() else None)  # fmt: skip


def find_runs(storage_root: str | os.PathLike) -> list[TrainedRun]:
    """Every run under ``storage_root/runs`` with a +Comp checkpoint, most capable first."""
    runs_dir = Path(storage_root) / "runs"
    runs = [_from_run_dir(d) for d in sorted(runs_dir.iterdir()) if d.is_dir()] if runs_dir.is_dir() else []
    return sorted([r for r in runs if r.checkpoint.exists()], key=lambda r: r.capability(), reverse=True)


def resolve_run(run: str | os.PathLike | None, storage_root: str | os.PathLike) -> TrainedRun:
    """A run directory, a +Comp checkpoint inside one (``<run>/models/nflow_comp/checkpoint.pt``), or
    None for the most capable run in storage. Raises InputError naming what is missing."""
    if run is None:
        runs = [r for r in find_runs(storage_root) if not r.missing()]
        if not runs:
            raise InputError(f"{Path(storage_root) / 'runs'}: no trained run with a +Comp model, retrieval index and "
                             "D^succ; run `python -m flows.full_pipeline --profile tiny` first or pass --run")  # fmt: skip
        return runs[0]
    path = Path(run)
    if path.is_file():
        models = next((p for p in path.resolve().parents if p.name == "models"), None)
        if models is None:
            raise InputError(f"{path}: expected a run's +Comp checkpoint <run>/{COMP_CKPT} (or pass the run directory)")
        found = _from_run_dir(models.parent, path)
    elif path.is_dir():
        found = _from_run_dir(path)
    else:
        raise InputError(f"--run {path}: no such run directory or checkpoint")
    missing = found.missing()
    if missing:
        raise InputError(f"--run {path}: not a trained GAI run; missing " + ", ".join(missing))
    return found


def run_types(run: TrainedRun) -> tuple[int, ...]:
    """The grasp types the run has Stage I attempts (and so D^succ) for, from its ledger (cheap)."""
    import pyarrow.parquet as pq

    try:
        # ParquetFile, not read_table: the latter imports pyarrow.dataset (0.1 s of every `ragrasp grasp`)
        col = pq.ParquetFile(run.ledger).read(columns=["type_id"]).column("type_id").to_pylist()
    except Exception as exc:  # noqa: BLE001 - pyarrow raises ArrowInvalid / OSError / KeyError for bad files
        raise InputError(f"{run.ledger}: unreadable Stage I ledger ({type(exc).__name__}: {exc}); expected the "
                         "Parquet file Stage I writes (re-run the pipeline for this run)") from None  # fmt: skip
    types = tuple(sorted({int(t) for t in col}))
    if not types:
        raise InputError(f"{run.ledger}: the Stage I ledger has no rows; expected D^succ for at least one type")
    return types


@dataclass(frozen=True)
class Stage3Settings:
    """How Stage III sampled in this run, so `ragrasp grasp` samples the same way: retrieved latents per
    type (``n_retr``), how the rest of the budget is filled (``fill``, ``jitter``), candidates per kept
    grasp; ``source`` says where they were read."""

    n_retr: int
    fill: str
    jitter: float
    candidates_per_grasp: int
    source: str


def stage3_settings(run: TrainedRun) -> Stage3Settings:
    """The run's own Stage III settings, read from its GAI samples store (``gai/samples_gai``; every shard
    records ``n_retr``, ``fill``, ``jitter``, ``n_candidates`` and ``keep``: `ragrasp.gai.sampler`). A run
    without Stage III samples gets `Stage3Config`'s defaults, and ``source`` says so."""
    from ragrasp.dataset.store import list_shards, shard_dir
    from ragrasp.dataset.zarr_io import open_shard
    from ragrasp.errors import StoreError

    root = run.run_dir / STAGE3_SAMPLES
    sids = list_shards(root)
    if not sids:
        from ragrasp.gai.config import Stage3Config  # pydantic: only for a run without Stage III samples

        d = Stage3Config()
        return Stage3Settings(d.n_retr, d.fill, d.jitter, 10, f"Stage III defaults ({root} has no GAI samples)")
    try:
        attrs = open_shard(shard_dir(root, sids[0]))[1]["extra"]  # the sampler's attrs (`samples_shard`)
        n_cand, keep = int(attrs["n_candidates"]), int(attrs["keep"])
        fill = str(attrs["fill"])
        settings = Stage3Settings(int(attrs["n_retr"]), fill, float(attrs.get("jitter", 0.0)),
                                  max(1, n_cand // max(keep, 1)), f"{root} ({len(sids)} scenes)")  # fmt: skip
    except (StoreError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{shard_dir(root, sids[0])}: unreadable Stage III settings ({type(exc).__name__}: {exc}); "
                         "expected a GAI samples shard with n_retr / fill / n_candidates / keep") from None  # fmt: skip
    if fill not in ("random", "jitter") or settings.n_retr < 0 or settings.jitter < 0:
        raise InputError(f"{shard_dir(root, sids[0])}: Stage III settings n_retr {settings.n_retr}, fill {fill!r}, "
                         f"jitter {settings.jitter}; expected n_retr >= 0, fill random|jitter, jitter >= 0")  # fmt: skip
    return settings
