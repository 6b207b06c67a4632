"""Lazy package exports (PEP 562): a package's public names load their module on first use.

Why: a package ``__init__`` that imports its modules eagerly makes every ``from ragrasp.x.config
import ...`` pay for the whole package (``ragrasp.objects`` pulled in trimesh, scipy and networkx;
``ragrasp.dataset`` zarr; ``ragrasp.hand`` MuJoCo), and `ragrasp grasp` / `ragrasp --help` read a
profile through such config modules. With `lazy_exports` the names stay importable from the package
(``from ragrasp.objects import ObjectSet``) while only the module that defines a name is imported,
when it is first asked for. `tests/test_lazy_imports.py` checks both halves.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module
from typing import Any

__all__ = ["lazy_exports"]


def lazy_exports(package: str, where: dict[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]], list[str]]:
    """(``__getattr__``, ``__dir__``, ``__all__``) for `package`, where `where` maps each public name to
    the submodule (relative to `package`) that defines it. A name is looked up once and then cached on
    the package module, so later accesses are plain attribute reads."""

    def __getattr__(name: str) -> Any:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(import_module(f"{package}.{module}"), name)
        setattr(import_module(package), name, value)
        return value

    def __dir__() -> list[str]:
        return sorted(set(where) | set(vars(import_module(package))))

    return __getattr__, __dir__, sorted(where)
