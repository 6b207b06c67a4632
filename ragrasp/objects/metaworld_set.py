"""Meta-World's manipulated objects (hammer, thermos, mug, balls, puck, plug, ...) from the `metaworld` wheel.

    python -m ragrasp.objects.metaworld_set --list   # every object file: kept or skipped, and why

Why only its files: metaworld 3.1.2 pins mujoco==3.3.0 (ragrasp runs 4.0.1), so it is installed with
`--no-deps` (scripts/setup.sh) and never imported; importlib finds `metaworld/assets/objects`
without running its code. Each top-level `objects/<name>.xml` includes its assets file and one or
more body files inside a scene. ragrasp compiles the dependencies and body files alone (the scene
left out) in a wrapper MJCF and reads the visual geoms, meshes and primitives, in metres
(`ragrasp.objects.mjcf`); an object whose visual geoms are all commented out (peg_insert) takes its
collision geoms (group 4), which are then its only shape.

Rules (the listing shows each verdict): `KEPT` names the free objects a hand picks up; `SKIPPED`
says why each other file is left out (scene furniture, fixtures and articulated mechanisms); a file
in neither (a newer wheel) is skipped as "not reviewed". Files that include the same files are one
object (`sphere.xml` is `block.xml`).
"""

from __future__ import annotations

import hashlib
import xml.etree.ElementTree as ET
from collections.abc import Iterator, Sequence
from functools import lru_cache
from pathlib import Path

from ragrasp.errors import AssetNotFoundError, ObjectError
from ragrasp.objects.catalogue import Candidate, Catalogue, build_catalogue, listing_main
from ragrasp.objects.normalize import BadObject, RawObject

SOURCE = "metaworld"
ID_PREFIX = "metaworld_"
KIND = "metaworld"
VERSION = "3.1.2"
INSTALL_HINT = f"pip install --no-deps metaworld=={VERSION}"
COLLISION_GROUP = 4

KEPT = {
    "assembly_peg": "free object: a round nut with a handle (the assembly task's peg)",
    "basketball": "free object: a ball",
    "block": "free object: a cube",
    "block_cyl": "free object: a short cylinder",
    "club": "free object: a golf club",
    "hammer": "free object: a hammer",
    "mug": "free object: a mug with a handle",
    "objA": "free object: a cube (the bin task's object)",
    "peg_insert": "free object: a square peg",
    "plug": "free object: a plug",
    "puck": "free object: a puck",
    "soccer_ball": "free object: a ball",
    "sphere": "free object (its file includes block.xml)",
    "stick": "free object: a stick",
    "thermos": "free object: a thermos with a handle",
}
_FURNITURE = "scene furniture or a container fixed in the scene"
_FIXTURE = "a fixture or articulated mechanism (hinged, sliding or fixed to the table)"
SKIPPED = {
    **{n: _FURNITURE for n in ("binA", "binB", "box", "shelf", "shelfb", "table", "table_hole", "wall")},
    **{n: _FIXTURE for n in ("basketballhoop", "buttonbox", "coffeemachine", "dial", "doorlockA", "doorlockB", "drawer",
                             "faucet", "hammerblock", "handle_press", "laptop", "lever", "peg_block", "plug_wall",
                             "puck_goal", "soccer_goal", "window", "window_horiz", "xyz_base")},
}  # fmt: skip
#: Different files, one shape after normalisation: a 4 cm cube as a mesh (block) and as a box (objA);
#: two balls (a sphere each).
TWIN_PAIRS = (("block", "objA"), ("basketball", "soccer_ball"))


def metaworld_objects_dir() -> Path:
    """`.../metaworld/assets/objects` of the installed wheel, or AssetNotFoundError with the hint."""
    import importlib.util

    spec = importlib.util.find_spec("metaworld")
    if spec is None or not spec.submodule_search_locations:
        raise AssetNotFoundError(f"source {SOURCE!r} needs the optional metaworld wheel (files only, never "
                                 f"imported): {INSTALL_HINT}")  # fmt: skip
    root = Path(next(iter(spec.submodule_search_locations))) / "assets" / "objects"
    if not (root / "assets").is_dir():
        raise AssetNotFoundError(f"metaworld is installed but {root / 'assets'} is missing; reinstall: {INSTALL_HINT}")
    return root


def metaworld_available() -> bool:
    try:
        metaworld_objects_dir()
    except AssetNotFoundError:
        return False
    return True


def _includes(xml: Path) -> tuple[list[Path], list[Path]]:
    """(asset includes, body includes) of a top-level object file; the scene include is dropped.
    Meta-World writes some paths with a backslash (table.xml), read here as '/'."""
    root = ET.parse(xml).getroot()
    body_files = {el.get("file") for wb in root.iter("worldbody") for el in wb.iter("include")}
    assets, bodies = [], []
    for el in root.iter("include"):
        f = (el.get("file") or "").replace("\\", "/")
        if f.startswith("../scene/"):
            continue
        (bodies if el.get("file") in body_files else assets).append((xml.parent / f).resolve())
    return assets, bodies


def wrapper_xml(xml: Path) -> str:
    """An MJCF text with the object's asset and body files only, included by absolute path; mesh and
    texture paths in them are relative to the objects folder, as in the top-level file."""
    assets, bodies = _includes(xml)
    base = xml.parent.resolve()
    inc = "".join(f'<include file="{p}"/>' for p in assets)
    body = "".join(f'<include file="{p}"/>' for p in bodies)
    return (f'<mujoco model="{xml.stem}"><compiler meshdir="{base}" texturedir="{base}"/>{inc}'
            f'<worldbody><body name="ragrasp_object">{body}</body></worldbody></mujoco>')  # fmt: skip


def _candidate(xml: Path) -> Candidate:
    name = xml.stem
    if name not in KEPT:
        return Candidate(name, xml.name, "objects", False, SKIPPED.get(name, "not reviewed (not in this version's rules)"))
    assets, bodies = _includes(xml)
    h = hashlib.sha256()
    for p in [*assets, *bodies]:
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return Candidate(name, xml.name, "objects", True, KEPT[name], h.hexdigest(), h.hexdigest())


@lru_cache(maxsize=2)
def metaworld_catalogue(root: str | None = None) -> Catalogue:
    """Every top-level object file, judged by the rules and deduped by the files it includes."""
    base = Path(root) if root is not None else metaworld_objects_dir()
    cands = [_candidate(x) for x in sorted(base.glob("*.xml"))]
    notes = (f"metaworld {VERSION} (files only: metaworld/assets/objects)",
             "variants: files that include the same asset and body files",
             "twin groups (one shape after normalisation): " + ", ".join(f"{a} ~ {b}" for a, b in TWIN_PAIRS))
    return build_catalogue(SOURCE, ID_PREFIX, cands, TWIN_PAIRS, notes, install_hint=INSTALL_HINT)


def metaworld_objects(names: Sequence[str] = (), limit: int | None = None, root: str | None = None
                      ) -> Iterator[RawObject | BadObject]:  # fmt: skip
    """The kept objects (or `names`) in catalogue order, as raw parts in metres."""
    from ragrasp.objects.mjcf import VISUAL_GROUP, compile_mjcf, visual_parts

    base = Path(root) if root is not None else metaworld_objects_dir()
    objs = metaworld_catalogue(None if root is None else str(root)).select(names)
    for o in objs[:limit] if limit is not None else objs:
        path = base / o.path
        meta = {"twin_group": o.twin_group, "variants": list(o.variants)}
        try:
            model = compile_mjcf(xml=wrapper_xml(path), what=path.name)
            group = VISUAL_GROUP if (model.geom_group == VISUAL_GROUP).any() else COLLISION_GROUP
            parts = visual_parts(model, o.name, group)
        except ObjectError as e:
            yield BadObject(o.object_id, SOURCE, str(e), KIND, str(path))
            continue
        yield RawObject(object_id=o.object_id, source=SOURCE, parts=parts, kind=KIND, path=str(path),
                        meta={**meta, "geom_group": group})  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    return listing_main(argv, "Meta-World objects of the installed metaworld wheel: kept, skipped and why",
                        lambda: metaworld_catalogue())  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
