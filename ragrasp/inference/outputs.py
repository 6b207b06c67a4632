"""What `ragrasp grasp -o OUT` writes: the grasps (Parquet or NPZ, + the DexGraspBench layout), a PNG
contact sheet of the top grasps, and a one-screen text summary. All written atomically, and only
after every grasp was computed, so a failure leaves nothing half-written.

No data loss (`check_outputs`, run before any work and again just before writing): an output path
may hold only a file this command wrote earlier (recognised by its mark: the grasp file's
``ragrasp_grasp`` metadata, the PNG's ``ragrasp_grasp`` text chunk, the summary's first line, the
``.ragrasp_grasp`` marker file inside ``<stem>_dgb/``), which a re-run replaces; any other existing
file or folder there is refused, and so is any output that is, or whose ``_dgb`` folder holds, an input
(the object file, the --camera file) or that lies inside the run. Temporary names are hidden,
unique siblings (`ragrasp.atomic`), never a name a user could own.

Poses are ragrasp's 29-number layout in the *object frame* (origin = the object's AABB centre,
metres, +z up), like every other grasp file of the project (`ragrasp render` / `evaluate` read them);
the file's metadata holds ``frame_offset`` / ``frame_rotation`` / ``units`` to map them back to the
input file's frame: p_input = rotationᵀ (p_obj + offset) / units.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ragrasp.inference.errors import InputError

# Writers import pyarrow / the dataset schema / MuJoCo when they run: `check_outputs` runs before any
# work and must answer fast (ragrasp.dataset's package import alone takes seconds).
if TYPE_CHECKING:  # the pipeline imports torch
    from ragrasp.inference.pipeline import GraspResult

__all__ = ["DGB_MARKER", "check_outputs", "contact_sheet", "output_paths", "summary_text", "write_outputs",
           "written_by_grasp"]  # fmt: skip

META_KEY = "ragrasp_grasp"
DGB_MARKER = ".ragrasp_grasp"
SUMMARY_HEAD = "ragrasp grasp: "
#: Outputs that are folders, replaced whole on every run, recognised by the `DGB_MARKER` file in them.
FOLDERS = {"dgb": "the DexGraspBench output", "glb": "the --glb folder of 3D scenes"}


def output_paths(out: str | os.PathLike, sheet: bool = True, dgb: bool = True,
                 glb: str | os.PathLike | None = None) -> dict[str, Path]:  # fmt: skip
    """grasps file (OUT, .parquet or .npz), ``<stem>_sheet.png``, ``<stem>_summary.txt``, ``<stem>_dgb/``
    (without the sheet / DGB folder when they are not asked for), and the ``--glb`` folder when given."""
    out = Path(out)
    if out.suffix not in (".parquet", ".npz"):
        raise InputError(f"-o {out}: expected a .parquet or .npz file name")
    stem = out.with_suffix("")
    paths = {"grasps": out, "sheet": Path(f"{stem}_sheet.png"), "summary": Path(f"{stem}_summary.txt"),
             "dgb": Path(f"{stem}_dgb")}  # fmt: skip
    if not sheet:
        paths.pop("sheet")
    if not dgb:
        paths.pop("dgb")
    if glb is not None:
        paths["glb"] = Path(glb)
    return paths


def written_by_grasp(what: str, path: Path) -> bool:
    """Does ``path`` (an existing output of kind ``what``) carry the mark of an earlier `ragrasp grasp`?"""
    try:
        if what in FOLDERS:
            return path.is_dir() and (path / DGB_MARKER).is_file()
        if not path.is_file():
            return False
        if what == "grasps" and path.suffix == ".parquet":
            import pyarrow.parquet as pq

            return META_KEY.encode() in (pq.read_schema(path).metadata or {})
        if what == "grasps":
            with np.load(path, allow_pickle=False) as z:
                return "meta" in z.files and json.loads(str(z["meta"])).get("writer") == "ragrasp grasp"
        if what == "sheet":
            from PIL import Image

            with Image.open(path) as im:
                return im.format == "PNG" and META_KEY in getattr(im, "text", {})
        if what == "summary":
            with open(path, "rb") as fh:
                return fh.read(len(SUMMARY_HEAD)).decode("utf-8", "replace") == SUMMARY_HEAD
    except Exception:  # noqa: BLE001 - anything unreadable is not ours
        return False
    return False


def _same(a: Path, b: Path) -> bool:
    try:
        return a.resolve() == b.resolve() or (a.exists() and b.exists() and os.path.samefile(a, b))
    except OSError:
        return False


def check_outputs(out: str | os.PathLike, inputs: Iterable[str | os.PathLike] = (), *, sheet: bool = True,
                  dgb: bool = True, inside_forbidden: Iterable[str | os.PathLike] = (),
                  glb: str | os.PathLike | None = None) -> dict[str, Path]:  # fmt: skip
    """The output paths for ``-o OUT`` after every no-data-loss check (module docstring); raises InputError.

    ``inputs``: files the command reads (never replaced, never inside the replaced ``_dgb`` folder);
    ``inside_forbidden``: folders no output may go into (the run)."""
    paths = output_paths(out, sheet, dgb, glb)
    out = paths["grasps"]
    ins = [Path(p) for p in inputs if p is not None]
    for what, path in paths.items():
        flag = f"--glb {path}" if what == "glb" else f"-o {out}" + ("" if what == "grasps" else f": the {what} output {path}")
        for parent in path.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise InputError(f"{flag}: {parent} is a file, not a folder")
                if not os.access(parent, os.W_OK | os.X_OK):
                    raise InputError(f"{flag}: the folder {parent} is not writable")
                break
        for src in ins:
            if _same(path, src):
                raise InputError(f"{flag}: is the input {src}; it would be overwritten (choose another -o)")
            if what in FOLDERS and path.resolve() in src.resolve().parents:
                raise InputError(f"{flag}: holds the input {src}; the folder is replaced on every run (choose another -o)")
        for run_dir in inside_forbidden:
            if Path(run_dir).resolve() in path.resolve().parents:
                raise InputError(f"{flag}: is inside the run {run_dir}; write outputs outside the run folder")
        if path.exists() or path.is_symlink():
            if what not in FOLDERS and path.is_dir():
                raise InputError(f"{flag}: is a directory; expected a file name")
            if what in FOLDERS and not path.is_dir():
                undo = "choose another --glb" if what == "glb" else "choose another -o, or pass --no-dgb"
                raise InputError(f"{flag}: exists and is a file; {FOLDERS[what]} is a folder ({undo})")
            if not written_by_grasp(what, path):
                kind = "folder" if what in FOLDERS else "file"
                mark = f" (no {DGB_MARKER} marker)" if what in FOLDERS else ""
                raise InputError(f"{flag}: an existing {kind} not written by ragrasp grasp{mark}; it would be "
                                 "replaced (choose another -o, or move it away)")  # fmt: skip
    if "glb" in paths:  # the folder is replaced whole: no other output may live in it
        folder = paths["glb"].resolve()
        for what, path in paths.items():
            if what != "glb" and (path.resolve() == folder or folder in path.resolve().parents):
                raise InputError(f"--glb {paths['glb']}: would hold the {what} output {path}; the folder is replaced "
                                 "on every run (choose a folder of its own)")  # fmt: skip
    return paths


def _columns(res: GraspResult) -> dict[str, np.ndarray]:
    from ragrasp.dataset.schema import type_name

    n = len(res)
    cols = {"record_id": np.asarray(res.record_ids), "object_id": np.full(n, res.asset.object_id),
            "scale": np.full(n, res.asset.scale), "rank": np.arange(n), "type_id": res.type_id.astype(np.int64),
            "type_name": np.asarray([type_name(int(t)) for t in res.type_id]), "log_prob": res.log_prob,
            "pregrasp": res.pregrasp, "grasp": res.grasp, "squeeze": res.squeeze}  # fmt: skip
    if res.verdicts is not None:
        cols["success"] = np.asarray(res.verdicts.column("success").to_pylist(), bool)
        cols["fail_stage"] = np.asarray(res.verdicts.column("fail_stage").to_pylist(), str)
    return cols


def _meta(res: GraspResult) -> dict[str, str]:
    return {"ragrasp_grasp": json.dumps({
        "input": str(res.obj.path), "input_kind": res.obj.kind, "run": str(res.run.run_dir),
        "checkpoint": str(res.run.checkpoint), "type_source": res.type_source,
        "plan": {str(k): v for k, v in res.plan.items()}, "frame_offset": np.asarray(res.obj.offset).tolist(),
        "frame_rotation": np.asarray(res.obj.rotation).tolist(), "units": res.obj.units,
        "table_z_object_frame": res.table_z_obj, "n_candidates": res.n_candidates,
        "from_retrieval": {str(k): v for k, v in res.from_retrieval.items()}, "writer": "ragrasp grasp",
        "stage3": _settings(res), "input_bodies": res.obj.n_bodies, "input_watertight": res.obj.watertight,
    })}  # fmt: skip


def _settings(res: GraspResult) -> dict:
    r = res.request
    if r is None:
        return {}
    return {"n_retr": r.n_retr, "fill": r.fill, "jitter": r.jitter, "candidates_per_grasp": r.candidates_per_grasp,
            "source": r.settings_source, "seed": r.seed, "tau": r.tau}  # fmt: skip


def _write_grasps(res: GraspResult, path: Path) -> None:
    import pyarrow as pa

    from ragrasp.atomic import atomic_path, write_parquet
    from ragrasp.hand.constants import POSE_DIM

    cols = _columns(res)
    if path.suffix == ".parquet":
        table = pa.table({k: v for k, v in cols.items() if k not in ("pregrasp", "grasp", "squeeze")})
        for key in ("pregrasp", "grasp", "squeeze"):
            flat = pa.array(np.asarray(cols[key], dtype=np.float64).ravel(), type=pa.float64())
            table = table.append_column(key, pa.FixedSizeListArray.from_arrays(flat, POSE_DIM))
        write_parquet(table.replace_schema_metadata(_meta(res)), path)
    else:
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, meta=np.asarray(_meta(res)["ragrasp_grasp"]), **cols)


def _write_dgb(res: GraspResult, folder: Path) -> None:
    """DexGraspBench per-grasp files via the project's exporter (shard built in memory)."""
    from ragrasp.atomic import publish_dir
    from ragrasp.dataset.exporters import export_shard_dgb
    from ragrasp.models.sampling import samples_shard

    groups = [(int(t), {"pregrasp": res.pregrasp[i : i + 1], "grasp": res.grasp[i : i + 1],
                        "squeeze": res.squeeze[i : i + 1], "log_prob": res.log_prob[i : i + 1]})
              for i, t in enumerate(res.type_id)]  # fmt: skip
    shard = samples_shard(res.asset.scene_id, groups, "grasp", {"mode": "gai"})

    def build(tmp: Path) -> None:
        tmp.mkdir()
        export_shard_dgb(shard, tmp, obj_path=str(res.obj.path))
        (tmp / DGB_MARKER).write_text(f"written by ragrasp grasp for {res.obj.path}; the whole folder is replaced "
                                      "by the next run with this -o\n")  # fmt: skip

    publish_dir(folder, build, overwrite=True, is_complete=lambda: False)


def glb_name(rank: int) -> str:
    """The file of the grasp of ``rank`` in the ``--glb`` folder (ranks sort by name)."""
    return f"grasp_{rank:03d}.glb"


def _write_glb(res: GraspResult, folder: Path) -> None:
    """One glTF binary per grasp (hand at the squeeze pose + the object, object frame), the folder
    replaced whole and marked as ours like the DexGraspBench folder."""
    from ragrasp.atomic import publish_dir
    from ragrasp.dataset.schema import type_name
    from ragrasp.sim.grasp_mesh import GraspMeshes, write_glb

    meshes = GraspMeshes(res.asset)
    verdicts = list(zip(res.verdicts.column("success").to_pylist(), res.verdicts.column("fail_stage").to_pylist())) \
        if res.verdicts is not None else None  # fmt: skip

    def build(tmp: Path) -> None:
        tmp.mkdir()
        for i in range(len(res)):
            t = int(res.type_id[i])
            meta = {"writer": "ragrasp grasp", "input": str(res.obj.path), "run": str(res.run.run_dir),
                    "record_id": res.record_ids[i], "rank": i, "type_id": t, "type_name": type_name(t),
                    "log_prob": float(res.log_prob[i]), "pose": "squeeze", "units": "m",
                    "frame": "object frame (AABB centre, +z up); the node 'grasp' turns +z to glTF's +y"}  # fmt: skip
            if verdicts is not None:
                meta.update(success=bool(verdicts[i][0]), fail_stage=verdicts[i][1] or "")
            write_glb(meshes.parts(res.squeeze[i]), tmp / glb_name(i), meta)
        (tmp / DGB_MARKER).write_text(f"written by ragrasp grasp for {res.obj.path}; the whole folder is replaced "
                                      "by the next run with this --glb\n")  # fmt: skip

    publish_dir(folder, build, overwrite=True, is_complete=lambda: False)


def contact_sheet(res: GraspResult, path: Path) -> Path:
    """A grid of the top `SHEET_N` squeeze poses on the object (one scene, one renderer), each labelled
    with rank, type, log-likelihood and (with --verify) the verdict."""
    from ragrasp.sim.render import grasp_renderer

    with grasp_renderer(res.asset, (SHEET_SIZE, SHEET_SIZE)) as render:
        return draw_sheet(render, res.squeeze, sheet_labels(res), sheet_meta(res), path)


#: The contact sheet: at most this many grasps, pictures of this many pixels square, this many per row.
SHEET_N, SHEET_SIZE, SHEET_COLS = 10, 220, 5


def sheet_labels(res: GraspResult) -> list[str]:
    """One label per pictured grasp: rank, type, log-likelihood and (with --verify) the verdict."""
    from ragrasp.dataset.schema import type_name

    verdict = res.verdicts.column("success").to_pylist() if res.verdicts is not None else None
    labels = []
    for i in range(min(SHEET_N, len(res))):
        label = f"#{i} {type_name(int(res.type_id[i]))[:14]} lp {res.log_prob[i]:.1f}"
        if verdict is not None:
            label += " ok" if verdict[i] else " FAIL"
        labels.append(label)
    return labels


def sheet_meta(res: GraspResult) -> str:
    """The PNG text chunk that marks the sheet as this command's output (see `check_outputs`)."""
    return json.dumps({"input": str(res.obj.path), "run": str(res.run.run_dir)})


def draw_sheet(render, squeeze: np.ndarray, labels: list[str], meta: str, path: Path) -> Path:
    """Lay out ``render(pose, azimuth, elevation)`` pictures of ``squeeze[:len(labels)]`` and write the PNG
    atomically. Separate from the renderer so `ragrasp grasp`'s companion process, which holds a warm
    one, draws exactly the sheet this process would."""
    from PIL import Image, ImageDraw
    from PIL.PngImagePlugin import PngInfo

    from ragrasp.atomic import atomic_path

    n, size, cols = len(labels), SHEET_SIZE, SHEET_COLS
    rows = max(1, -(-n // cols))
    sheet = Image.new("RGB", (cols * size, rows * (size + 18)), "white")
    draw = ImageDraw.Draw(sheet)
    for i, label in enumerate(labels):
        x, y = (i % cols) * size, (i // cols) * (size + 18)
        sheet.paste(Image.fromarray(render(squeeze[i], 45.0, -30.0)), (x, y + 18))
        draw.text((x + 3, y + 3), label, fill="black")
    info = PngInfo()
    info.add_text(META_KEY, meta)
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="PNG", pnginfo=info)
    return path


def summary_text(res: GraspResult, paths: dict[str, Path] | None = None) -> str:
    """One screen: input, run, types chosen and why, the top grasps with likelihood (and verdict)."""
    from ragrasp.dataset.schema import type_name

    o = res.obj
    lines = [f"ragrasp grasp: {o.path} ({o.kind}, half-diagonal {o.half_diagonal * 100:.1f} cm, "
             f"origin at {np.round(o.offset, 4).tolist()} m in the input frame)",
             f"models: {res.run.describe()}",
             f"types: {res.type_source} -> " + ", ".join(f"{t} {type_name(t)} x{k}" for t, k in sorted(res.plan.items())),
             f"candidates: {res.n_candidates} ranked, " + ", ".join(f"type {t}: {k} from D^succ"
                                                                     for t, k in sorted(res.from_retrieval.items()))]  # fmt: skip
    r = res.request
    if r is not None:
        lines.append(f"sampling: {r.n_retr} retrieved latents per type, fill {r.fill}"
                     + (f" (sigma {r.jitter:g})" if r.fill == "jitter" else "")
                     + f", {r.candidates_per_grasp} candidates per grasp, seed {r.seed}; settings from {r.settings_source}")
    if o.kind == "mesh" and (o.n_bodies > 1 or not o.watertight):
        lines.append(f"mesh: {o.n_bodies} bod{'y' if o.n_bodies == 1 else 'ies'}, "
                     f"{'closed' if o.watertight else 'open surface'}; view rendered from it as it is")
    if res.table_z_obj is not None:
        lines.append(f"tabletop at z = {res.table_z_obj:+.4f} m (object frame): {res.n_table_dropped} candidates dropped")
    lines += [f"note: {n}" for n in res.notes]
    verdict = None
    if res.verdicts is not None:
        verdict = list(zip(res.verdicts.column("success").to_pylist(), res.verdicts.column("fail_stage").to_pylist()))
        ok = sum(v for v, _ in verdict)
        lines.append(f"verify (MuJoCo six-force test): {ok}/{len(verdict)} succeed")
    lines.append(f"{'rank':>4}  {'type':<24} {'log-lik':>8}  wrist xyz [m]" + ("            verdict" if verdict else ""))
    for i in range(min(len(res), 12)):
        t = int(res.type_id[i])
        row = f"{i:>4}  {f'{t} {type_name(t)}':<24} {res.log_prob[i]:>8.2f}  {np.round(res.squeeze[i, :3], 3).tolist()}"
        if verdict:
            row += "  " + ("success" if verdict[i][0] else f"fail ({verdict[i][1]})")
        lines.append(row)
    if len(res) > 12:
        lines.append(f"... {len(res) - 12} more")
    if paths:
        lines.append("wrote: " + ", ".join(str(p) for p in paths.values()))
    lines.append("timings [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items()))
    return "\n".join(lines)


def write_outputs(res: GraspResult, out: str | os.PathLike, sheet: bool = True, dgb: bool = True,
                  inputs: Iterable[str | os.PathLike] = (), inside_forbidden: Iterable[str | os.PathLike] = (),
                  draw_contact_sheet=contact_sheet, glb: str | os.PathLike | None = None) -> dict[str, Path]:  # fmt: skip
    """Write everything for ``-o OUT``; returns {what: path}. The output checks run again first (the
    files may have changed since the command started); the object file is always one of the inputs.
    ``draw_contact_sheet(res, path)`` writes the sheet (`ragrasp grasp` passes its companion's)."""
    from ragrasp.atomic import write_text

    paths = check_outputs(out, [res.obj.path, *inputs], sheet=sheet, dgb=dgb, inside_forbidden=inside_forbidden, glb=glb)
    paths["grasps"].parent.mkdir(parents=True, exist_ok=True)
    _write_grasps(res, paths["grasps"])
    if "dgb" in paths:
        _write_dgb(res, paths["dgb"])
    if "glb" in paths:
        _write_glb(res, paths["glb"])
    if "sheet" in paths:
        draw_contact_sheet(res, paths["sheet"])
    write_text(summary_text(res, paths) + "\n", paths["summary"])
    return paths
