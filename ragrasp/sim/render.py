"""PNG images of a grasp (hand + object) through MuJoCo offscreen rendering.

MUJOCO_GL defaults to EGL (Mesa llvmpipe works headless); it must be set before the first GL
context exists, hence at import. Used by `ragrasp render` for debugging and by report figures.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from ragrasp.objects.asset import ObjectAsset  # noqa: E402
from ragrasp.sim.protocol import EvalProtocol  # noqa: E402
from ragrasp.sim.scene import GraspScene  # noqa: E402

#: (azimuth, elevation) in degrees of the default viewpoints.
DEFAULT_VIEWS: tuple[tuple[float, float], ...] = ((0.0, -20.0), (90.0, -20.0), (180.0, -20.0), (45.0, -60.0))


def render_grasp(
    asset: ObjectAsset,
    pose: np.ndarray,
    *,
    views: tuple[tuple[float, float], ...] = DEFAULT_VIEWS,
    size: tuple[int, int] = (320, 320),
    distance: float = 0.32,
) -> np.ndarray:
    """(len(views), H, W, 3) uint8 images of the hand at `pose` around the object at the origin."""
    scene = GraspScene.build(asset, EvalProtocol())
    scene.set_pose(np.asarray(pose, dtype=float))
    m, d = scene.model, scene.data
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, size[0])
    m.vis.global_.offheight = max(m.vis.global_.offheight, size[1])
    images = []
    with mujoco.Renderer(m, height=size[1], width=size[0]) as renderer:
        option = mujoco.MjvOption()
        option.geomgroup[:] = [1, 1, 1, 0, 0, 0]  # visual meshes and the object; hide collision group 4
        for azimuth, elevation in views:
            cam = mujoco.MjvCamera()
            cam.lookat[:] = 0.5 * (d.xpos[m.body("robot0:palm").id] + 0.0)
            cam.distance, cam.azimuth, cam.elevation = distance, azimuth, elevation
            renderer.update_scene(d, camera=cam, scene_option=option)
            images.append(renderer.render().copy())
    return np.stack(images)


def save_grasp_png(asset: ObjectAsset, pose: np.ndarray, path: str | Path, **kwargs) -> Path:
    """Render the default views side by side into one PNG (written atomically)."""
    from ragrasp.atomic import atomic_path

    images = render_grasp(asset, pose, **kwargs)
    strip = np.concatenate(list(images), axis=1)
    path = Path(path)
    with atomic_path(path) as tmp:
        Image.fromarray(strip).save(tmp, format="PNG")
    return path
