"""PNG images of a grasp (hand + object) through MuJoCo offscreen rendering.

MUJOCO_GL defaults to EGL (Mesa llvmpipe works headless); it must be set before the first GL
context exists, hence at import. Used by `ragrasp render` for debugging and by report figures.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Callable, Iterator  # noqa: E402
from contextlib import contextmanager  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from ragrasp.objects.asset import ObjectAsset  # noqa: E402
from ragrasp.sim.protocol import EvalProtocol  # noqa: E402
from ragrasp.sim.scene import GraspScene, build_scene_spec  # noqa: E402

#: (azimuth, elevation) in degrees of the default viewpoints.
DEFAULT_VIEWS: tuple[tuple[float, float], ...] = ((0.0, -20.0), (90.0, -20.0), (180.0, -20.0), (45.0, -60.0))


def drop_unused_textures(spec: mujoco.MjSpec) -> None:
    """Delete the textures no picture can show: neither the skybox nor one a geom's material uses.

    Why: the Shadow Hand asset file brings a floor checker and a cube texture that no geom of our scene
    references, and on Mesa's llvmpipe every texture costs ~0.15 s when a render context uploads it
    (mipmaps on the CPU): half of a contact sheet's time in `ragrasp grasp`. The images are unchanged
    (`tests/test_render.py` compares them pixel for pixel)."""
    used_materials = {g.material for g in spec.geoms if g.material}
    shown = {t for m in spec.materials if m.name in used_materials for t in m.textures if t}
    for tex in list(spec.textures):
        if tex.type == mujoco.mjtTexture.mjTEXTURE_SKYBOX or (tex.name and tex.name in shown):
            continue
        for mat in spec.materials:
            mat.textures = ["" if t == tex.name else t for t in mat.textures]
        spec.delete(tex)


@contextmanager
def grasp_renderer(asset: ObjectAsset, size: tuple[int, int], distance: float = 0.32
                   ) -> Iterator[Callable[[np.ndarray, float, float], np.ndarray]]:  # fmt: skip
    """One scene and one offscreen renderer for many pictures of the hand around ``asset``: yields
    ``render(pose, azimuth, elevation) -> (H, W, 3) uint8``, the camera looking at the palm's midpoint
    from ``distance`` (visual meshes and the object; the collision group is hidden)."""
    spec = build_scene_spec(asset, EvalProtocol(), massless_view=True)
    drop_unused_textures(spec)
    scene = GraspScene.from_spec(asset, EvalProtocol(), spec)
    m, d = scene.model, scene.data
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, size[0])
    m.vis.global_.offheight = max(m.vis.global_.offheight, size[1])
    palm = m.body("robot0:palm").id
    option = mujoco.MjvOption()
    option.geomgroup[:] = [1, 1, 1, 0, 0, 0]  # visual meshes and the object; hide collision group 4
    with mujoco.Renderer(m, height=size[1], width=size[0]) as renderer:

        def render(pose: np.ndarray, azimuth: float, elevation: float) -> np.ndarray:
            scene.set_pose(np.asarray(pose, dtype=float))
            cam = mujoco.MjvCamera()
            cam.lookat[:] = 0.5 * d.xpos[palm]
            cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
            renderer.update_scene(d, camera=cam, scene_option=option)
            return renderer.render().copy()

        yield render


def render_grasp(
    asset: ObjectAsset,
    pose: np.ndarray,
    *,
    views: tuple[tuple[float, float], ...] = DEFAULT_VIEWS,
    size: tuple[int, int] = (320, 320),
    distance: float = 0.32,
) -> np.ndarray:
    """(len(views), H, W, 3) uint8 images of the hand at `pose` around the object at the origin."""
    with grasp_renderer(asset, size, distance) as render:
        return np.stack([render(pose, azimuth, elevation) for azimuth, elevation in views])


def save_grasp_png(asset: ObjectAsset, pose: np.ndarray, path: str | Path, **kwargs) -> Path:
    """Render the default views side by side into one PNG (written atomically)."""
    from ragrasp.atomic import atomic_path

    images = render_grasp(asset, pose, **kwargs)
    strip = np.concatenate(list(images), axis=1)
    path = Path(path)
    with atomic_path(path) as tmp:
        Image.fromarray(strip).save(tmp, format="PNG")
    return path
