"""Peer grasp formats as plug-ins: one private reader module per format, all in one table.

A reader turns one source file into a `ConvertedFile` (ragrasp's canonical 29-vectors: palm-frame
wrist, our joint order and axis signs, object frame) or raises `RecordFormatError` naming file,
key and record; records that are bad inside an otherwise readable batched file go to
`ConvertedFile.bad`. Readers know nothing about the store, joint limits or reporting: the one
ingest driver (`ragrasp.dataset.importers`) owns those. Adding a format = one module with
`PATTERN` and `read(path, rel, **options)` plus one line in `FORMATS`.

Must not import: the store, the importers driver, the simulator.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ragrasp.dataset.formats import bodex, dexonomy, dgb
from ragrasp.dataset.formats._common import ConvertedFile
from ragrasp.errors import GraspRecordError


@dataclass(frozen=True)
class Format:
    """One peer format: its name, the files it reads under a source folder, and its reader."""

    name: str
    pattern: str  # glob for rglob under the source folder
    read: Callable[..., ConvertedFile]  # read(path, rel, type_id=..., base_scale=...)
    description: str


FORMATS: dict[str, Format] = {
    "dgb": Format("dgb", dgb.PATTERN, dgb.read, "DexGraspBench graspdata/ (one .npy dict per grasp)"),
    "dexonomy": Format("dexonomy", dexonomy.PATTERN, dexonomy.read, "Dexonomy batched succ_collect/<type>/ files"),
    "bodex": Format("bodex", bodex.PATTERN, bodex.read, "raw BODex *_grasp.npy (robot_pose (1, N, 3, 29))"),
}


def format_for(name: str) -> Format:
    """The table entry of `name`, or GraspRecordError listing the known formats."""
    try:
        return FORMATS[name]
    except KeyError:
        raise GraspRecordError(f"unknown import format {name!r}; expected one of {tuple(FORMATS)}") from None


def reader_for(name: str, **options) -> Callable[[Path, Path], ConvertedFile]:
    """`read(path, rel)` of format `name` with its options bound."""
    fmt = format_for(name)
    return lambda path, rel: fmt.read(path, rel, **options)


__all__ = ["FORMATS", "ConvertedFile", "Format", "format_for", "reader_for"]
