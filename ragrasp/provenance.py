"""Code versions of parts of the ragrasp sources, for cache keys and result provenance.

Prefect's TASK_SOURCE hashes only a task's own body; an edit to a library function it calls would
otherwise be served stale from the cache. Hashing *every* ragrasp file closes that gap but makes any
edit anywhere (a model layer, a benchmark) re-run 25-minute Stage 0 synthesis. So a version is
*scoped*: `code_version("synthesis", "sim")` hashes those sub-packages, the modules everything uses
(`BASE`), and every ragrasp module they import, found by reading their import statements (so a
forgotten dependency cannot be served stale either). `code_version()` with no arguments hashes all
of ragrasp, as before.
"""

from __future__ import annotations

import ast
import hashlib
from functools import lru_cache
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_SUFFIXES = (".py", ".yaml", ".json")

#: Parts of ragrasp that every stage uses; always part of a scoped version.
BASE: tuple[str, ...] = ("profiles", "config", "errors", "atomic", "validation", "__init__")


def _unit_files(unit: str, package: Path) -> list[Path]:
    """Source files of one top-level unit of ragrasp: a sub-package folder or a module `unit.py`."""
    folder, module = package / unit, package / f"{unit}.py"
    if folder.is_dir():
        return [p for p in folder.rglob("*") if p.suffix in _SUFFIXES and "__pycache__" not in p.parts]
    if module.is_file():
        return [module]
    raise ValueError(f"code_version: ragrasp has no sub-package or module {unit!r} (looked in {package})")


def _imported_units(path: Path) -> set[str]:
    """Top-level ragrasp units a Python file imports (absolute imports, also ones inside functions)."""
    if path.suffix != ".py":
        return set()
    units: set[str] = set()
    for node in ast.walk(ast.parse(path.read_bytes(), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] if node.module != "ragrasp" else [f"ragrasp.{a.name}" for a in node.names]
        else:
            continue
        units.update(n.split(".")[1] for n in names if n.startswith("ragrasp."))
    return units


def code_units(*packages: str, package: Path = _PACKAGE) -> tuple[str, ...]:
    """The units `code_version(*packages)` hashes: `packages` + `BASE` + everything they import."""
    todo, seen = list(dict.fromkeys((*packages, *BASE))), set()
    while todo:
        unit = todo.pop()
        if unit in seen:
            continue
        seen.add(unit)
        for path in _unit_files(unit, package):
            todo.extend(_imported_units(path) - seen)
    return tuple(sorted(seen))


def _digest(files: list[Path], package: Path) -> str:
    digest = hashlib.sha256()
    for path in sorted(files):
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _version(packages: tuple[str, ...], package: Path) -> str:
    if not packages:
        files = [p for p in package.rglob("*") if p.suffix in _SUFFIXES and "__pycache__" not in p.parts]
    else:
        files = [f for unit in code_units(*packages, package=package) for f in _unit_files(unit, package)]
    return _digest(files, package)


def code_version(*packages: str, package: Path = _PACKAGE) -> str:
    """16-hex-digit hash of the ragrasp sources a stage depends on (all of ragrasp when none given).

    `packages` are top-level sub-packages or modules of ragrasp ("synthesis", "models", "cli").
    Memoised per process for the installed package (sources do not change under a running flow);
    another `package` folder (a copy under test) is hashed afresh on every call.
    """
    key = tuple(sorted(set(packages)))
    return _installed_version(key) if package == _PACKAGE else _version(key, package)


@lru_cache(maxsize=64)
def _installed_version(packages: tuple[str, ...]) -> str:
    return _version(packages, _PACKAGE)


# ------------------------------------------------------------------------------------------------
# file content, for cache keys of tasks that read files


_HASHES: dict[tuple, str] = {}


def _file_hash(path: Path) -> str:
    """sha256 of a file, memoised on (path, size, mtime, inode): an unchanged file is hashed once."""
    st = path.stat()
    memo = (str(path), st.st_size, st.st_mtime_ns, st.st_ino)
    if memo not in _HASHES:
        digest = hashlib.sha256()
        with path.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        _HASHES[memo] = digest.hexdigest()
    return _HASHES[memo]


def content_fingerprint(path: Path) -> str:
    """Hash of what a file (or every file of a folder, with relative names) contains; "missing" if absent.

    Keys cache entries on content, not path: a file edited in place gets a new key, a file moved or
    merely touched keeps its key. Hidden entries (temporary files of interrupted writes) are skipped.
    """
    path = Path(path)
    if path.is_file():
        return _file_hash(path)
    if not path.is_dir():
        return "missing"
    digest = hashlib.sha256()
    for sub in sorted(path.rglob("*")):
        rel = sub.relative_to(path)
        if sub.is_file() and not any(part.startswith(".") for part in rel.parts):
            digest.update(rel.as_posix().encode() + b"\0" + _file_hash(sub).encode())
    return digest.hexdigest()


def latest_mtime_ns(path: Path) -> int:
    """Newest modification time of a file, or of a folder and everything inside it."""
    path = Path(path)
    latest = path.stat().st_mtime_ns
    if path.is_dir():
        for sub in path.rglob("*"):
            try:
                latest = max(latest, sub.stat().st_mtime_ns)
            except FileNotFoundError:  # removed while walking
                continue
    return latest
