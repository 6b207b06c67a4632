"""The one shape of a stage's two entry points: its deployment ``@flow`` and its ``python -m flows.X`` command.

Why one helper: every stage module had the same two pieces written out by hand -- a thin deployment
flow (the stage flow's parameters plus ``runner`` / ``dask_address``, loading the profile and
running the stage as a sub-flow on the profile's task runner: `flows.runners.run_stage`) and an
argparse ``__main__`` (``--profile``, the stage's options, ``--runner`` / ``--dask-address``, a bad
profile refused with one line before Prefect starts: `flows.api.start`). Seven copies drifted (help
texts, which profiles were checked first); here both are derived from the stage flow's signature.

- `entry_flow(stage_flow, name)`: the deployment flow. Its parameters are the stage flow's, then
  ``runner`` and ``dask_address`` (so ``prefect deployment run NAME/NAME -p profile=demo -p
  runner=dask`` validates them like any flow's); a stage flow must have a ``profile`` parameter.
- `run_cli(description, entries, argv)`: the command line. A parameter ``x`` without a default is a
  required ``--x``; a bool defaulting to True is ``--no-x``; every other one is ``--x`` with its
  default (``out_dir`` -> ``--out-dir``). With several entries (``{"stage1": ..., "stage3": ...}``)
  the first argument picks one, and only that entry's parameters are passed on.
"""

from __future__ import annotations

import argparse
import inspect
from collections.abc import Callable, Mapping
from typing import Any

from prefect import Flow, flow

from flows.api import start
from flows.runners import add_runner_args, run_stage

__all__ = ["entry_flow", "run_cli"]

_RUNNER_PARAMS = (
    inspect.Parameter("runner", inspect.Parameter.POSITIONAL_OR_KEYWORD, default=None, annotation=str | None),
    inspect.Parameter("dask_address", inspect.Parameter.POSITIONAL_OR_KEYWORD, default=None, annotation=str | None),
)


def entry_flow(stage_flow: Flow, name: str) -> Flow:
    """The deployment flow ``name`` of ``stage_flow`` (whose own name is ``name + '-run'``): it loads the
    profile and runs the stage as a sub-flow on that profile's task runner (or ``runner`` /
    ``dask_address``: a ``@flow`` decorator cannot read the profile, so the choice happens in the run)."""
    stage_sig = inspect.signature(stage_flow.fn, eval_str=True)
    if "profile" not in stage_sig.parameters:
        raise TypeError(f"{stage_flow.name}: a stage flow needs a 'profile' parameter")
    sig = stage_sig.replace(parameters=[*stage_sig.parameters.values(), *_RUNNER_PARAMS],
                            return_annotation=stage_sig.return_annotation)  # fmt: skip

    def entry(*args: Any, **kwargs: Any) -> Any:
        from ragrasp.config import load_profile

        bound = sig.bind(*args, **kwargs)
        bound.apply_defaults()
        given = dict(bound.arguments)
        runner, dask_address = given.pop("runner"), given.pop("dask_address")
        return run_stage(stage_flow, load_profile(given["profile"]), runner=runner, dask_address=dask_address,
                         **given)  # fmt: skip

    entry.__signature__ = sig  # type: ignore[attr-defined]
    entry.__annotations__ = {p.name: p.annotation for p in sig.parameters.values()} | {"return": sig.return_annotation}
    entry.__name__ = entry.__qualname__ = name.replace("-", "_")
    entry.__doc__ = (f"Deployment entry: `{stage_flow.name}` as a sub-flow on the profile's execution runner "
                     "(``runner`` / ``dask_address`` override it).")  # fmt: skip
    return flow(name=name, log_prints=True)(entry)


def _option(name: str) -> str:
    return "--" + name.replace("_", "-")


def _add_params(ap: argparse.ArgumentParser, params: Mapping[str, inspect.Parameter], helps: Mapping[str, str]) -> None:
    for name, p in params.items():
        if name in ("runner", "dask_address"):
            continue
        help_ = helps.get(name)
        if p.default is inspect.Parameter.empty:
            ap.add_argument(_option(name), dest=name, required=True, help=help_)
        elif p.default is True:
            ap.add_argument(_option("no_" + name), dest=name, action="store_false", help=help_)
        else:
            ap.add_argument(_option(name), dest=name, default=p.default, help=help_)


def run_cli(description: str, entries: Flow | Mapping[str, Flow], argv: list[str] | None = None, *,
            prog: str, profiles: tuple[str, ...] = ("profile",), helps: Mapping[str, str] | None = None,
            extra: Callable[[argparse.ArgumentParser], None] | None = None) -> tuple[argparse.Namespace, Any]:  # fmt: skip
    """Parse ``argv`` for ``entries`` (one entry flow, or a choice of them by name), check the profiles
    named by the ``profiles`` parameters (`flows.api.start`: one line and exit 2 for a bad one, then the
    API), run the entry and return (the parsed arguments, its result). ``extra`` adds options that are
    the command's own (not flow parameters), e.g. an output file."""
    choices = dict(entries) if isinstance(entries, Mapping) else None
    ap = argparse.ArgumentParser(description=description)
    if choices is not None:
        ap.add_argument("stage", choices=tuple(choices))
    params: dict[str, inspect.Parameter] = {}
    for entry in (choices or {"": entries}).values():
        for name, p in inspect.signature(entry.fn).parameters.items():
            params.setdefault(name, p)
    _add_params(ap, params, helps or {})
    add_runner_args(ap)
    if extra is not None:
        extra(ap)
    a = ap.parse_args(argv)
    entry = choices[a.stage] if choices is not None else entries
    start(prog, *(getattr(a, name, None) for name in profiles))
    own = inspect.signature(entry.fn).parameters
    return a, entry(**{name: getattr(a, name) for name in own})
