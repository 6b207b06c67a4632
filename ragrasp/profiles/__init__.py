"""The built-in run profiles as YAML data files (the `*.yaml` of this folder), and where a `--profile` value points.

Owns: the data files, and `find_profile`, the one rule for what `--profile X` means: a *name* is a file
of this folder and nothing else (no '/', no '..': `--profile ../../prefect` must not read the project's
`prefect.yaml`); a *path* is an existing ``.yaml`` file. Kept free of heavy imports (no pydantic, yaml,
numpy) so `ragrasp` can check the value before it loads anything; every key is validated later by
`ragrasp.config.Profile`.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ragrasp.errors import ConfigError

__all__ = ["ProfileSource", "builtin_profiles", "find_profile", "profile_help"]

#: A built-in profile name: one plain file name of this folder (no separators, no leading dot).
_BUILTIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
_SUFFIXES = (".yaml", ".yml")


@dataclass(frozen=True)
class ProfileSource:
    """Where a profile's YAML comes from: ``builtin`` names one of this folder's files."""

    label: str  # how messages name it: "profile 'tiny'" or the path
    builtin: bool
    path: Path

    def read_text(self) -> str:
        return self.path.read_text()


def builtin_profiles() -> list[str]:
    """Names of the YAML files in this folder."""
    return sorted(p.name.removesuffix(".yaml") for p in resources.files(__name__).iterdir() if p.name.endswith(".yaml"))


def profile_help() -> str:
    """`--profile`'s help text, naming the profiles this folder holds (a typed list went stale: it named
    4 of 6)."""
    return f"built-in profile name ({', '.join(builtin_profiles())}) or a path to a .yaml file"


def _looks_like_path(value: str) -> bool:
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return any(s in value for s in seps) or value.startswith(".") or value.endswith(_SUFFIXES)


def find_profile(value: str | os.PathLike) -> ProfileSource:
    """Resolve a `--profile` value; a ConfigError (one line, the value and what was expected) otherwise."""
    text = os.fspath(value)
    if not text:
        raise ConfigError(f"--profile '': expected a built-in profile name {builtin_profiles()} or a path to a .yaml file")
    if not _looks_like_path(text):
        res = resources.files(__name__) / f"{text}.yaml"
        if not _BUILTIN_NAME.fullmatch(text) or not res.is_file():
            raise ConfigError(f"unknown profile {text!r}; built-in profiles: {builtin_profiles()} "
                              "(or pass a path to a .yaml file)")  # fmt: skip
        return ProfileSource(f"profile '{text}'", True, Path(str(res)))
    path = Path(text)
    if path.suffix not in _SUFFIXES:
        raise ConfigError(f"--profile {text!r}: not a built-in profile name (names have no '/' or leading '.'; "
                          f"built-in: {builtin_profiles()}) and not a .yaml file path")  # fmt: skip
    if path.is_dir():
        raise ConfigError(f"--profile {text}: is a directory; expected a .yaml profile file")
    if not path.is_file():
        hint = f"; did you mean the built-in profile '{path.stem}'?" if path.stem in builtin_profiles() else ""
        raise ConfigError(f"--profile {text}: no such profile file{hint} (built-in profiles: {builtin_profiles()})")
    return ProfileSource(str(path), False, path)
