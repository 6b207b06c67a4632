"""Which models serve `ragrasp grasp` / `serve`: a run folder, a model bundle, or the shipped bundle.

Order: ``--bundle DIR`` (a bundle made by `ragrasp bundle`); ``--run`` (a run folder or its +Comp
checkpoint); neither: the most capable trained run in the storage root (`ragrasp.inference.runs`),
and where there is none, the bundle that ships with ragrasp (`ragrasp.inference.bundle.load.DEFAULT_BUNDLE`),
so a fresh clone with an empty ``storage/`` still gives grasps. A bundle's every sha256 is checked
before it is used. The three helpers below read the same facts from either kind of source.
"""

from __future__ import annotations

import os
from pathlib import Path

from ragrasp.inference.errors import InputError
from ragrasp.inference.runs import Stage3Settings, TrainedRun

__all__ = ["is_bundle", "load_source", "resolve_source", "source_settings", "source_types", "storage_for"]


def is_bundle(source) -> bool:
    return not isinstance(source, TrainedRun)


def resolve_source(run: str | os.PathLike | None, bundle: str | os.PathLike | None, storage_root):
    """A `TrainedRun` or a verified `Bundle` (see the module docstring); InputError (one line) otherwise."""
    from ragrasp.inference.runs import resolve_run

    if run is not None and bundle is not None:
        raise InputError(f"--run {run} and --bundle {bundle}: expected one of them (a run folder or a model bundle)")
    if bundle is not None:
        from ragrasp.inference.bundle.load import open_bundle

        return open_bundle(bundle)
    if run is not None:
        return resolve_run(run, storage_root)
    try:
        return resolve_run(None, storage_root)
    except InputError as exc:
        from ragrasp.inference.bundle.load import DEFAULT_BUNDLE, open_bundle

        if not (DEFAULT_BUNDLE / "manifest.json").is_file():
            raise InputError(f"{exc}, or --bundle DIR (no shipped bundle at {DEFAULT_BUNDLE})") from None
        return open_bundle(DEFAULT_BUNDLE)


def source_types(source) -> tuple[int, ...]:
    """The grasp types the source has D^succ for."""
    if is_bundle(source):
        return tuple(int(t) for t in source.config["types"])
    from ragrasp.inference.runs import run_types

    return run_types(source)


def source_settings(source) -> Stage3Settings:
    """The Stage III settings the source's run sampled with."""
    if not is_bundle(source):
        from ragrasp.inference.runs import stage3_settings

        return stage3_settings(source)
    s = source.config["stage3"]
    try:
        return Stage3Settings(int(s["n_retr"]), str(s["fill"]), float(s["jitter"]), int(s["candidates_per_grasp"]),
                              f"bundle {source.run_dir} (its run's {s.get('source', 'Stage III settings')})")  # fmt: skip
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"{source.run_dir / 'config.json'}: field 'stage3' unreadable ({type(exc).__name__}: {exc}); "
                         "expected n_retr, fill, jitter, candidates_per_grasp") from None  # fmt: skip


def load_source(source):
    """The source in memory (`LoadedRun`), once per process."""
    if is_bundle(source):
        from ragrasp.inference.bundle.load import load_bundle

        return load_bundle(source)
    from ragrasp.inference.pipeline import load_trained

    return load_trained(source)


def storage_for(source, storage_root) -> Path:
    """The storage root whose caches (CoACD parts for --verify) a source's requests use."""
    return Path(storage_root) if is_bundle(source) else source.run_dir.parent.parent
