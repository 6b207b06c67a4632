"""Single-view partial point clouds (MeshProcess-style floating views, 4 × 4096 points per scene).

- `cameras`: seeded cameras on the 1 m sphere, virtual crop fitted to the object (see its docstring
  for the deviation from MeshProcess's 1280×720 Kinect).
- `backends`: "egl" (MuJoCo depth rendering), "multiray" (`mj_multiRay`), "embree" (trimesh +
  embreex); "auto" = EGL if available, else multiray.
- `partial_cloud.render_partial_views`: the clouds; `store`: the Zarr v3 scene store;
  `resample`: DexLearn-style 1024-point learning input.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the first `import mujoco` to matter

from ragrasp.lazy import lazy_exports

_WHERE = {
    "available_backends": "backends", "egl_available": "backends", "Camera": "cameras", "Intrinsics": "cameras",
    "sample_cameras": "cameras", "PartialViews": "partial_cloud",
    "render_partial_views": "partial_cloud", "center_points": "resample",
    "sample_view": "resample", "ensure_views": "store", "is_complete": "store", "list_scenes": "store",
    "read_views": "store", "scene_dir": "store", "write_views": "store",
}  # fmt: skip
__getattr__, __dir__, __all__ = lazy_exports(__name__, _WHERE)
