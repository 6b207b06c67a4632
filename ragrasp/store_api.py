"""One small interface for the per-scene stores (grasp shards, partial views) and an in-memory backend.

Why: the grasp store (`ragrasp.dataset.store`) and the view store (`ragrasp.perception.store`) grew
matching loose-function APIs (`is_complete` twice, `list_shards` vs `list_scenes`, `read_shard` vs
`read_views`), so code that only needs "the item of scene X" had to pick one module's spelling and
tests faked the views with lambdas. `SceneStore` names the four operations both share; the Zarr
stores implement it (`GraspStore`, `ViewStore`) on top of their existing functions, which stay the
real implementation and keep working unchanged. `MemoryStore` implements it in a dict with the same
semantics (complete-or-absent items, write-once unless ``overwrite``, sorted listing, `StoreError`
naming the scene on a miss), for tests and small pipelines that must not touch disk.

Imports only `ragrasp.errors`: the stores satisfy the protocol structurally and need not import
it, and this module never imports a store.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Generic, Protocol, TypeVar, runtime_checkable

from ragrasp.errors import StoreError

__all__ = ["MemoryStore", "SceneStore"]

T = TypeVar("T")


@runtime_checkable
class SceneStore(Protocol[T]):
    """A store of one item per scene id ('<object_id>/scaleSSS'), each complete or absent."""

    def is_complete(self, scene_id: str) -> bool:
        """True when a complete item of `scene_id` is stored (never raises for a missing / broken one;
        an invalid scene id may raise `StoreError`, as the Zarr view store does)."""
        ...

    def list(self, *, include_incomplete: bool = False) -> list[str]:
        """Sorted scene ids of the stored items (complete ones only unless `include_incomplete`)."""
        ...

    def read(self, scene_id: str) -> T:
        """The item of `scene_id`; `StoreError` naming the scene / path when missing or broken."""
        ...

    def write(self, scene_id: str, item: T, *, overwrite: bool = False) -> bool:
        """Store `item` atomically; False (nothing changes) if a complete one exists and not `overwrite`."""
        ...


class MemoryStore(Generic[T]):
    """`SceneStore` in a dict. Items are deep-copied in and out, so a caller mutating what it wrote or
    read cannot change the stored item (as with a disk store). `check_id` validates scene ids the way
    the disk store does (e.g. `ragrasp.dataset.store.shard_dir`); it may raise `StoreError`."""

    def __init__(self, name: str = "memory store", check_id: Callable[[str], object] | None = None) -> None:
        self.name = name
        self._check_id = check_id
        self._items: dict[str, T] = {}

    def _key(self, scene_id: str) -> str:
        if self._check_id is not None:
            self._check_id(scene_id)
        return str(scene_id)

    def is_complete(self, scene_id: str) -> bool:
        try:
            return self._key(scene_id) in self._items
        except StoreError:
            return False

    def list(self, *, include_incomplete: bool = False) -> list[str]:
        return sorted(self._items)  # a memory write is never half-done: nothing is incomplete

    def read(self, scene_id: str) -> T:
        key = self._key(scene_id)
        if key not in self._items:
            raise StoreError(f"{self.name}: no scene {scene_id!r} (stored: {len(self._items)} scenes)")
        return copy.deepcopy(self._items[key])

    def write(self, scene_id: str, item: T, *, overwrite: bool = False) -> bool:
        key = self._key(scene_id)
        if key in self._items and not overwrite:
            return False
        self._items[key] = copy.deepcopy(item)
        return True

    def __len__(self) -> int:
        return len(self._items)
