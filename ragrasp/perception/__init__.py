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

from ragrasp.perception.backends import available_backends, egl_available  # noqa: E402
from ragrasp.perception.cameras import Camera, Intrinsics, sample_cameras  # noqa: E402
from ragrasp.perception.partial_cloud import PartialViews, derive_seed, render_partial_views  # noqa: E402
from ragrasp.perception.resample import center_points, resample, sample_view  # noqa: E402
from ragrasp.perception.store import (  # noqa: E402
    ensure_views,
    is_complete,
    list_scenes,
    read_views,
    scene_dir,
    write_views,
)

__all__ = [
    "Camera",
    "Intrinsics",
    "PartialViews",
    "available_backends",
    "center_points",
    "derive_seed",
    "egl_available",
    "ensure_views",
    "is_complete",
    "list_scenes",
    "read_views",
    "render_partial_views",
    "resample",
    "sample_cameras",
    "sample_view",
    "scene_dir",
    "write_views",
]
