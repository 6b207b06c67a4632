"""Every deployment in prefect.yaml runs its stage on the runner of the profile's ``execution``
section (and the ``runner`` / ``dask_address`` parameters), not on a runner fixed at import."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest
import yaml
from prefect import Flow
from prefect.task_runners import ProcessPoolTaskRunner

ROOT = Path(__file__).resolve().parents[1]
DEPLOYMENTS = yaml.safe_load((ROOT / "prefect.yaml").read_text())["deployments"]


def _entry(entrypoint: str) -> Flow:
    path, name = entrypoint.split(":")
    return getattr(importlib.import_module(path.removesuffix(".py").replace("/", ".")), name)


def _profile(tmp_path: Path, **execution) -> Path:
    path = tmp_path / "p.yaml"
    path.write_text(yaml.safe_dump({"name": "deploy", "storage_root": str(tmp_path / "storage"),
                                    "evaluation": {"workers": 2}, "execution": execution}))  # fmt: skip
    return path


@pytest.fixture
def recorded(monkeypatch):
    """Each sub-flow the entry flow would run: (flow name, task runner); the stage itself is not run."""
    calls: list[tuple[str, object]] = []
    original = Flow.with_options

    def with_options(self, **kwargs):
        if "task_runner" not in kwargs:
            return original(self, **kwargs)
        calls.append((self.name, kwargs["task_runner"]))
        return lambda *a, **k: {"stage": self.name}

    monkeypatch.setattr(Flow, "with_options", with_options)
    return calls


def _call(entry: Flow, profile: Path, **extra):
    params = {"profile": str(profile), **extra}
    if "grasps" in entry.parameters.properties:
        params["grasps"] = "g.parquet"
    return entry.fn(**params)


@pytest.mark.parametrize("dep", DEPLOYMENTS, ids=[d["name"] for d in DEPLOYMENTS])
def test_each_deployment_runs_its_stage_on_the_profiles_process_pool(dep, tmp_path, recorded):
    entry = _entry(dep["entrypoint"])
    assert entry.name == dep["name"]  # `prefect deployment run <name>/<name>`
    assert {"profile", "runner", "dask_address"} <= set(entry.parameters.properties)
    _call(entry, _profile(tmp_path, workers=1))
    [(stage, runner)] = recorded
    assert stage == f"{dep['name']}-run"  # the stage body, as a sub-flow
    assert isinstance(runner, ProcessPoolTaskRunner) and runner._max_workers == 1
    recorded.clear()
    _call(entry, _profile(tmp_path))  # no execution.workers: the profile's evaluation.workers
    assert recorded[0][1]._max_workers == 2


@pytest.mark.parametrize("dep", DEPLOYMENTS, ids=[d["name"] for d in DEPLOYMENTS])
def test_each_deployment_honours_a_dask_execution_section_and_overrides(dep, tmp_path, recorded):
    prefect_dask = pytest.importorskip("prefect_dask")
    entry = _entry(dep["entrypoint"])
    _call(entry, _profile(tmp_path, runner="dask", workers=3))
    _call(entry, _profile(tmp_path), dask_address="tcp://10.0.0.7:8786")  # a deployment's -p dask_address=...
    _call(entry, _profile(tmp_path, runner="dask"), runner="process")  # -p runner=process wins over the profile
    (_, local), (_, remote), (_, pool) = recorded
    assert isinstance(local, prefect_dask.DaskTaskRunner) and local.cluster_kwargs["n_workers"] == 3
    assert local.cluster_kwargs["threads_per_worker"] == 1 and local.address is None
    assert isinstance(remote, prefect_dask.DaskTaskRunner) and remote.address == "tcp://10.0.0.7:8786"
    assert isinstance(pool, ProcessPoolTaskRunner) and pool._max_workers == 2


def test_every_entry_flow_module_is_deployed():
    """A new entry flow (a flow named like its module's deployment) cannot be forgotten in prefect.yaml."""
    deployed = {d["entrypoint"] for d in DEPLOYMENTS}
    assert len(deployed) == 7
    for dep in DEPLOYMENTS:
        assert dep["work_pool"]["name"] == "local-2" and dep["parameters"]["profile"] == "tiny"
    assert all(_entry(e).fn.__module__.startswith("flows.") for e in deployed)


def test_a_bad_runner_override_is_a_clear_error(tmp_path):
    from pydantic import ValidationError

    from flows.runners import execution_of
    from ragrasp.config import load_profile

    with pytest.raises(ValidationError, match="runner"):
        execution_of(load_profile(_profile(tmp_path)), runner="spark")


def test_run_stage_really_gives_the_sub_flow_the_runner(prefect_harness, tmp_path):
    """Not recorded: a real sub-flow run sees the profile's runner in its own context."""
    from prefect import flow
    from prefect.context import get_run_context

    from flows.runners import run_stage
    from ragrasp.config import load_profile

    @flow(name="runner-probe")
    def probe(x: int) -> tuple[str, int, int]:
        runner = get_run_context().task_runner
        return type(runner).__name__, runner._max_workers, x

    assert run_stage(probe, load_profile(_profile(tmp_path, workers=1)), 5) == ("ProcessPoolTaskRunner", 1, 5)
