"""Depth backends: which surface point does each pixel ray of a `Camera` hit first?

All backends share one contract: `backend.cast(camera) -> (pixel_index (K,) int64, points (K,3)
float64)` for the K pixels (raster order, ascending) whose ray hits the object, points in the world
(= object) frame. `partial_cloud.render_partial_views` turns that into exactly `n_points` points.

- ``"egl"`` — MuJoCo offscreen depth rendering through EGL (fast path: ~1–2 ms per view on
  llvmpipe, plus ~15–25 ms per object to build its render context). The model is the object
  alone, built with `add_object_body(free=False)`, so the geometry is the simulator's (primitives
  are tessellated by MuJoCo's renderer; we raise the tessellation to `_NUM_SLICES`, chord error
  ~0.1 % of the radius). Instead of `mujoco.Renderer` we drive the same public calls it uses
  (`GLContext`, `MjrContext`, `mjv_updateScene`, `mjr_render`, `mjr_readPixels`) ourselves, because (1) we need a different viewport per view (the virtual crop) without a new
  context each time, (2) we overwrite *both* `scene.camera[0]` and `scene.camera[1]` with the exact
  pinhole (mono mode renders the average of the two stereo eye cameras, each offset by ipd/2), and
  (3) importing `mujoco.egl` directly works even when `mujoco` was imported before MUJOCO_GL was set.
  Multisampling is disabled (a resolved multisample depth buffer is not the depth at the pixel
  centre) and reversed-Z depth is unprojected analytically from our own near/far planes.
- ``"multiray"`` — `mujoco.mj_multiRay` on the same MuJoCo model: exact analytic primitives and exact
  mesh triangles, no GL needed (~3–10 ms per view at the default 160-pixel crop).
- ``"embree"`` — trimesh + embreex ray casting on `asset.surface_mesh` (primitives as their meshes),
  no GL needed (~4–10 ms per view).

`backend="auto"` uses EGL when an EGL context can be created in this process and falls back to
``"multiray"`` (same geometry as the simulator, no extra dependency) otherwise; it never crashes
because EGL is missing.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything in this process imports mujoco

import logging  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from ragrasp.objects.asset import ObjectAsset  # noqa: E402
from ragrasp.perception.cameras import Camera, bounding_sphere  # noqa: E402
from ragrasp.sim.object_spec import add_object_body  # noqa: E402

log = logging.getLogger(__name__)

BACKENDS = ("egl", "multiray", "embree")
AUTO_FALLBACK = "multiray"
_NUM_SLICES = 64  # renderer tessellation of spheres/cylinders/capsules (MuJoCo default 28/16)


def _object_model(asset: ObjectAsset, *, offscreen: int = 0) -> mujoco.MjModel:
    """The object alone, static at the origin (free=False), as the simulator would build it."""
    spec = mujoco.MjSpec()
    add_object_body(spec, asset, free=False, massless_view=True)
    if offscreen:
        spec.visual.global_.offwidth = offscreen
        spec.visual.global_.offheight = offscreen
        spec.visual.quality.offsamples = 0
        spec.visual.quality.shadowsize = 0  # no shadow map: saves ~40 ms per MjrContext
        spec.visual.quality.numslices = _NUM_SLICES
        spec.visual.quality.numstacks = _NUM_SLICES
    return spec.compile()


def _near_far(camera: Camera, asset_sphere: tuple[np.ndarray, float]) -> tuple[float, float]:
    centre, radius = asset_sphere
    dist = float(np.linalg.norm(np.asarray(centre) - camera.position))
    near = max(0.5 * (dist - radius), 1e-3)
    far = 2.0 * (dist + radius)
    return near, far


class _Backend:
    name = "?"

    def cast(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ------------------------------------------------------------------------------------- multiray
class MultiRayBackend(_Backend):
    """`mj_multiRay` on the object-only MuJoCo model (exact primitives and triangles)."""

    name = "multiray"

    def __init__(self, asset: ObjectAsset) -> None:
        self._model = _object_model(asset)
        self._data = mujoco.MjData(self._model)
        mujoco.mj_forward(self._model, self._data)
        self._sphere = bounding_sphere(asset)

    def cast(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        dirs = np.ascontiguousarray(camera.pixel_directions(), dtype=np.float64)
        n = dirs.shape[0]
        geomid = np.full(n, -1, dtype=np.int32)
        dist = np.full(n, -1.0, dtype=np.float64)
        _, far = _near_far(camera, self._sphere)
        pnt = np.asarray(camera.position, dtype=np.float64)
        # flg_static=1: the object body has no joint, i.e. it is welded to the world ("static").
        mujoco.mj_multiRay(
            self._model, self._data, pnt, dirs.ravel(), None, 1, -1, geomid, dist, None, n, far
        )
        idx = np.flatnonzero((geomid >= 0) & (dist >= 0))
        return idx.astype(np.int64), pnt + dist[idx, None] * dirs[idx]


# --------------------------------------------------------------------------------------- embree
class EmbreeBackend(_Backend):
    """trimesh + embreex ray casting on `asset.surface_mesh`."""

    name = "embree"

    def __init__(self, asset: ObjectAsset) -> None:
        import embreex  # noqa: F401  - ImportError here rather than a silent slow fallback
        from trimesh.ray import ray_pyembree

        self._intersector = ray_pyembree.RayMeshIntersector(asset.surface_mesh)

    def cast(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        dirs = camera.pixel_directions()
        origins = np.broadcast_to(camera.position, dirs.shape)
        locations, index_ray, _ = self._intersector.intersects_location(
            origins, dirs, multiple_hits=False
        )
        order = np.argsort(index_ray, kind="stable")
        return np.asarray(index_ray, dtype=np.int64)[order], np.asarray(locations, dtype=np.float64)[order]


# ------------------------------------------------------------------------------------------ egl
_gl_state = threading.local()
_egl_probe: dict[str, object] = {}
_egl_probe_lock = threading.Lock()


_FORKED_AFTER_EGL = ""  # set in a forked child whose parent had initialised EGL


def _after_fork_in_child() -> None:
    """Mesa's EGL/llvmpipe state does not survive fork() (a child that touches it hangs). Mark EGL
    unusable in such a child, and drop the inherited display so mujoco.egl's atexit hook does not
    call eglTerminate on it."""
    global _FORKED_AFTER_EGL
    egl_mod = sys.modules.get("mujoco.egl")
    if egl_mod is not None and getattr(egl_mod, "EGL_DISPLAY", None) is not None:
        egl_mod.EGL_DISPLAY = None
        _FORKED_AFTER_EGL = (
            "EGL was initialised in the parent before this process was forked; EGL cannot be used "
            "in a forked child (use the 'spawn' start method to render with EGL in workers)"
        )
    _gl_state.__dict__.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def _gl_context():
    """This thread's EGL context (created on first use)."""
    if _FORKED_AFTER_EGL:
        raise RuntimeError(_FORKED_AFTER_EGL)
    ctx = getattr(_gl_state, "ctx", None)
    if ctx is None or getattr(_gl_state, "pid", None) != os.getpid():
        from mujoco.egl import GLContext  # ImportError / OSError without EGL

        ctx = GLContext(1, 1)  # surfaceless; MuJoCo renders into its own offscreen FBO
        _gl_state.ctx, _gl_state.pid = ctx, os.getpid()
    ctx.make_current()
    return ctx


class EglBackend(_Backend):
    """MuJoCo depth rendering with EGL; exact pinhole unprojection of the depth buffer."""

    name = "egl"
    _BUFFER = 256  # initial offscreen framebuffer side; grown on demand

    def __init__(self, asset: ObjectAsset) -> None:
        self._ctx = None
        self._con = None
        self._model = _object_model(asset, offscreen=self._BUFFER)
        self._data = mujoco.MjData(self._model)
        mujoco.mj_forward(self._model, self._data)
        self._sphere = bounding_sphere(asset)
        self._ctx = _gl_context()
        self._make_context()
        self._scene = mujoco.MjvScene(self._model, maxgeom=max(16, 2 * self._model.ngeom))
        opt = mujoco.MjvOption()
        cam = mujoco.MjvCamera()
        mujoco.mjv_defaultFreeCamera(self._model, cam)
        mujoco.mjv_updateScene(
            self._model, self._data, opt, None, cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )
        flags = self._scene.flags
        for flag in ("mjRND_SHADOW", "mjRND_REFLECTION", "mjRND_SKYBOX", "mjRND_FOG", "mjRND_HAZE"):
            flags[getattr(mujoco.mjtRndFlag, flag)] = 0
        # Segmentation mode: flat colours, no lighting; depth is what we read.
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = 1
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = 1

    def _make_context(self) -> None:
        if self._con is not None:
            self._con.free()
        self._con = mujoco.MjrContext(self._model, mujoco.mjtFontScale.mjFONTSCALE_50)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR

    def cast(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        k = camera.intrinsics
        if abs(k.fx - k.fy) > 1e-9 * k.fx:
            raise ValueError("EGL backend needs square pixels (fx == fy)")
        self._ctx.make_current()
        if max(k.width, k.height) > self._model.vis.global_.offwidth:
            side = int(max(k.width, k.height))
            self._model.vis.global_.offwidth = side
            self._model.vis.global_.offheight = side
            self._make_context()
        near, far = _near_far(camera, self._sphere)
        # Exact pinhole frustum at the near plane (OpenGL camera: forward = +z_cv, up = -y_cv).
        left = near * (-k.cx) / k.fx
        right = near * (k.width - k.cx) / k.fx
        top = near * k.cy / k.fy
        bottom = near * (k.cy - k.height) / k.fy
        for glcam in (self._scene.camera[0], self._scene.camera[1]):
            glcam.pos[:] = camera.position
            glcam.forward[:] = camera.rotation[:, 2]
            glcam.up[:] = -camera.rotation[:, 1]
            glcam.frustum_center = 0.5 * (left + right)
            glcam.frustum_width = 0.5 * (right - left)
            glcam.frustum_bottom = bottom
            glcam.frustum_top = top
            glcam.frustum_near = near
            glcam.frustum_far = far
            glcam.orthographic = 0
        rect = mujoco.MjrRect(0, 0, k.width, k.height)
        mujoco.mjr_render(rect, self._scene, self._con)
        zbuf = np.empty((k.height, k.width), dtype=np.float32)
        mujoco.mjr_readPixels(None, zbuf, rect, self._con)
        zbuf = np.flipud(zbuf)  # GL rows start at the bottom
        z = zbuf.ravel().astype(np.float64)
        idx = np.flatnonzero(z > 0.0)  # reversed Z: the cleared background reads 0 (= far)
        # Reversed-Z window depth z in [0, 1] (1 at near, 0 at far) -> optical-axis depth.
        depth = far * near / (near + z[idx] * (far - near))
        rows, cols = np.divmod(idx, k.width)
        return idx.astype(np.int64), camera.unproject(rows, cols, depth)

    def close(self) -> None:
        if self._con is not None:
            try:
                if self._ctx is not None:
                    self._ctx.make_current()
                self._con.free()
            finally:
                self._con = None


def egl_available() -> tuple[bool, str]:
    """(available, reason). Probes once per process: EGL context + MuJoCo render context on a
    one-sphere model. Never raises."""
    with _egl_probe_lock:
        if _egl_probe.get("pid") != os.getpid():
            try:
                _gl_context()
                m = mujoco.MjModel.from_xml_string(
                    "<mujoco><visual><global offwidth='8' offheight='8'/></visual>"
                    "<worldbody><geom size='.1'/></worldbody></mujoco>"
                )
                con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_50)
                con.free()
                _egl_probe.update(pid=os.getpid(), ok=True, reason="ok")
            except Exception as exc:  # noqa: BLE001 - any EGL/GL failure means "not available"
                _egl_probe.update(pid=os.getpid(), ok=False, reason=f"{type(exc).__name__}: {exc}")
        return bool(_egl_probe["ok"]), str(_egl_probe["reason"])


def embree_available() -> bool:
    try:
        from trimesh.ray import ray_pyembree  # noqa: F401
        import embreex  # noqa: F401
    except Exception:  # noqa: BLE001
        return False
    return True


def available_backends() -> list[str]:
    """Backends usable in this process (multiray always is)."""
    out = []
    if egl_available()[0]:
        out.append("egl")
    out.append("multiray")
    if embree_available():
        out.append("embree")
    return out


_CLASSES = {"egl": "EglBackend", "multiray": "MultiRayBackend", "embree": "EmbreeBackend"}


def _backend_class(name: str):
    return globals()[_CLASSES[name]]  # looked up at call time (patchable in tests)


def make_backend(name: str, asset: ObjectAsset) -> _Backend:
    """Instantiate backend `name` ("auto" | "egl" | "multiray" | "embree") for `asset`.

    "auto" returns the EGL backend when EGL works here, else the multiray backend (logging why).
    An explicit "egl" raises the underlying error when EGL is unavailable.
    """
    if name == "auto":
        ok, reason = egl_available()
        if ok:
            try:
                return EglBackend(asset)
            except Exception as exc:  # noqa: BLE001
                reason = f"{type(exc).__name__}: {exc}"
        log.info("EGL depth rendering unavailable (%s); using %s", reason, AUTO_FALLBACK)
        return _backend_class(AUTO_FALLBACK)(asset)
    if name not in _CLASSES:
        raise ValueError(f"unknown point-cloud backend {name!r}; expected 'auto' or one of {BACKENDS}")
    return _backend_class(name)(asset)
