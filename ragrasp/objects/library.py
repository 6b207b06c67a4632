"""Build an object set from a config: source -> convex parts -> one asset per object x scale.

This is the one entry point other stages use, so every consumer sees the same objects, ids and
scene ids. Convex processing runs once per object (it is scale-free); normalisation per scale.
Bad objects go to the manifest with their reason and are skipped: a run never stops on one.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

import pyarrow as pa

from ragrasp.errors import ConfigError, ObjectError, UnknownObjectError
from ragrasp.objects.asset import ObjectAsset, scene_id
from ragrasp.objects.config import ObjectSetConfig, ObjectSource
from ragrasp.objects.decompose import STATUS_COACD, STATUS_HULL, collision_parts
from ragrasp.objects.manifest import asset_row, bad_row, manifest_table
from ragrasp.objects.mesh_folder import mesh_folder_objects
from ragrasp.objects.normalize import BadObject, RawObject, normalize_object
from ragrasp.objects.procedural import procedural_objects
from ragrasp.objects.ids import check_unique_ids
from ragrasp.objects.pybullet_set import pybullet_data_meshes, random_urdf_objects
from ragrasp.objects.libero import libero_objects
from ragrasp.objects.metaworld_set import metaworld_objects

__all__ = ["ObjectSet", "build_object_set", "raw_objects"]

log = logging.getLogger(__name__)

_STATUS_REASONS = {
    STATUS_COACD: "non-convex mesh decomposed into convex parts by CoACD",
    STATUS_HULL: (
        "non-convex mesh approximated by its single convex hull (coacd not installed or decomposition='hull')"
    ),
}


@dataclass(eq=False)
class ObjectSet:
    """Assets (one per good object x scale), the manifest of all rows, and lookup by id."""

    assets: list[ObjectAsset]
    manifest: pa.Table
    bad: list[BadObject] = field(default_factory=list)
    _by_scene: dict[str, ObjectAsset] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._by_scene = {a.scene_id: a for a in self.assets}

    def __len__(self) -> int:
        return len(self.assets)

    def __iter__(self) -> Iterator[ObjectAsset]:
        return iter(self.assets)

    @property
    def object_ids(self) -> list[str]:
        return list(dict.fromkeys(a.object_id for a in self.assets))

    @property
    def scene_ids(self) -> list[str]:
        return list(self._by_scene)

    def by_scene_id(self, sid: str) -> ObjectAsset:
        try:
            return self._by_scene[sid]
        except KeyError:
            oid, _, rest = sid.partition("/scale")
            try:
                scale = int(rest) / 1000.0
            except ValueError:
                raise UnknownObjectError(f"malformed scene id {sid!r}; expected '<object_id>/scaleSSS'") from None
            return self.get(oid, scale)

    def get(self, object_id: str, scale: float) -> ObjectAsset:
        """The asset at (object_id, scale); scales match at millimetre resolution (scene ids)."""
        asset = self._by_scene.get(scene_id(object_id, scale))
        if asset is not None:
            return asset
        scales = sorted({a.scale for a in self.assets if a.object_id == object_id})
        if scales:
            raise UnknownObjectError(f"object {object_id!r} has no scale {scale} in this object set; scales: {scales}")
        bad = next((b for b in self.bad if b.object_id == object_id), None)
        if bad is not None:
            raise UnknownObjectError(f"object {object_id!r} was skipped as bad: {bad.reason}")
        ids = self.object_ids
        raise UnknownObjectError(
            f"unknown object id {object_id!r}; the object set has {len(ids)} objects, e.g. {ids[:5]}"
        )


def _source_objects(src: ObjectSource) -> Iterable[RawObject | BadObject]:
    if src.source == "procedural":
        objects = procedural_objects(src.n_objects, src.seed, src.kinds)
    elif src.source == "mesh_folder":
        objects = mesh_folder_objects(src.mesh_dir, src.limit)
    elif src.source == "pybullet_data_meshes":
        objects = pybullet_data_meshes(src.files)
    elif src.source == "libero":
        objects = libero_objects(src.names, src.limit)
    elif src.source == "metaworld":
        objects = metaworld_objects(src.names, src.limit)
    else:
        objects = random_urdf_objects(src.limit)
    if not src.id_prefix:
        return objects
    return (replace(o, object_id=src.id_prefix + o.object_id) for o in objects)


def raw_objects(cfg: ObjectSetConfig) -> Iterable[RawObject | BadObject]:
    """Every source's raw objects (and bad entries), sources in order, each in its deterministic
    order, ids prefixed (``id_prefix``) and unique across sources (ConfigError naming both sources
    otherwise), without ``cfg.exclude`` (each excluded id must be one the sources produce)."""
    sources = cfg.source_list()
    if len(sources) == 1 and not cfg.exclude:
        return _source_objects(sources[0])
    check_unique_ids(sources)  # mesh folders too: their ids need the listing, so config load skips them
    objects = [o for src in sources for o in _source_objects(src)]
    if not cfg.exclude:
        return objects
    exclude = set(cfg.exclude)
    unknown = sorted(exclude - {o.object_id for o in objects})
    if unknown:
        what = cfg.source if len(sources) == 1 else f"{len(sources)}-source"
        raise ConfigError(f"objects.exclude: {unknown} are not objects of this {what} set "
                          f"({len(objects)} objects, e.g. {[o.object_id for o in objects[:3]]})")  # fmt: skip
    return [o for o in objects if o.object_id not in exclude]


def build_object_set(cfg: ObjectSetConfig, cache_dir: str | Path | None = None) -> ObjectSet:
    """Load, make convex, normalise at every scale; record every object x scale in the manifest.

    cache_dir: where CoACD results are cached (default `cfg.decomposition_cache`, else
        storage/cache/decomposition of the project).
    Deterministic: the same cfg (and source files) gives identical vertices.
    """
    cache_dir = cache_dir if cache_dir is not None else cfg.decomposition_cache
    assets: list[ObjectAsset] = []
    bad: list[BadObject] = []
    rows: list[dict] = []
    for raw in raw_objects(cfg):
        if isinstance(raw, RawObject):
            try:
                parts, status = collision_parts(
                    raw.parts, method=cfg.decomposition, params=cfg.coacd, cache_dir=cache_dir
                )
                raw = raw.with_parts(parts, status, _STATUS_REASONS.get(status, ""))
                per_scale = [normalize_object(raw, s, cfg.mass) for s in cfg.scales]
            except ObjectError as e:
                raw = BadObject(
                    object_id=raw.object_id,
                    source=raw.source,
                    reason=str(e),
                    kind=raw.kind,
                    path=raw.path,
                    seed=raw.seed,
                )
            else:
                assets.extend(per_scale)
                rows.extend(asset_row(a) for a in per_scale)
                continue
        log.warning("skipping bad object %s: %s", raw.object_id, raw.reason)
        bad.append(raw)
        rows.extend(bad_row(raw, s) for s in cfg.scales)
    if not assets:
        raise ObjectError(_no_usable_objects(cfg, bad))
    return ObjectSet(assets=assets, manifest=manifest_table(rows), bad=bad)


def _no_usable_objects(cfg: ObjectSetConfig, bad: list[BadObject]) -> str:
    """A run over zero objects would "succeed" with empty results: say why there are none instead."""
    where = ", ".join(s.describe() for s in cfg.source_list())
    if not bad:
        return f"object set ({where}) has no objects (n_objects / limit 0, or no mesh files)"
    shown = "; ".join(f"{b.object_id}: {b.reason}" for b in bad[:3])
    return f"object set ({where}) has 0 usable objects: all {len(bad)} are bad ({shown}{'; ...' if len(bad) > 3 else ''})"
