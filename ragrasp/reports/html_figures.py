"""Pictures for the HTML run report: object thumbnails and the per-type grasp gallery.

The gallery renders many grasps per scene through `ragrasp.sim.render.grasp_renderer`: each scene
compiled once, one offscreen renderer for all of that scene's grasps (a fresh `render_grasp` per
picture would rebuild the scene every time); thumbnails are matplotlib drawings of the normalised
meshes (no GL needed). Every picture is written atomically.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ragrasp.atomic import atomic_path
from ragrasp.objects.asset import ObjectAsset
from ragrasp.plotting import pyplot, save_png

__all__ = ["GalleryItem", "object_thumbnail", "render_gallery"]


def object_thumbnail(asset: ObjectAsset, path: Path, size_px: int = 160) -> Path:
    """A shaded drawing of the object's surface mesh (fixed 3/4 view, equal axes)."""
    with pyplot() as plt:
        from mpl_toolkits.mplot3d.art3d import Poly3DCollection

        mesh = asset.surface_mesh
        tris = mesh.vertices[mesh.faces]
        light = np.array([0.4, -0.5, 0.77])
        shade = 0.35 + 0.65 * np.clip(mesh.face_normals @ (light / np.linalg.norm(light)), 0, 1)
        fig = plt.figure(figsize=(size_px / 80, size_px / 80), dpi=80)
        ax = fig.add_subplot(projection="3d")
        ax.add_collection3d(Poly3DCollection(tris, facecolors=np.c_[0.55 * shade, 0.35 * shade, 0.2 * shade], linewidths=0))
        r = float(np.abs(mesh.vertices).max())
        ax.set_xlim(-r, r), ax.set_ylim(-r, r), ax.set_zlim(-r, r)
        ax.set_box_aspect((1, 1, 1))
        ax.view_init(elev=25, azim=-60)
        ax.set_axis_off()
        fig.subplots_adjust(0, 0, 1, 1)
        save_png(plt, fig, path)
    return path


@dataclass(frozen=True)
class GalleryItem:
    """One grasp to picture: scene, pose (29), type, verdict, fail stage ('force:-x' etc.), source."""

    scene_id: str
    object_id: str
    scale: float
    pose: np.ndarray
    type_id: int
    success: bool
    fail_stage: str
    source: str
    file: str


def render_gallery(items: Iterable[GalleryItem], lookup: Callable[[str, float], ObjectAsset], out_dir: Path,
                   size: int = 200) -> list[GalleryItem]:  # fmt: skip
    """Render every item to ``out_dir / item.file`` (one compiled scene + renderer per scene id)."""
    from PIL import Image

    from ragrasp.sim.render import grasp_renderer

    by_scene: dict[str, list[GalleryItem]] = {}
    for it in items:
        by_scene.setdefault(it.scene_id, []).append(it)
    done = []
    for sid, group in by_scene.items():
        with grasp_renderer(lookup(group[0].object_id, group[0].scale), (size, size)) as render:
            for it in group:
                image = render(it.pose, 45.0, -30.0)
                with atomic_path(out_dir / it.file) as tmp:
                    Image.fromarray(image).save(tmp, format="PNG")
                done.append(it)
    return done
