"""Turning pydantic validation errors into one clear ConfigError.

Profiles are hand-written YAML; a misspelt key must fail loudly and say which keys exist.
"""

from __future__ import annotations

from typing import Any, TypeVar

from pydantic import BaseModel, ValidationError

from ragrasp.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


def validate_config(model: type[M], data: Any, what: str) -> M:
    """`model.model_validate(data)`, raising ConfigError('<what>: unknown key ...; allowed keys ...')."""
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"invalid {what}: " + "; ".join(_describe(model, e) for e in exc.errors())) from None


def _describe(model: type[BaseModel], err: dict) -> str:
    loc = [str(x) for x in err["loc"]]
    where = ".".join(loc) or "<root>"
    if err["type"] == "extra_forbidden":
        return f"unknown key {where!r}; allowed keys here: {sorted(_fields_at(model, loc[:-1]))}"
    return f"{where}: {err['msg']}"


def _fields_at(model: type[BaseModel], path: list[str]) -> list[str]:
    """Field names of the (nested) model at `path`, for the 'allowed keys' hint."""
    current: Any = model
    for name in path:
        field = getattr(current, "model_fields", {}).get(name)
        if field is None or not isinstance(field.annotation, type) or not issubclass(field.annotation, BaseModel):
            return list(getattr(current, "model_fields", {}))
        current = field.annotation
    return list(current.model_fields)


def deep_merge(base: dict, extra: dict) -> dict:
    """`base` with `extra` merged in, recursively for nested dicts (profile / preset overrides)."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = deep_merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out
