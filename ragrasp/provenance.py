"""Code version of the installed ragrasp sources, for cache keys and result provenance.

Prefect's TASK_SOURCE hashes only a task's own body; an edit to a library function it calls would
otherwise be served stale from the cache. Hashing every ragrasp/*.py and profile file closes that gap.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


@lru_cache(maxsize=1)
def code_version() -> str:
    digest = hashlib.sha256()
    for path in sorted(_PACKAGE.rglob("*")):
        if path.suffix in (".py", ".yaml", ".json") and "__pycache__" not in path.parts:
            digest.update(path.relative_to(_PACKAGE).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]
