"""Stage wiring for partial point clouds (shared by the pipeline and the learning flow)."""

from __future__ import annotations

from ragrasp.config import Profile
from tasks.bound import stage_tasks


def chunks(items: list[str], size: int) -> list[list[str]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def submit_views(prof: Profile, scene_ids: list[str], chunk: int = 4) -> list:
    """Futures of render-views tasks over chunks of scenes (resolve with `.result()`)."""
    task = stage_tasks(prof.root).render_views
    return [task.submit(prof.objects, c, prof.perception, prof.pointcloud_root) for c in chunks(scene_ids, chunk)]
