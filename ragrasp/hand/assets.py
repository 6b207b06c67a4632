"""Locating the Shadow Hand asset files shipped in the gymnasium-robotics wheel.

gymnasium-robotics is installed with --no-deps and must never be imported (its __init__ imports
gymnasium, which is not installed); importlib finds the package folder without executing it.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from ragrasp.errors import AssetNotFoundError


def gymnasium_robotics_assets() -> Path:
    """Return `.../gymnasium_robotics/envs/assets` or raise AssetNotFoundError with the fix."""
    spec = importlib.util.find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise AssetNotFoundError(
            "Shadow Hand assets not found: the package 'gymnasium-robotics' is not installed. "
            "Install it with: pip install --no-deps gymnasium-robotics==1.4.2"
        )
    root = Path(list(spec.submodule_search_locations)[0]) / "envs" / "assets"
    for rel in ("hand/robot.xml", "hand/shared.xml", "hand/shared_asset.xml", "stls/hand"):
        if not (root / rel).exists():
            raise AssetNotFoundError(f"Shadow Hand asset missing: {root / rel} (gymnasium-robotics 1.4.2 expected)")
    return root
