"""The browser's 3D grasp viewer: scene payloads and the files a page needs to show them.

A page (the HTML run report, `ragrasp serve`'s ``/view``) shows *groups* of side-by-side *panels*
(e.g. Base | GAI on one object), each panel one grasp at a time (hand + object, orbit / zoom) with its
type, verdict and metrics. The meshes come from `ragrasp.sim.grasp_mesh` (MuJoCo's visual geoms at the
pose's forward kinematics, the same as the ``.glb`` files and the PNG pictures) and are stored once
per geometry key, so many grasps of one hand cost a transform each.

Offline by construction: the JavaScript is three.js from npm (pinned in ``package.json``, installed by
``scripts/setup.sh`` with ``npm ci``) plus our ``app/viewer.js``, copied next to the page; the
scene data is a plain script (``scenes.js``) because a page opened from disk may not fetch files.
"""

from __future__ import annotations

import base64
import html
import json
import os
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ragrasp.errors import RagraspError

__all__ = ["THREE_VERSION", "ViewScene", "ViewerAssetsMissing", "asset_files", "copy_assets", "payload", "script_tags", "write_scenes_js"]

#: three.js release the viewer is written against; ``package.json`` pins the same.
THREE_VERSION = "0.147.0"
_THREE_FILES = {"three.min.js": "build/three.min.js", "OrbitControls.js": "examples/js/controls/OrbitControls.js",
                "three-LICENSE.txt": "LICENSE"}  # fmt: skip
APP_DIR = Path(__file__).with_name("app")
#: Page styles of the viewer's panels (class names used by ``viewer.js``).
STYLE = """.rv-row{display:flex;flex-wrap:wrap;gap:12px}.rv-panel{border:1px solid #ccc;padding:6px;font-size:12px}
.rv-title{font-weight:600;margin-bottom:4px}.rv-canvas{display:block;border:1px solid #eee;cursor:grab}
.rv-nav{margin:4px 0}.rv-info{margin:0;font-size:12px}.rv-info th{text-align:left;background:#f6f6f6}
.rv-info td{text-align:left}.rv-msg{color:#a11}"""


class ViewerAssetsMissing(RagraspError):
    """three.js is not installed where the viewer expects it (``scripts/setup.sh`` installs it)."""


def three_dir() -> Path:
    """``node_modules/three`` of the project, checked to be the pinned release."""
    from ragrasp import PROJECT_ROOT

    root = Path(os.environ.get("RAGRASP_NODE_MODULES", PROJECT_ROOT / "node_modules")) / "three"
    meta = root / "package.json"
    if not meta.is_file():
        raise ViewerAssetsMissing(f"{root}: three.js {THREE_VERSION} is not installed (the 3D viewer's JavaScript); "
                                  "run scripts/setup.sh (npm ci) in the project folder")  # fmt: skip
    version = json.loads(meta.read_text()).get("version")
    if version != THREE_VERSION:
        raise ViewerAssetsMissing(f"{meta}: three.js version {version}, expected {THREE_VERSION} (package.json's pin); "
                                  "run scripts/setup.sh (npm ci)")  # fmt: skip
    return root


def asset_files() -> dict[str, Path]:
    """{file name next to the page: its source}: three's classic build, OrbitControls, its licence, ``viewer.js``."""
    root = three_dir()
    files = {name: root / rel for name, rel in _THREE_FILES.items()}
    files["viewer.js"] = APP_DIR / "viewer.js"
    return files


def copy_assets(folder: str | os.PathLike) -> list[Path]:
    """Copy the viewer's JavaScript into ``folder`` (each file atomically); returns the written paths."""
    from ragrasp.atomic import atomic_path

    out = []
    for name, src in asset_files().items():
        dst = Path(folder) / name
        with atomic_path(dst) as tmp:
            shutil.copyfile(src, tmp)
        out.append(dst)
    return out


def script_tags(prefix: str) -> str:
    """The ``<script>`` tags that load the viewer from ``prefix`` (a relative folder or a URL path)."""
    return "".join(f'<script src="{html.escape(prefix)}{n}"></script>' for n in ("three.min.js", "OrbitControls.js", "viewer.js"))


@dataclass
class ViewScene:
    """One grasp to show: a caption title, the rows of its info table, the meshes at its pose."""

    title: str
    info: dict[str, str]
    parts: list = field(default_factory=list)  # ragrasp.sim.grasp_mesh.ScenePart


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def payload(groups: Iterable[tuple[str, Sequence[tuple[str, Sequence[ViewScene]]]]]) -> dict:
    """The viewer's data: ``groups`` = [(group title, [(panel title, [ViewScene, ...]), ...]), ...].

    Meshes are keyed by their part's ``key`` and stored once (float32 / uint32, little-endian base64);
    each scene lists its nodes with a column-major 4x4 matrix (object frame, metres, +z up)."""
    meshes: dict[str, dict] = {}
    out_groups = []
    for gtitle, panels in groups:
        out_panels = []
        for ptitle, scenes in panels:
            out_scenes = []
            for s in scenes:
                nodes = []
                for p in s.parts:
                    if p.key not in meshes:
                        meshes[p.key] = {"positions": _b64(np.asarray(p.vertices, "<f4")),
                                         "indices": _b64(np.asarray(p.faces, "<u4")), "color": list(p.rgba)}  # fmt: skip
                    nodes.append({"name": p.name, "group": p.group, "mesh": p.key,
                                  "matrix": [round(float(x), 7) for x in np.asarray(p.transform).T.ravel()]})  # fmt: skip
                out_scenes.append({"title": s.title, "info": {k: str(v) for k, v in s.info.items()}, "nodes": nodes})
            if out_scenes:
                out_panels.append({"title": ptitle, "scenes": out_scenes})
        if out_panels:
            out_groups.append({"title": gtitle, "panels": out_panels})
    return {"meshes": meshes, "groups": out_groups}


def write_scenes_js(data: dict, path: str | os.PathLike) -> Path:
    """``data`` as a script that sets ``window.RAGRASP_SCENES`` (a page opened from disk can load a
    script, not fetch a JSON file), written atomically."""
    from ragrasp.atomic import write_text

    path = Path(path)
    write_text("window.RAGRASP_SCENES = " + json.dumps(data, separators=(",", ":")) + ";\n", path)
    return path
