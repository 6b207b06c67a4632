"""Code versions of parts of the ragrasp sources, for cache keys and result provenance.

Prefect's TASK_SOURCE hashes only a task's own body; an edit to a library function it calls would
otherwise be served stale from the cache. Hashing *every* ragrasp file closes that gap but makes any
edit anywhere (a model layer, a benchmark) re-run 25-minute Stage 0 synthesis. So a version is
*scoped*: `code_version("synthesis", "sim")` hashes those sub-packages, the modules everything uses
(`BASE`), and every ragrasp module they import, found by reading their import statements module by
module (so a forgotten dependency cannot be served stale either, and importing one config module of
a package does not pull in the whole package). `code_version()` with no arguments hashes all
of ragrasp, as before.
"""

from __future__ import annotations

import ast
import hashlib
import os
import platform
import subprocess
from functools import lru_cache
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
_SUFFIXES = (".py", ".yaml", ".json")

#: Parts of ragrasp that every stage uses; always part of a scoped version. The profile YAML files
#: are not: a profile's values reach a task only as its inputs (config objects), which are part of
#: every cache key already, so a profile edit recomputes exactly the tasks whose settings it changes
#: (hashing the files made a comment in `gai.yaml` re-run Stage 0). No task loads a profile itself.
BASE: tuple[str, ...] = ("config", "errors", "atomic", "validation", "__init__")


def _unit_files(unit: str, package: Path) -> list[Path]:
    """Source files of one top-level unit of ragrasp: a sub-package folder or a module `unit.py`."""
    folder, module = package / unit, package / f"{unit}.py"
    if folder.is_dir():
        return [p for p in folder.rglob("*") if p.suffix in _SUFFIXES and "__pycache__" not in p.parts]
    if module.is_file():
        return [module]
    raise ValueError(f"code_version: ragrasp has no sub-package or module {unit!r} (looked in {package})")


def _imported_modules(path: Path) -> set[str]:
    """ragrasp modules a Python file imports (absolute imports, also ones inside functions). For
    ``from ragrasp.x import y`` both ``ragrasp.x`` and ``ragrasp.x.y`` are listed: y may be a submodule."""
    if path.suffix != ".py":
        return set()
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_bytes(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
    return {n for n in names if n == "ragrasp" or n.startswith("ragrasp.")}


def _module_files(name: str, package: Path) -> list[Path]:
    """The files importing module ``name`` executes: the ``__init__`` of every package on its path and
    the module itself (a trailing attribute name, e.g. a class, resolves to nothing)."""
    files, here = [], package
    for part in name.split(".")[1:]:
        here = here / part
        if here.is_dir():
            if (here / "__init__.py").is_file():
                files.append(here / "__init__.py")
        elif here.with_suffix(".py").is_file():
            files.append(here.with_suffix(".py"))
            break
        else:
            break
    return files


def _scope_files(packages: tuple[str, ...], package: Path) -> set[Path]:
    """The named units (whole) + `BASE` + every ragrasp module they import, followed module by module:
    importing ``ragrasp.gai.config`` pulls in that file (and ``gai/__init__.py``), not all of ``gai``."""
    files: set[Path] = set()
    todo = [f for unit in dict.fromkeys((*packages, *BASE)) for f in _unit_files(unit, package)]
    while todo:
        path = todo.pop()
        if path in files:
            continue
        files.add(path)
        for name in _imported_modules(path):
            todo.extend(f for f in _module_files(name, package) if f not in files)
    return files


def code_units(*packages: str, package: Path = _PACKAGE) -> tuple[str, ...]:
    """The top-level units (sub-packages / modules) `code_version(*packages)` hashes files of."""
    return tuple(sorted({p.relative_to(package).parts[0].removesuffix(".py") for p in _scope_files(packages, package)}))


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
        files = sorted(_scope_files(packages, package))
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


def git_head(root: str | os.PathLike, short: int | bool = False) -> tuple[str, bool] | None:
    """(HEAD commit, whether tracked files have uncommitted changes) of the checkout at ``root``, or None
    where git or the checkout is missing. ``short``: True for git's own abbreviation, n for n digits.
    One reader for every record that names the code it came from (run timings, test ledger, benchmarks)."""
    abbrev = [] if short is False else ["--short"] if short is True else [f"--short={short}"]

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()  # fmt: skip

    try:
        return git("rev-parse", *abbrev, "HEAD"), bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return None


# ------------------------------------------------------------------------------------------------
# the machine a run ran on


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``; `platform.processor()` elsewhere), e.g. 'AMD EPYC 7B13'."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _cpu_flags() -> list[str]:
    """The vector-ISA flags that decide which BLAS / torch kernels run (a subset of /proc/cpuinfo's)."""
    wanted = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_tile")
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                have = set(line.split(":", 1)[1].split())
                return [f for f in wanted if f in have]
    except OSError:
        pass
    return []


def _torch_build_setting(torch, key: str) -> str | None:
    """One ``KEY=value`` of torch's build settings, e.g. BLAS_INFO=mkl: torch links its BLAS statically, so
    threadpoolctl does not list it, yet its GEMM kernel choice (per CPU) decides the floats of every layer."""
    import re

    found = re.search(rf"\b{key}=([^,\s]+)", torch.__config__.show())
    return found.group(1) if found else None


def machine_provenance() -> dict:
    """What a figure's floats may depend on besides code and seeds (issue #34, item 5): CPU model and
    vector flags, the BLAS libraries numpy (and torch) loaded with their kernel ("architecture") and
    thread counts (threadpoolctl), torch's version, CPU capability (the ATen kernel it dispatches to)
    and thread counts. Two machines with different entries here may give different figures from the
    same code and seeds (BLAS kernels sum in different orders); a report carries this so a later
    machine can tell whether its figures are comparable. Imports numpy / torch / threadpoolctl lazily."""
    import numpy as np
    from threadpoolctl import threadpool_info

    out: dict = {"cpu_model": cpu_model(), "cpu_flags": _cpu_flags(), "machine": platform.machine(),
                 "cores": os.cpu_count(), "python": platform.python_version(), "numpy": np.__version__}  # fmt: skip
    try:
        import torch

        out["torch"] = {"version": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability(),
                        "num_threads": torch.get_num_threads(), "num_interop_threads": torch.get_num_interop_threads(),
                        "cuda": torch.version.cuda, "cuda_available": bool(torch.cuda.is_available()),
                        "blas": _torch_build_setting(torch, "BLAS_INFO")}  # fmt: skip
    except ImportError:  # pragma: no cover - torch is a dependency
        out["torch"] = None
    out["threadpools"] = [{k: info.get(k) for k in ("user_api", "internal_api", "version", "architecture", "num_threads",
                                                     "threading_layer")} | {"library": Path(info.get("filepath", "")).name}
                          for info in threadpool_info()]  # fmt: skip
    blas = [t for t in out["threadpools"] if t["user_api"] == "blas"]
    out["blas"] = ", ".join(f"{t['internal_api']} {t['version']} ({t['architecture']}, {t['num_threads']} threads)"
                            for t in blas) or "none loaded"  # fmt: skip
    out["env"] = {k: os.environ[k] for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                                             "OPENBLAS_CORETYPE", "MKL_CBWR", "MKL_ENABLE_INSTRUCTIONS",
                                             "ATEN_CPU_CAPABILITY") if k in os.environ}  # fmt: skip
    out["platform"] = f"{platform.system()} {platform.release()}"
    return out
