"""The Prefect API a flow entry point runs against, started before any flow runs.

Why: with no ``PREFECT_API_URL``, Prefect starts a temporary server on the first flow call and waits
``PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS`` (20 s by default) for it to answer. On a busy
machine (load ≈ 5 on 2 cores) a fresh server needs longer and `python -m flows.full_pipeline` failed
before doing anything. `ensure_api` starts that server up front, in the calling thread, with a
longer wait (public settings only); the flow then reuses it (Prefect keeps one temporary server per
process). With ``PREFECT_API_URL`` set (`scripts/pipeline.sh`, `wt pipeline`, a worker) it only
checks that the server answers.
"""

from __future__ import annotations

__all__ = ["STARTUP_TIMEOUT_S", "ensure_api", "start"]

#: Seconds to wait for the temporary server (a fresh database took 276 s at load 12 on 2 cores; its
#: migrations run at start-up); a larger value already set by the user is kept.
STARTUP_TIMEOUT_S = 600


def ensure_api(timeout_s: int = STARTUP_TIMEOUT_S) -> str:
    """Make sure a Prefect API answers; return its URL (``temporary server`` when Prefect started one).

    Raises RuntimeError naming the URL when a configured server does not answer.
    """
    from prefect import get_client
    from prefect.settings import (
        PREFECT_API_URL,
        PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS,
        temporary_settings,
    )

    url = PREFECT_API_URL.value()
    wait = max(int(PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS.value()), int(timeout_s))
    with temporary_settings(updates={PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS: wait}):
        with get_client(sync_client=True) as client:  # no API URL: starts the temporary server here
            err = client.api_healthcheck()
            where = str(client.api_url)
    if err is not None:
        raise RuntimeError(f"Prefect API at {where} does not answer ({err}); start it with "
                           "`bash scripts/prefect_local.sh server` or unset PREFECT_API_URL")  # fmt: skip
    return url or f"temporary server {where}"


def start(prog: str, *profiles: str | None) -> None:
    """What every ``python -m flows.*`` entry point does before its flow: each named profile is loaded
    and its object sources' optional packages are checked (a bad profile or a missing package is one
    line on stderr and exit 2, before Prefect starts), then `ensure_api`."""
    import sys

    from ragrasp.config import load_profile
    from ragrasp.errors import AssetNotFoundError, ConfigError, one_line
    from ragrasp.objects.packages import check_installed

    for name in profiles:
        if name is None:
            continue
        try:
            check_installed(load_profile(name).objects)
        except (ConfigError, AssetNotFoundError) as exc:
            print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
            raise SystemExit(2) from None
    print(f"Prefect API: {ensure_api()}")
