"""Config plumbing shared by every config class: clear validation errors and one version hash.

Profiles are hand-written YAML; a misspelt key must fail loudly and say which keys exist
(`validate_config`). Every config that keys a cache or a checkpoint hashes itself the same way
(`Versioned.version_hash` = `config_hash` of its JSON form), defined here once so two configs can
never disagree on what "the same settings" means. Imports only pydantic and `ragrasp.errors`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import typing
from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from ragrasp.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


def config_hash(payload: Any) -> str:
    """16 hex digits of sha256 over the canonical JSON (sorted keys) of a JSON-able payload."""
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


class Versioned:
    """Mixin: `version_hash()` for a pydantic model (its JSON dump) or a dataclass (`asdict`).

    The hash keys caches, resumes and checkpoints, so it covers every field; a subclass that must
    hash something else overrides `hash_payload`, never `version_hash`.
    """

    def hash_payload(self) -> Any:
        if isinstance(self, BaseModel):
            return self.model_dump(mode="json")
        if dataclasses.is_dataclass(self):
            return dataclasses.asdict(self)
        raise TypeError(f"{type(self).__name__}: Versioned needs a pydantic model or a dataclass")

    def version_hash(self) -> str:
        """Stable short hash of every setting (cache keys, checkpoint provenance)."""
        return config_hash(self.hash_payload())


def validate_config(model: type[M], data: Any, what: str) -> M:
    """`model.model_validate(data)`, raising ConfigError('<what>: unknown key ...; allowed keys ...')."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"invalid {what}: " + "; ".join(_describe(model, e) for e in exc.errors())) from None


def _describe(model: type[BaseModel], err: dict) -> str:
    loc = [str(x) for x in err["loc"]]
    where = ".".join(loc) or "<root>"
    if err["type"] in ("extra_forbidden", "unexpected_keyword_argument"):  # models / dataclasses
        return f"unknown key {where!r}; allowed keys here: {sorted(_fields_at(model, loc[:-1]))}"
    return f"{where}: {err['msg']}"


def _fields_at(model: type[BaseModel], path: list[str]) -> list[str]:
    """Field names of the (nested) model at `path`, for the 'allowed keys' hint."""
    current: Any = model
    for name in path:
        field = _field_types(current).get(name)
        if not (isinstance(field, type) and (issubclass(field, BaseModel) or dataclasses.is_dataclass(field))):
            return list(_field_types(current))
        current = field
    return list(_field_types(current))


def _field_types(cls: Any) -> dict[str, Any]:
    """Field name -> annotation of a pydantic model or a (pydantic-validated) dataclass."""
    if isinstance(cls, type) and issubclass(cls, BaseModel):
        return {k: f.annotation for k, f in cls.model_fields.items()}
    if dataclasses.is_dataclass(cls):
        hints = typing.get_type_hints(cls)
        return {f.name: hints.get(f.name) for f in dataclasses.fields(cls)}
    return {}


def deep_merge(base: dict, extra: dict) -> dict:
    """`base` with `extra` merged in, recursively for nested dicts (profile / preset overrides)."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
