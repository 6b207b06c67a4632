"""What `ragrasp grasp -o OUT` writes: the grasps (Parquet or NPZ, + the DexGraspBench layout), a PNG
contact sheet of the top grasps, and a one-screen text summary. All written atomically, and only
after every grasp was computed, so a failure leaves nothing half-written.

Poses are ragrasp's 29-number layout in the *object frame* (origin = the object's AABB centre,
metres, +z up), like every other grasp file of the project (`ragrasp render` / `evaluate` read them);
the file's metadata holds ``frame_offset`` / ``frame_rotation`` / ``units`` to map them back to the
input file's frame: p_input = rotationᵀ (p_obj + offset) / units.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa

from ragrasp.atomic import atomic_path, write_parquet, write_text
from ragrasp.dataset.schema import type_name
from ragrasp.hand.constants import POSE_DIM
from ragrasp.inference.inputs import InputError
from ragrasp.inference.pipeline import GraspResult

__all__ = ["contact_sheet", "output_paths", "summary_text", "write_outputs"]


def output_paths(out: str | os.PathLike) -> dict[str, Path]:
    """grasps file (OUT, .parquet or .npz), ``<stem>_sheet.png``, ``<stem>_summary.txt``, ``<stem>_dgb/``."""
    out = Path(out)
    if out.suffix not in (".parquet", ".npz"):
        raise InputError(f"-o {out}: expected a .parquet or .npz file name")
    stem = out.with_suffix("")
    return {"grasps": out, "sheet": Path(f"{stem}_sheet.png"), "summary": Path(f"{stem}_summary.txt"),
            "dgb": Path(f"{stem}_dgb")}  # fmt: skip


def _columns(res: GraspResult) -> dict[str, np.ndarray]:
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
        "from_retrieval": {str(k): v for k, v in res.from_retrieval.items()},
    })}  # fmt: skip


def _write_grasps(res: GraspResult, path: Path) -> None:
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
    from ragrasp.dataset.exporters import export_shard_dgb
    from ragrasp.models.sampling import samples_shard

    groups = [(int(t), {"pregrasp": res.pregrasp[i : i + 1], "grasp": res.grasp[i : i + 1],
                        "squeeze": res.squeeze[i : i + 1], "log_prob": res.log_prob[i : i + 1]})
              for i, t in enumerate(res.type_id)]  # fmt: skip
    shard = samples_shard(res.asset.scene_id, groups, "grasp", {"mode": "gai"})
    tmp = folder.with_name(folder.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    export_shard_dgb(shard, tmp, obj_path=str(res.obj.path))
    shutil.rmtree(folder, ignore_errors=True)
    tmp.rename(folder)


def contact_sheet(res: GraspResult, path: Path, n: int = 10, size: int = 220, cols: int = 5) -> Path:
    """A grid of the top-``n`` squeeze poses on the object (one scene, one renderer), each labelled
    with rank, type, log-likelihood and (with --verify) the verdict."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    from PIL import Image, ImageDraw

    from ragrasp.sim.protocol import EvalProtocol
    from ragrasp.sim.scene import GraspScene

    n = min(n, len(res))
    scene = GraspScene.build(res.asset, EvalProtocol())
    m, d = scene.model, scene.data
    m.vis.global_.offwidth, m.vis.global_.offheight = max(m.vis.global_.offwidth, size), max(m.vis.global_.offheight, size)
    rows = max(1, -(-n // cols))
    sheet = Image.new("RGB", (cols * size, rows * (size + 18)), "white")
    draw = ImageDraw.Draw(sheet)
    verdict = res.verdicts.column("success").to_pylist() if res.verdicts is not None else None
    with mujoco.Renderer(m, height=size, width=size) as renderer:
        option = mujoco.MjvOption()
        option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
        for i in range(n):
            scene.set_pose(res.squeeze[i])
            cam = mujoco.MjvCamera()
            cam.lookat[:] = 0.5 * d.xpos[m.body("robot0:palm").id]
            cam.distance, cam.azimuth, cam.elevation = 0.32, 45.0, -30.0
            renderer.update_scene(d, camera=cam, scene_option=option)
            x, y = (i % cols) * size, (i // cols) * (size + 18)
            sheet.paste(Image.fromarray(renderer.render()), (x, y + 18))
            label = f"#{i} {type_name(int(res.type_id[i]))[:14]} lp {res.log_prob[i]:.1f}"
            if verdict is not None:
                label += " ok" if verdict[i] else " FAIL"
            draw.text((x + 3, y + 3), label, fill="black")
    with atomic_path(path) as tmp:
        sheet.save(tmp, format="PNG")
    return path


def summary_text(res: GraspResult, paths: dict[str, Path] | None = None) -> str:
    """One screen: input, run, types chosen and why, the top grasps with likelihood (and verdict)."""
    o = res.obj
    lines = [f"ragrasp grasp: {o.path} ({o.kind}, half-diagonal {o.half_diagonal * 100:.1f} cm, "
             f"origin at {np.round(o.offset, 4).tolist()} m in the input frame)",
             f"run: {res.run.run_dir} (model {res.run.checkpoint.name}, D^succ {res.run.dsucc_root.name})",
             f"types: {res.type_source} -> " + ", ".join(f"{t} {type_name(t)} x{k}" for t, k in sorted(res.plan.items())),
             f"candidates: {res.n_candidates} ranked, " + ", ".join(f"type {t}: {k} from D^succ"
                                                                     for t, k in sorted(res.from_retrieval.items()))]  # fmt: skip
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


def write_outputs(res: GraspResult, out: str | os.PathLike, sheet: bool = True, dgb: bool = True) -> dict[str, Path]:
    """Write everything for ``-o OUT``; returns {what: path}."""
    paths = output_paths(out)
    if not sheet:
        paths.pop("sheet")
    if not dgb:
        paths.pop("dgb")
    paths["grasps"].parent.mkdir(parents=True, exist_ok=True)
    _write_grasps(res, paths["grasps"])
    if "dgb" in paths:
        _write_dgb(res, paths["dgb"])
    if "sheet" in paths:
        contact_sheet(res, paths["sheet"])
    write_text(summary_text(res, paths) + "\n", paths["summary"])
    return paths
