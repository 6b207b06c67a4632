"""`ragrasp serve`'s 3D viewer: ``GET /view`` is a page where a person picks a mesh, the page posts it
to ``/grasp?format=view`` and shows the grasps in 3D (one panel per grasp type, side by side, one grasp
at a time with its rank, type, likelihood and, with verify, the verdict); ``GET /viewer/<file>`` serves
the viewer's JavaScript from the project's pinned three.js install (`ragrasp.viewer.assets`), so the
page needs nothing but the server.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ragrasp.inference.pipeline import GraspResult

__all__ = ["view_payload", "viewer_asset", "viewer_page"]

_PAGE = """<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>ragrasp serve: 3D grasps</title>
<link rel="icon" href="data:,">
<style>body{{font-family:system-ui,sans-serif;margin:1.5em;color:#222}}form>*{{margin-right:.8em}}
#status{{margin:.6em 0}}.error{{color:#a11}}
{style}</style>{scripts}</head><body>
<h1>ragrasp serve: grasps in 3D</h1>
<p>Run <code>{run}</code>. Choose a mesh (OBJ / STL / PLY / GLB / OFF) or a partial cloud; the server computes the
grasps as <code>ragrasp grasp</code> does and shows them here (drag to turn, scroll to zoom, ◀ ▶ for the next grasp).</p>
<form id="ask"><input type="file" id="file" required>
<label>k <input id="k" type="number" min="1" max="1000" value="6" style="width:4em"></label>
<label>units <select id="units"><option>m</option><option>cm</option><option>mm</option></select></label>
<label>types <input id="types" placeholder="DAS, or 1,6 or all" style="width:8em"></label>
<label><input type="checkbox" id="verify"> verify (MuJoCo six-force test)</label>
<button type="submit">grasp</button></form>
<div id="status"></div><div id="grasp-viewer"></div>
<script>
const root = document.getElementById("grasp-viewer"), status = document.getElementById("status");
function say(text, bad) {{ status.textContent = text; status.className = bad ? "error" : ""; }}
// Post the file to /grasp?format=view and show the answer; true when grasps are shown. A bad file is the
// user's, not the page's: its one-line error is shown in the page (no console error).
window.ragraspUpload = async function (file, options) {{
  const q = new URLSearchParams(Object.assign({{name: file.name, format: "view"}}, options || {{}}));
  say("computing grasps for " + file.name + " ...");
  window.ragraspViewerReady = false;
  const reply = await fetch("/grasp?" + q.toString(), {{method: "POST", body: file}});
  const data = await reply.json();
  if (!reply.ok) {{ say(data.error, true); return false; }}
  root.replaceChildren();
  RagraspViewer.panels.length = 0;
  ragraspViewerMount(root, data.view);
  say(data.n_grasps + " grasps for " + data.input + " in " + data.seconds + " s (" + data.type_source + ")");
  return true;
}};
document.getElementById("ask").onsubmit = (ev) => {{
  ev.preventDefault();
  const opt = {{k: document.getElementById("k").value, units: document.getElementById("units").value}};
  const types = document.getElementById("types").value.trim();
  if (types) opt.types = types;
  if (document.getElementById("verify").checked) opt.verify = "true";
  window.ragraspUpload(document.getElementById("file").files[0], opt);
}};
</script></body></html>
"""


def viewer_page(run_name: str) -> bytes:
    """The ``/view`` page (the viewer's scripts from ``/viewer/``)."""
    from ragrasp.viewer.assets import STYLE, script_tags

    return _PAGE.format(style=STYLE, scripts=script_tags("/viewer/"), run=html.escape(run_name)).encode()


def viewer_asset(name: str) -> tuple[str, bytes] | None:
    """(content type, bytes) of ``/viewer/<name>``; None for a name that is not one of the viewer's files."""
    from ragrasp.viewer.assets import asset_files

    src: Path | None = asset_files().get(name)
    if src is None:
        return None
    ctype = "text/javascript" if name.endswith(".js") else "text/plain; charset=utf-8"
    return ctype, src.read_bytes()


def view_payload(res: GraspResult) -> dict:
    """The viewer's data for one answered object: a panel per grasp type (by type id, grasps in rank
    order), hand at the squeeze pose on the object (object frame)."""
    from ragrasp.dataset.schema import type_name
    from ragrasp.viewer.assets import ViewScene, payload
    from ragrasp.sim.grasp_mesh import GraspMeshes

    meshes = GraspMeshes(res.asset)
    verdicts = None
    if res.verdicts is not None:
        verdicts = list(zip(res.verdicts.column("success").to_pylist(), res.verdicts.column("fail_stage").to_pylist()))
    panels: dict[int, list[ViewScene]] = {}
    for i in range(len(res)):
        t = int(res.type_id[i])
        info = {"rank": str(i), "type": f"{t} {type_name(t)}", "log-likelihood": f"{res.log_prob[i]:.2f}",
                "wrist xyz m": str(np.round(res.squeeze[i, :3], 3).tolist())}  # fmt: skip
        if verdicts is not None:
            ok, stage = verdicts[i]
            info["verdict"] = "success" if ok else f"fails: {stage}"
        panels.setdefault(t, []).append(ViewScene(res.record_ids[i], info, meshes.parts(res.squeeze[i])))
    title = f"{res.obj.path.name}: {len(res)} grasps ({res.type_source})"
    return payload([(title, [(f"type {t} {type_name(t)}", scenes) for t, scenes in sorted(panels.items())])])
