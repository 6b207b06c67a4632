"""Partial point-cloud tasks (one per chunk of scenes, fanned out over the process pool)."""

from __future__ import annotations

from pathlib import Path

from prefect import task

from ragrasp.config import PerceptionConfig
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.perception.store import ensure_views, scene_dir
from tasks.common import PERCEPTION, cached_options
from tasks.objects import object_set


def _views_written(p: dict) -> list[Path]:
    return [scene_dir(p["root"], sid) for sid in p["scene_ids"]]


@task(name="render-views", retries=1, **cached_options(code=PERCEPTION, outputs=_views_written))
def render_views(objects_cfg: ObjectSetConfig, scene_ids: list[str], cfg: PerceptionConfig, root: Path) -> list[str]:
    """Render (or find complete) 4 x 4096-point views of each scene into the Zarr store at `root`."""
    objects = object_set(objects_cfg)
    done = []
    for sid in scene_ids:
        views = ensure_views(root, objects.by_scene_id(sid), n_views=cfg.n_views, n_points=cfg.n_points,
                             seed=cfg.seed, backend=cfg.backend)  # fmt: skip
        done.append(f"{sid}:{views.backend}")
    return done
