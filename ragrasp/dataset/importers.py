"""The one ingest driver for peer grasp data (DexGraspBench, Dexonomy, BODex) into the store.

Formats are plug-ins (`ragrasp.dataset.formats`: one reader per format in one table); this
module walks a source folder, hands every file to its format's reader, checks joint limits,
collects every rejection in one place (`_Collector`: the report's list and the shards'
``rejected`` rows, or the first problem raised when ``strict``) and writes one store shard per
object x scale with source ``import:<format>``. Conventions (eval_protocol.md section 3,
ragrasp.hand.constants):

- Joints: DGB / Dexonomy MJCF order equals ours (OURS_TO_DGB); BODex URDF order has the thumb
  first (or the file's ``joint_names``). Joints whose axes are flipped between the Menagerie and
  gymnasium-robotics models change sign (`DGB_JOINT_SIGNS`: FFJ4, MFJ4, THJ2, THJ1). Our hand uses
  the Menagerie joint ranges (the ones BODex, Dexonomy and DGB use), so peer grasps with e.g. J3 or
  THJ1 slightly below 0 are inside the limits.
- Joint limits (ragrasp.hand.limits.joint_limits) are checked at the pre-grasp and grasp with
  tolerance ``limit_tol`` (default `LIMIT_TOL` = 0.02 rad: MuJoCo's limits are soft, and simulated
  data, ours included, can sit that far past them; such records are stored unchanged, so an
  export -> import round trip is exact). Records further out are rejected with reason
  ``joint_limits`` unless ``clip=True``: then they are clipped onto the limits and stored with
  ``source_success = -1`` (not yet validated: the source's verdict was for another pose), counted
  in `ImportReport.clipped`. The squeeze pose is a control target and may lie past the limits.
- Wrist: DGB / Dexonomy roots sit 0.034 m below the palm (`from_dgb_pose`); BODex URDF roots are
  mapped to DGB's MJCF root first. Hands are stored in the object frame (``obj_pose`` composed out).
- Object ids come from ``obj_path`` / ``scene_path`` (the object folder's basename, sanitised).
  With ``objects=`` (a profile's object set) every (object id, scale) must be one of its scenes
  (`ragrasp.dataset.object_match`): checked after reading, before anything is written.
- Record ids: the file's ``ragrasp_record_id`` (our exporter writes it) else ``<file>#<index>`` /
  the file path; files are read in natural order ('2.npy' before '10.npy'), so an export -> import
  round trip keeps every grasp's id and its place in the shard.

Bad input: a missing, empty (no matching file) or all-corrupt source raises `ImportSourceError`
naming the files and nothing is written; otherwise malformed files and records are rejected one
by one (`RecordFormatError`: file, key, record) and listed, by file name, in the report's summary,
so one bad file loses nothing else. ``strict=True`` raises the first problem instead.

Security: these formats are pickled numpy dicts; loading a pickle can run code, so import only
files from a source you trust.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ragrasp.dataset.formats import FORMATS as FORMAT_TABLE
from ragrasp.dataset.formats import format_for
from ragrasp.dataset.formats._common import ConvertedFile
from ragrasp.dataset.describe import generator_info, write_description
from ragrasp.dataset.manifest import build_manifest
from ragrasp.dataset.object_match import check_scenes
from ragrasp.dataset.schema import UNTYPED
from ragrasp.dataset.shard import ShardData, make_shard
from ragrasp.dataset.store import read_shard, write_shard
from ragrasp.errors import GraspRecordError, ImportSourceError, RecordFormatError
from ragrasp.hand.constants import JOINT_NAMES, POSE_DIM
from ragrasp.objects.asset import scene_id as make_scene_id
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.sim.revalidate import Revalidation, revalidate_grasps

FORMATS = tuple(FORMAT_TABLE)
LIMIT_TOL = 0.02  # [rad] soft-limit overshoot accepted as is (= the synthesizer's joint_tol)
_FILE_LEVEL = ("unreadable", "missing_key", "bad_shape", "bad_value", "non_finite", "type_unknown", "scale_unknown")


@dataclass
class RejectedRecord:
    """One file or record that was not imported, and why."""

    file: str
    reason: str  # 'unreadable', 'missing_key', 'bad_shape', 'non_finite', 'bad_value', 'joint_limits', ...
    key: str | None = None
    index: int | None = None
    detail: str = ""


@dataclass
class ImportReport:
    """What an import did: counts, the rejected records with reasons, and the shards it touched."""

    format: str
    src: Path
    root: Path
    n_files: int = 0
    converted: int = 0  # grasps read from the files (new + already present)
    new: int = 0  # grasps in shards written now
    present: int = 0  # grasps of shards that were already complete (left alone, nothing written)
    rejected: list[RejectedRecord] = field(default_factory=list)
    clipped: int = 0  # records clipped onto the joint limits (clip=True), stored as not yet validated
    written: list[str] = field(default_factory=list)  # scene ids written now
    skipped: list[str] = field(default_factory=list)  # scene ids already complete (left alone)

    @property
    def shards(self) -> list[str]:
        return sorted(self.written + self.skipped)

    def reasons(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for r in self.rejected:
            out[r.reason] = out.get(r.reason, 0) + 1
        return dict(sorted(out.items()))

    def corrupt_files(self) -> list[str]:
        """Files rejected as a whole (unreadable, missing key, bad shape, ...), in order."""
        return list(dict.fromkeys(r.file for r in self.rejected if r.index is None))

    def summary(self, max_files: int = 10) -> str:
        """One paragraph: counts, rejection reasons, and the corrupt files by name."""
        clipped = f", {self.clipped} clipped onto the joint limits (not yet validated)" if self.clipped else ""
        text = (f"import:{self.format} {self.src}: {self.n_files} files, {self.converted} grasps read: {self.new} new, "
                f"{self.present} already present{clipped}, {len(self.rejected)} rejected {self.reasons()}; shards "
                f"written {len(self.written)}, already complete {len(self.skipped)} under {self.root}")  # fmt: skip
        bad = self.corrupt_files()
        if bad:
            names = ", ".join(bad[:max_files]) + (f" ... and {len(bad) - max_files} more" if len(bad) > max_files else "")
            text += f"\ncorrupt files ({len(bad)}): {names}"
        return text


@dataclass
class _Scene:
    object_id: str
    scale: float
    rows: list[tuple[ConvertedFile, int]] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    obj_paths: set[str] = field(default_factory=set)


class _Collector:
    """The single place a rejection goes: the report (and, for a record that belongs to a scene,
    that shard's ``rejected`` rows), or, when strict, raised at once."""

    def __init__(self, report: ImportReport, strict: bool) -> None:
        self.report, self.strict = report, strict

    def add(self, exc: RecordFormatError, scene: _Scene | None = None, record_id: str = "", type_id: int = 0) -> None:
        if self.strict:
            raise exc
        detail = str(exc) if scene is None else str(exc).split(": ", 1)[-1]
        self.report.rejected.append(RejectedRecord(exc.file, exc.reason, exc.key, exc.index, detail))
        if scene is not None:
            scene.rejected.append({"record_id": record_id, "type_id": type_id, "stage": "import",
                                   "reason": exc.reason, "detail": detail})  # fmt: skip


def _limits(cf: ConvertedFile, clip: bool, tol: float) -> tuple[list[str | None], np.ndarray]:
    """Per record: None if inside the limits (+- tol), else what is out; and which got clipped."""
    from ragrasp.hand.limits import joint_limits

    lo, hi = joint_limits()
    out: list[str | None] = []
    clipped = np.zeros(len(cf.grasp), bool)
    for i in range(len(cf.grasp)):
        problem = None
        for stage in ("pregrasp", "grasp"):
            q = getattr(cf, stage)[i, 7:]
            bad = (q < lo - tol) | (q > hi + tol)
            if bad.any():
                j = int(np.argmax(bad))
                problem = problem or f"{stage} joint {JOINT_NAMES[j]} = {q[j]:.4f} outside [{lo[j]:.3f}, {hi[j]:.3f}]"
        if problem and clip:
            for stage in ("pregrasp", "grasp"):
                getattr(cf, stage)[i, 7:] = np.clip(getattr(cf, stage)[i, 7:], lo, hi)
            cf.source_success[i] = -1
            clipped[i], problem = True, None
        out.append(problem)
    return out, clipped


def _natural_key(path: Path) -> list:
    """'a/2.npy' before 'a/10.npy': digit runs compare as numbers (DGB numbers its files 0..N-1)."""
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", path.as_posix())]


def _files(src: Path, pattern: str) -> list[Path]:
    if src.is_file():
        return [src]
    if not src.exists():
        raise ImportSourceError(f"{src}: import source does not exist")
    if not src.is_dir():
        raise ImportSourceError(f"{src}: import source is neither a file nor a directory")
    return sorted((p for p in src.rglob(pattern) if p.is_file() and not any(s.startswith(".") for s in p.parts)),
                  key=_natural_key)  # fmt: skip


def ingest(fmt: str, src: str | os.PathLike, root: str | os.PathLike, *, type_id: int | None = None,
           base_scale: float | None = None, clip: bool = False, limit_tol: float = LIMIT_TOL,
           overwrite: bool = False, strict: bool = False, update_manifest: bool = True,
           objects: ObjectSetConfig | None = None, replace_changed: bool = False) -> ImportReport:  # fmt: skip
    """Import every `fmt` file under `src` into the store at `root` (module docstring).

    `replace_changed`: a complete shard whose record ids (grasps + rejections) differ from what the
    source gives now is replaced (the source changed); one with the same ids is left alone, with
    the verdicts our evaluator wrote into it.

    `objects`: the object set the grasps must belong to (ImportSourceError naming the unmatched
    object ids and expected mesh files, before anything is written); None skips the check."""
    spec = format_for(fmt)
    src, root = Path(src), Path(root)
    files = _files(src, spec.pattern)
    if not files:
        raise ImportSourceError(f"{src}: no {spec.pattern} files to import as {fmt} ({spec.description}); "
                                "nothing written")  # fmt: skip
    options = {"type_id": type_id} if fmt != "dexonomy" else {"type_id": type_id, "base_scale": base_scale}
    report = ImportReport(fmt, src, root, n_files=len(files))
    collect = _Collector(report, strict)
    scenes: dict[str, _Scene] = {}
    base = src if src.is_dir() else src.parent
    for path in files:
        try:
            cf = spec.read(path, path.relative_to(base), **options)
        except RecordFormatError as exc:
            collect.add(exc)
            continue
        for exc in cf.bad:
            collect.add(exc)
        problems, clipped = _limits(cf, clip, limit_tol)
        report.clipped += int(clipped.sum())
        for i in range(len(cf.grasp)):
            sid = make_scene_id(cf.object_ids[i], cf.scales[i])
            scene = scenes.setdefault(sid, _Scene(cf.object_ids[i], float(cf.scales[i])))
            scene.obj_paths.add(cf.obj_path)
            if abs(scene.scale - cf.scales[i]) > 1e-9:
                collect.add(RecordFormatError(path, None, "scale_conflict", f"scale {cf.scales[i]:g} differs from "
                                              f"{scene.scale:g} already stored as scene {sid}", i))  # fmt: skip
            elif problems[i]:
                collect.add(RecordFormatError(path, None, "joint_limits", problems[i], i), scene, cf.record_ids[i],
                            cf.type_id)  # fmt: skip
            else:
                scene.rows.append((cf, i))
    if not any(s.rows for s in scenes.values()):
        bad = report.corrupt_files()
        raise ImportSourceError(
            f"{src}: none of the {len(files)} {fmt} files gave a usable grasp; nothing written. "
            f"Rejections {report.reasons()}" + (f"; corrupt files: {', '.join(bad[:10])}" if bad else "")
            + (f"; first: {report.rejected[0].detail}" if report.rejected else ""))  # fmt: skip
    if objects is not None:
        check_scenes([(s.object_id, s.scale) for s in scenes.values()], objects, src)
    for sid, scene in sorted(scenes.items()):
        data = _scene_shard(fmt, src, scene)
        report.converted += len(data)
        if write_shard(root, data, overwrite=overwrite or (replace_changed and _changed(root, data))):
            report.written.append(sid)
            report.new += len(data)
        else:
            report.skipped.append(sid)
            report.present += len(data)
    if update_manifest:
        write_description(root, generator_info(f"import:{fmt}", {"src": str(src), "type_id": type_id,
                                                                  "base_scale": base_scale, "clip": clip}))  # fmt: skip
    return report


def _changed(root: Path, data: ShardData) -> bool:
    """A complete shard of `data`'s scene holds other records than `data` (False when there is none)."""
    from ragrasp.dataset.store import is_complete

    if not is_complete(root, data.scene_id):
        return False
    old = read_shard(root, data.scene_id)
    ids = lambda d: sorted([*d.record_id.tolist(), *d.rejected.record_id.tolist()])  # noqa: E731
    return ids(old) != ids(data)


def _scene_shard(fmt: str, src: Path, scene: _Scene) -> ShardData:
    def pick(attr: str) -> np.ndarray:
        return np.array([getattr(cf, attr)[i] for cf, i in scene.rows]).reshape(len(scene.rows), POSE_DIM)

    return make_shard(
        scene.object_id, scene.scale, pick("pregrasp"), pick("grasp"), pick("squeeze"),
        np.array([cf.type_id for cf, _ in scene.rows], dtype=np.int16), source=f"import:{fmt}",
        record_id=np.array([cf.record_ids[i] for cf, i in scene.rows], dtype=str),
        source_success=np.array([cf.source_success[i] for cf, i in scene.rows], dtype=np.int8),
        rejected=scene.rejected, attrs={"format": fmt, "import_src": str(src), "obj_paths": sorted(scene.obj_paths)},
    )  # fmt: skip


def import_dgb(src: str | os.PathLike, root: str | os.PathLike, *, type_id: int = UNTYPED, **kwargs) -> ImportReport:
    """Import a DexGraspBench `graspdata/` folder (one `.npy` dict per grasp) into the store at `root`.
    Grasps are untyped (0) unless the file has a `tmpl_name` or `type_id` is given."""
    return ingest("dgb", src, root, type_id=type_id, **kwargs)


def import_dexonomy(src: str | os.PathLike, root: str | os.PathLike, *, type_id: int | None = None,
                    base_scale: float | None = None, **kwargs) -> ImportReport:  # fmt: skip
    """Import Dexonomy batched success files (e.g. `succ_collect/<id>_<Type>/<obj>/*.npy`)."""
    return ingest("dexonomy", src, root, type_id=type_id, base_scale=base_scale, **kwargs)


def import_bodex(src: str | os.PathLike, root: str | os.PathLike, *, type_id: int = UNTYPED, **kwargs) -> ImportReport:
    """Import raw BODex output (`**/*_grasp.npy` with robot_pose (1, N, 3, 29)). Untyped by default."""
    return ingest("bodex", src, root, type_id=type_id, **kwargs)


def import_dataset(fmt: str, src: str | os.PathLike, root: str | os.PathLike, **kwargs) -> ImportReport:
    """Dispatch on `fmt` in FORMATS ('dgb', 'dexonomy', 'bodex')."""
    format_for(fmt)
    return ingest(fmt, src, root, **kwargs)


# --- re-validation (the simulator side lives in ragrasp.sim.revalidate) -------------------------


def revalidate(
    source: ImportReport | ShardData | Iterable[ShardData] | object,
    lookup,
    n: int = 20,
    seed: int = 0,
    *,
    source_success: np.ndarray | None = None,
    protocol=None,
    workers: int = 1,
    verbose: bool = True,
) -> Revalidation:
    """Re-test a seeded sample of `n` imported grasps in our evaluator (`revalidate_grasps`).

    `source`: an ImportReport (its shards are read from the store), one or more ShardData, or a
    GraspSet (then pass its flags as `source_success`: 1 / 0 / -1 per grasp, or None)."""
    from ragrasp.sim.grasp_set import GraspSet

    if isinstance(source, ImportReport):
        source = [read_shard(source.root, sid) for sid in source.shards]
    if isinstance(source, ShardData):
        source = [source]
    if isinstance(source, GraspSet):
        grasps = source
        flags = np.full(len(grasps), -1, np.int8) if source_success is None else np.asarray(source_success, np.int8)
    else:
        shards = [s for s in source if len(s)]
        if not shards:
            raise GraspRecordError("revalidate: no grasps to evaluate")
        grasps = GraspSet.concatenate([s.to_grasp_set() for s in shards])
        flags = np.concatenate([s.source_success for s in shards])
    return revalidate_grasps(grasps, lookup, flags, n, seed, protocol=protocol, workers=workers, verbose=verbose)


__all__ = ["FORMATS", "LIMIT_TOL", "ImportReport", "RejectedRecord", "import_bodex", "import_dataset", "import_dexonomy",
           "import_dgb", "ingest", "revalidate"]  # fmt: skip
