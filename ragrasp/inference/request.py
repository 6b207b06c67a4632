"""Checking the grasp request's values (-k, --type / --types, --tau, --seed, --table) before any work.

Why not argparse types: argparse reports a bad value as two lines (usage + error) and knows nothing
of the values' meaning (``float("nan")`` parses; ``--types 1,1`` is a list). Every value here arrives
as given (a CLI string, or a JSON number from a service) and is refused with one line naming the flag
and what was expected. Checks that need the run (are the types in its D^succ?) are `check_run_types`,
which reads only the run's ledger, so they too come before the model is loaded.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

from ragrasp.inference.errors import InputError

__all__ = ["MAX_K", "GraspRequest", "check_request", "finite_number", "check_run_types", "parse_k", "parse_seed", "parse_table", "parse_tau",
           "parse_type", "parse_types"]  # fmt: skip

MAX_K = 1000  # grasps per object: beyond this the candidate budget (k x 10) no longer fits a request
MAX_SEED = 2**32 - 1  # numpy's SeedSequence / torch manual_seed range shared by every sampler


@dataclass(frozen=True)
class GraspRequest:
    """What to compute. ``type_id``: one type for every grasp; ``types``: "all" or distinct type ids
    (grasps split evenly); neither: DAS when the run has a selector, else all the run's types.
    ``n_retr`` / ``fill`` / ``jitter`` / ``candidates_per_grasp``: Stage III's sampling settings; the
    defaults are `Stage3Config`'s, and `ragrasp grasp` replaces them with the run's own
    (`runs.stage3_settings`, `with_settings`) so a run is used the way it was evaluated."""

    k: int = 10
    type_id: int | None = None
    types: str | Sequence[int] | None = None
    candidates_per_grasp: int = 10  # Base's budget: 100 candidates for 10 kept
    n_retr: int = 10
    fill: str = "jitter"  # budget beyond the retrieved latents: jittered retrieved latents or random ones
    jitter: float = 0.25
    tau: float = 0.5
    seed: int = 0
    table_z: float | str | None = None  # tabletop height in the input frame [m] ("bottom": object's lowest point)
    verify: bool = False
    n_view_points: int = 4096
    settings_source: str = "Stage III defaults"

    def with_settings(self, settings) -> "GraspRequest":
        """This request sampling with a run's `runs.Stage3Settings`."""
        return replace(self, n_retr=settings.n_retr, fill=settings.fill, jitter=settings.jitter,
                       candidates_per_grasp=settings.candidates_per_grasp, settings_source=settings.source)  # fmt: skip


def _int(value, flag: str, what: str) -> int:
    if isinstance(value, bool):
        raise InputError(f"{flag} {value!r}: expected {what}")
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        if value.is_integer():
            return int(value)
        raise InputError(f"{flag} {value!r}: expected {what}")
    try:
        return int(str(value).strip())
    except ValueError:
        raise InputError(f"{flag} {value!r}: expected {what}") from None


def parse_k(value) -> int:
    k = _int(value, "-k", f"a whole number of grasps, 1-{MAX_K}")
    if not 1 <= k <= MAX_K:
        raise InputError(f"-k {value!r}: expected 1-{MAX_K} grasps")
    return k


def parse_seed(value) -> int:
    s = _int(value, "--seed", f"a whole number 0-{MAX_SEED}")
    if not 0 <= s <= MAX_SEED:
        raise InputError(f"--seed {value!r}: expected a whole number 0-{MAX_SEED}")
    return s


def finite_number(value, flag: str, expected: str = "a number") -> float:
    """``value`` (a CLI string or a JSON number) as a finite float, else one line naming the flag."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{flag} {value!r}: expected {expected}") from None
    if not math.isfinite(v):
        raise InputError(f"{flag} {value!r}: expected a finite value ({expected})")
    return v


def parse_tau(value) -> float:
    t = finite_number(value, "--tau", "a number >= 0, the DAS probability threshold, e.g. 0.5")
    if t < 0:
        raise InputError(f"--tau {value!r}: expected a finite number >= 0 (the DAS probability threshold, e.g. 0.5)")
    return t


def _type_ids() -> dict[int, str]:
    from ragrasp.dataset.schema import TYPE_NAMES  # lazily: the ragrasp.dataset package import is slow

    return TYPE_NAMES


def parse_type(value) -> int:
    TYPE_NAMES = _type_ids()
    t = _int(value, "--type", f"a grasp type id ({min(TYPE_NAMES)}-{max(TYPE_NAMES)})")
    if t not in TYPE_NAMES:
        raise InputError(f"--type {value!r}: expected a grasp type id {min(TYPE_NAMES)}-{max(TYPE_NAMES)}")
    return t


def parse_types(value) -> str | tuple[int, ...]:
    """'all' or distinct type ids ('1,2,5', or a list of ints)."""
    if isinstance(value, str) and value.strip().lower() == "all":
        return "all"
    TYPE_NAMES = _type_ids()
    items = [v.strip() for v in value.split(",")] if isinstance(value, str) else list(value)
    if not items or any(v == "" for v in items):
        raise InputError(f"--types {value!r}: expected 'all' or comma-separated grasp type ids, e.g. 1,2,5 "
                         "(no empty entries)")  # fmt: skip
    out = []
    for v in items:
        t = _int(v, "--types", "'all' or comma-separated grasp type ids")
        if t not in TYPE_NAMES:
            raise InputError(f"--types {value!r}: {t} is not a grasp type id {min(TYPE_NAMES)}-{max(TYPE_NAMES)}")
        if t in out:
            raise InputError(f"--types {value!r}: type {t} is listed twice; expected distinct type ids")
        out.append(t)
    return tuple(out)


def parse_table(value) -> float | str | None:
    """A tabletop height [m] in the input frame (after --up), or 'bottom' (the object's lowest point)."""
    if value is None:
        return None
    if isinstance(value, str) and value.strip().lower() == "bottom":
        return "bottom"
    return finite_number(value, "--table", "a height in metres or 'bottom'")


def check_request(k=10, type_id=None, types=None, tau=0.5, seed=0, table=None, verify: bool = False,
                  kind: str = "mesh") -> GraspRequest:  # fmt: skip
    """A `GraspRequest` from raw values (CLI strings or numbers), each checked; ``kind`` is the input's
    ('mesh' / 'cloud', from `inputs.input_kind`), for the checks that depend on it."""
    if type_id is not None and types is not None:
        raise InputError("--type and --types both given; expected one of them")
    req = GraspRequest(k=parse_k(k), type_id=None if type_id is None else parse_type(type_id),
                       types=None if types is None else parse_types(types), tau=parse_tau(tau), seed=parse_seed(seed),
                       table_z=parse_table(table), verify=bool(verify))  # fmt: skip
    if isinstance(req.types, tuple) and len(req.types) > req.k:
        raise InputError(f"--types {','.join(map(str, req.types))} with -k {req.k}: fewer grasps than types; expected "
                         f"-k >= {len(req.types)} (one grasp per type at least)")  # fmt: skip
    if req.verify and kind != "mesh":
        raise InputError("--verify needs the object's mesh (a captured cloud has no ground-truth shape)")
    return req


def check_run_types(req: GraspRequest, run_name: str, run_types: Sequence[int]) -> None:
    """Refuse types the run has no D^succ for (read from its ledger, before the model is loaded)."""
    known = sorted(int(t) for t in run_types)
    if req.type_id is not None and req.type_id not in known:
        raise InputError(f"--type {req.type_id}: the run {run_name} has D^succ for types {known} only")
    if isinstance(req.types, tuple):
        bad = [t for t in req.types if t not in known]
        if bad:
            raise InputError(f"--types {','.join(map(str, req.types))}: the run {run_name} has D^succ for types "
                             f"{known} only (not {bad})")  # fmt: skip
