"""Pictures of grasps (`ragrasp.sim.render`): dropping the textures no picture shows changes no pixel.

Why: `grasp_renderer` deletes the Shadow Hand asset's unused textures before compiling (each costs
~0.15 s of llvmpipe upload per render context, half of `ragrasp grasp`'s contact sheet); that is only
a speed-up if every image stays exactly what the full scene renders.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ragrasp.hand.limits import joint_limits  # noqa: E402
from ragrasp.sim.protocol import EvalProtocol  # noqa: E402
from ragrasp.sim.render import DEFAULT_VIEWS, drop_unused_textures, render_grasp  # noqa: E402
from ragrasp.sim.scene import GraspScene, build_scene_spec  # noqa: E402
from tests.shapes import box_asset  # noqa: E402


def _pose() -> np.ndarray:
    lo, hi = joint_limits()
    return np.concatenate([[0.0, -0.09, 0.02], [0.7071, 0.7071, 0.0, 0.0], 0.3 * lo + 0.7 * hi])


def _full_scene_images(asset, pose, size=(96, 96)) -> np.ndarray:
    """The pictures as the unmodified scene (every texture uploaded) renders them."""
    scene = GraspScene.build(asset, EvalProtocol())
    scene.set_pose(pose)
    m, d = scene.model, scene.data
    option = mujoco.MjvOption()
    option.geomgroup[:] = [1, 1, 1, 0, 0, 0]
    out = []
    with mujoco.Renderer(m, height=size[1], width=size[0]) as renderer:
        for azimuth, elevation in DEFAULT_VIEWS:
            cam = mujoco.MjvCamera()
            cam.lookat[:] = 0.5 * d.xpos[m.body("robot0:palm").id]
            cam.distance, cam.azimuth, cam.elevation = 0.32, azimuth, elevation
            renderer.update_scene(d, camera=cam, scene_option=option)
            out.append(renderer.render().copy())
    return np.stack(out)


def test_unused_textures_are_dropped_and_the_skybox_kept():
    spec = build_scene_spec(box_asset(), EvalProtocol())
    before = {t.name: t.type for t in spec.textures}
    drop_unused_textures(spec)
    after = {t.name: t.type for t in spec.textures}
    assert len(after) < len(before)
    assert mujoco.mjtTexture.mjTEXTURE_SKYBOX in after.values()
    used = {g.material for g in spec.geoms if g.material}
    shown = {t for m in spec.materials if m.name in used for t in m.textures if t}
    assert set(after) - {""} <= shown
    spec.compile()  # no material points at a deleted texture


def test_pictures_are_pixel_identical_without_the_unused_textures():
    asset, pose = box_asset(), _pose()
    fast = render_grasp(asset, pose, size=(96, 96))
    full = _full_scene_images(asset, pose)
    assert fast.shape == full.shape == (len(DEFAULT_VIEWS), 96, 96, 3)
    assert fast.std() > 1.0  # a picture, not a blank frame
    np.testing.assert_array_equal(fast, full)
