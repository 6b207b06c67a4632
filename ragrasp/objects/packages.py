"""The optional packages an object set's sources read, checked before any work.

Why a check of its own: the LIBERO, Meta-World and pybullet sources read files of optional wheels.
Without this, a run on a machine that lacks one fails inside its first pipeline task with a
traceback; the entry points (`ragrasp ... --profile`, `python -m flows.*`) call
`check_installed` right after loading the profile, so the user gets one line with the install
command instead. Profiles themselves stay loadable without the packages (docs, listings, tests).
"""

from __future__ import annotations

from ragrasp.errors import AssetNotFoundError
# ObjectSetConfig appears in annotations only (no import: this module is read at every CLI start).

__all__ = ["check_installed", "missing_package"]


def missing_package(source: str) -> str | None:
    """Why `source` cannot read its files here (the one-line AssetNotFoundError text), or None."""
    try:
        if source == "libero":
            from ragrasp.objects.libero import libero_assets_dir

            libero_assets_dir()
        elif source == "metaworld":
            from ragrasp.objects.metaworld_set import metaworld_objects_dir

            metaworld_objects_dir()
        elif source in ("pybullet_random_urdfs", "pybullet_data_meshes"):
            from ragrasp.objects.pybullet_set import pybullet_data_dir

            pybullet_data_dir(source)
    except AssetNotFoundError as e:
        return str(e)
    return None


def check_installed(cfg: "ObjectSetConfig | None", what: str = "objects") -> None:
    """AssetNotFoundError (one line: which source, which package, the install command) for the first
    source of `cfg` whose package is missing; None when every source can read its files."""
    if cfg is None:
        return
    for k, src in enumerate(cfg.source_list()):
        problem = missing_package(src.source)
        if problem:
            where = f"{what}.sources[{k}]" if cfg.sources else what
            raise AssetNotFoundError(f"{where}: {problem}")
