"""ragrasp: retrieval-augmented dexterous grasp generation for the Shadow Hand, proven in MuJoCo.

The package is plain library code (no Prefect import); `tasks/` and `flows/` wrap it.
"""

import os
from pathlib import Path

# MuJoCo picks its GL backend when it first creates a context; headless EGL must be chosen before
# any ragrasp module imports mujoco. Users can still override it (e.g. MUJOCO_GL=osmesa).
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
#: The checkout (or install) root: `storage/` under it is the default artifact root. Here, not in
#: `ragrasp.config`, so `ragrasp grasp` can find storage without importing pydantic.
PROJECT_ROOT = Path(__file__).resolve().parents[1]
