"""What an installed benchmark package offers as graspable objects: kept, skipped (and why), twins.

Why a catalogue step before any mesh is loaded: benchmark asset packages (LIBERO, Meta-World) ship
scene furniture, racks and articulated mechanisms beside the objects a hand picks up, and most of
their object folders are colour variants of one mesh. Deciding by explicit rules, from the files
alone, gives ids at profile load, a listing a person can check (`python -m ragrasp.objects.libero
--list`), and twin groups, so that a later train / test split can keep every variant of one shape
(and different products of one packaging) on the same side.

Dedupe: candidates with one `digest` (geometry content, see `ragrasp.objects.mjcf`) are one object,
named after the shortest folder name (then alphabetical). Twin groups join objects that share a mesh
at another scale (`shape_key`) and the pairs a source names (same packaging, different products).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from ragrasp.errors import AssetNotFoundError

__all__ = ["Candidate", "Catalogue", "CatalogueObject", "build_catalogue", "listing_main"]


@dataclass(frozen=True)
class Candidate:
    """One entry of a package (a folder or a file): kept by the rules or skipped with a reason."""

    name: str
    path: str
    category: str
    kept: bool
    reason: str
    digest: str = ""  # identical geometry (uniform scale divided out) -> one object
    shape_key: str = ""  # the meshes alone, scale ignored -> one twin group


@dataclass(frozen=True)
class CatalogueObject:
    """A distinct object: its name (the id without the source prefix), its file, the folders that
    are byte-for-byte the same geometry, and its twin group (an object id)."""

    name: str
    object_id: str
    path: str
    variants: tuple[str, ...]
    twin_group: str


@dataclass(frozen=True)
class Catalogue:
    source: str
    candidates: tuple[Candidate, ...]
    objects: tuple[CatalogueObject, ...]
    notes: tuple[str, ...] = field(default=())

    def by_name(self) -> dict[str, CatalogueObject]:
        return {o.name: o for o in self.objects}

    def select(self, names: Sequence[str]) -> list[CatalogueObject]:
        """The objects `names` (catalogue names, no prefix) in the given order, all when empty;
        ConfigError for a name that is no kept object, saying why (a variant, skipped by a rule)."""
        from ragrasp.errors import ConfigError

        if not names:
            return list(self.objects)
        by_name = self.by_name()
        variant_of = {v: o.name for o in self.objects for v in o.variants}
        skipped = {c.name: c.reason for c in self.candidates if not c.kept}
        out = []
        for n in names:
            if n in by_name:
                out.append(by_name[n])
            elif n in variant_of:
                raise ConfigError(f"{self.source} object {n!r} is a variant of {variant_of[n]!r} (same geometry): "
                                  f"name {variant_of[n]!r}")  # fmt: skip
            elif n in skipped:
                raise ConfigError(f"{self.source} object {n!r} is skipped by rule: {skipped[n]}")
            else:
                raise ConfigError(f"{self.source} has no object {n!r}; objects: {sorted(by_name)}")
        return out

    def listing(self) -> str:
        """Markdown: the kept objects with variants and twin group, then every skipped entry and why."""
        kept = [c for c in self.candidates if c.kept]
        skipped = [c for c in self.candidates if not c.kept]
        twins = {}
        for o in self.objects:
            twins.setdefault(o.twin_group, []).append(o.object_id)
        lines = [f"# {self.source}: {len(self.objects)} distinct objects from {len(kept)} kept entries "
                 f"({len(skipped)} skipped, {len(twins)} twin groups)", ""]  # fmt: skip
        lines += [f"- {n}" for n in self.notes]
        lines += ["", "| object id | file | colour / scale variants (same geometry) | twin group |", "|---|---|---|---|"]
        for o in self.objects:
            lines.append(f"| `{o.object_id}` | {o.path} | {', '.join(o.variants) or '–'} | `{o.twin_group}` |")
        lines += ["", "| skipped | category | why |", "|---|---|---|"]
        lines += [f"| {c.name} | {c.category} | {c.reason} |" for c in skipped]
        return "\n".join(lines) + "\n"


def _order(name: str) -> tuple[int, str]:
    return (len(name), name)


def build_catalogue(source: str, id_prefix: str, candidates: Iterable[Candidate],
                    twin_pairs: Sequence[tuple[str, str]] = (), notes: Sequence[str] = (),
                    install_hint: str = "the pinned package version") -> Catalogue:  # fmt: skip
    """Dedupe the kept candidates by digest and join twin groups; `twin_pairs` name entries
    (any variant) whose objects are twins. A pair naming no kept entry is an AssetNotFoundError
    ending in `install_hint`: the package is not the version the rules were written for."""
    cands = tuple(sorted(candidates, key=lambda c: (c.category, c.name)))
    groups: dict[str, list[Candidate]] = {}
    for c in cands:
        if c.kept:
            groups.setdefault(c.digest, []).append(c)
    canon = {d: min(cs, key=lambda c: _order(c.name)) for d, cs in groups.items()}
    name_of = {c.name: canon[c.digest].name for c in cands if c.kept}
    parent = {c.name: c.name for c in canon.values()}

    def find(x: str) -> str:
        while parent[x] != x:
            x = parent[x]
        return x

    def join(a: str, b: str) -> None:
        ra, rb = find(a), find(b)
        if ra != rb:
            lo, hi = sorted((ra, rb), key=_order)
            parent[hi] = lo

    by_shape: dict[str, str] = {}
    for c in canon.values():
        if c.shape_key in by_shape:
            join(by_shape[c.shape_key], c.name)
        by_shape.setdefault(c.shape_key, c.name)
    for a, b in twin_pairs:
        missing = [x for x in (a, b) if x not in name_of]
        if missing:
            raise AssetNotFoundError(f"{source}: twin entries {missing} are not kept objects of this package version; "
                                     f"expected {install_hint}")
        join(name_of[a], name_of[b])
    objects = []
    for d, c in sorted(canon.items(), key=lambda kv: kv[1].name):
        variants = tuple(sorted((x.name for x in groups[d] if x.name != c.name), key=_order))
        objects.append(CatalogueObject(c.name, id_prefix + c.name, c.path, variants, id_prefix + find(c.name)))
    return Catalogue(source, cands, tuple(objects), tuple(notes))


def listing_main(argv: Sequence[str] | None, description: str, catalogue: Callable[[], Catalogue]) -> int:
    """`python -m ragrasp.objects.<source> --list`: print the catalogue listing (Markdown); a missing
    package is one line on stderr and exit 2."""
    from ragrasp.errors import RagraspError

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--list", action="store_true", required=True,
                        help="print every entry of the installed package: kept objects (with colour variants and "
                             "twin group) and skipped ones with the rule that skipped them")  # fmt: skip
    parser.parse_args(argv)
    try:
        text = catalogue().listing()
    except RagraspError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    sys.stdout.write(text)
    return 0
