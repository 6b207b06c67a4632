"""Which of a profile's objects a peer grasp belongs to: object id -> mesh file, scale -> scene.

Why a check of its own, before any shard is written: an imported store is only usable (evaluated,
trained on, retrieved from) when every grasp's (object id, scale) is a scene of the profile's object
set; finding that out after writing 20 shards ("unknown object id ...") leaves a half-made store.

The rule, stated once (docs and error messages quote it):

- the object id of a peer grasp is the basename of its object path (DGB ``obj_path``, Dexonomy /
  BODex ``scene_path``, without 'scaleXXX' / 'floating' / 'tabletop' parts; `object_id_from_path`);
- it matches the mesh file ``<mesh_dir>/<object_id>.<ext>`` (ext one of `MESH_SUFFIXES`; files in
  sub-folders get ids ``sub__name``) of an ``objects: {source: mesh_folder}`` profile, or the
  procedural object of that id;
- its scale (DGB ``obj_scale``, Dexonomy tag x ``scene_scale``) must be one of the profile's
  ``objects.scales`` at millimetre resolution (the scene id ``<object_id>/scaleSSS``): ragrasp
  normalises every mesh to that AABB half-diagonal, so the peer's scale is taken as that size.
"""

from __future__ import annotations

from collections.abc import Iterable

from ragrasp.errors import ImportSourceError
from ragrasp.objects.asset import scene_id as make_scene_id
from ragrasp.objects.config import ObjectSetConfig
from ragrasp.objects.ids import MESH_SUFFIXES

__all__ = ["check_scenes", "object_scenes"]


def object_scenes(cfg: ObjectSetConfig) -> tuple[set[str], dict[str, str]]:
    """(scene ids the object set has, {object id: why it is unusable} of its bad objects)."""
    from ragrasp.objects.library import raw_objects
    from ragrasp.objects.normalize import BadObject

    good, bad = set(), {}
    for raw in raw_objects(cfg):
        if isinstance(raw, BadObject):
            bad[raw.object_id] = raw.reason
        else:
            good.update(make_scene_id(raw.object_id, s) for s in cfg.scales)
    return good, bad


def _where(cfg: ObjectSetConfig) -> str:
    if cfg.source == "mesh_folder":
        return f"mesh_dir {cfg.mesh_dir}"
    return f"the {cfg.source} object set (objects.source; peer data needs objects: {{source: mesh_folder, mesh_dir: ...}})"


def check_scenes(pairs: Iterable[tuple[str, float]], cfg: ObjectSetConfig, src: object = "") -> None:
    """ImportSourceError (one line) naming every unmatched object id, its expected mesh file names
    and every scale missing from ``objects.scales``, unless all (object id, scale) pairs are scenes."""
    good, bad = object_scenes(cfg)
    good_objects = {s.split("/")[0] for s in good}
    missing: dict[str, set[float]] = {}
    off_scale: dict[str, set[float]] = {}
    for oid, scale in pairs:
        if make_scene_id(oid, scale) in good:
            continue
        (off_scale if oid in good_objects else missing).setdefault(oid, set()).add(round(float(scale), 6))
    if not missing and not off_scale:
        return
    parts = []
    if missing:
        ids = sorted(missing)
        exts = "|".join(s.lstrip(".") for s in MESH_SUFFIXES)
        shown = ", ".join(f"{i}" + (f" ({bad[i]})" if i in bad else "") for i in ids[:10])
        more = f" ... and {len(ids) - 10} more" if len(ids) > 10 else ""
        files = ", ".join(f"{i}.{{{exts}}}" for i in ids[:3])
        parts.append(f"{len(ids)} object ids have no mesh in {_where(cfg)}: {shown}{more}; expected files "
                     f"{files}{' ...' if len(ids) > 3 else ''}")  # fmt: skip
    if off_scale:
        scales = sorted({s for v in off_scale.values() for s in v})
        parts.append(f"scales {scales} of objects {sorted(off_scale)[:5]} are not in objects.scales "
                     f"{list(cfg.scales)} (add them to the profile)")  # fmt: skip
    raise ImportSourceError(f"{src}: {'; '.join(parts)}; nothing written")
