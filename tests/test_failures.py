"""Failure handling of the cached task layer: stale locks of killed runs, cache hits whose outputs
were deleted or edited, content-keyed file inputs, and kill -9 + resume of a real pipeline run."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from prefect import flow, task
from prefect.task_runners import ThreadPoolTaskRunner


from tasks.common import cached_options, with_storage
from tasks.locks import PREFECT_TESTED, PRIVATE_HOOKS, ProcessLockManager, _boot_id, _start_ticks

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------------
# locks


def _write_lock(directory: Path, key: str, **info) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{key}.lock"
    path.write_text(json.dumps({"holder": "old-holder", "expiration": None, **info}))
    return path


def _dead_pid() -> int:
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_lock_of_a_killed_holder_is_broken(tmp_path):
    locks = tmp_path / "locks"
    _write_lock(locks, "k", host=socket.gethostname(), boot=_boot_id(), pid=_dead_pid(), start="1")
    mgr = ProcessLockManager(locks)
    t0 = time.monotonic()
    assert mgr.acquire_lock("k", "new-holder", acquire_timeout=5)
    assert time.monotonic() - t0 < 1.0 and mgr.is_lock_holder("k", "new-holder")
    info = json.loads((locks / "k.lock").read_text())
    assert info["pid"] == os.getpid() and info["start"] == _start_ticks(os.getpid())
    mgr.release_lock("k", "new-holder")
    assert not (locks / "k.lock").exists()


def test_lock_of_a_running_holder_is_respected_until_it_dies(tmp_path):
    locks = tmp_path / "locks"
    holder = subprocess.Popen(["sleep", "60"])
    try:
        _write_lock(locks, "k", host=socket.gethostname(), boot=_boot_id(), pid=holder.pid,
                    start=_start_ticks(holder.pid))  # fmt: skip
        mgr = ProcessLockManager(locks)
        assert not mgr.acquire_lock("k", "new-holder", acquire_timeout=0.3)
    finally:
        holder.kill()
        holder.wait()
    assert ProcessLockManager(locks).acquire_lock("k", "new-holder", acquire_timeout=5)


def test_reused_pid_and_other_boot_are_stale_other_hosts_are_not(tmp_path):
    locks, me = tmp_path / "locks", os.getpid()
    host = socket.gethostname()
    _write_lock(locks, "reused", host=host, boot=_boot_id(), pid=me, start="0")  # same pid, other process
    _write_lock(locks, "reboot", host=host, boot="another-boot", pid=me, start=_start_ticks(me))
    _write_lock(locks, "remote", host=host + "-elsewhere", boot="x", pid=_dead_pid(), start="1")
    _write_lock(locks, "prefect", expiration=None)  # a plain Prefect lock: no holder we can check
    old = _write_lock(locks, "old-prefect", expiration=None)
    os.utime(old, (time.time() - 7 * 3600,) * 2)  # an abandoned lock from before PIDs were recorded
    mgr = ProcessLockManager(locks)
    assert not mgr.is_locked("reused") and not mgr.is_locked("reboot") and not mgr.is_locked("old-prefect")
    assert mgr.is_locked("remote") and mgr.is_locked("prefect")


def test_lock_expiry_written_by_us_is_read_back_by_prefect_and_expires(tmp_path):
    """The lock file's expiration (stdlib datetime, ISO text) is parsed by Prefect's own reader, and a
    lock past it is free: a format Prefect could not read would raise or never expire."""
    locks = tmp_path / "locks"
    mgr = ProcessLockManager(locks)
    assert mgr.acquire_lock("k", "me", hold_timeout=0.2)
    info = ProcessLockManager(locks)._get_lock_info("k", use_cache=False)
    assert info["expiration"] is not None and info["expiration"].tzinfo is not None
    time.sleep(0.3)
    other = ProcessLockManager(locks)
    assert other.acquire_lock("k", "someone-else", acquire_timeout=0.5) and other.is_lock_holder("k", "someone-else")


def test_the_prefect_internals_the_lock_manager_overrides_are_the_tested_release(tmp_path):
    """tasks.locks overrides private helpers of Prefect's FileSystemLockManager; on another Prefect
    release they may change meaning silently. This fails first, naming the module to re-check."""
    import prefect
    from prefect.locking.filesystem import FileSystemLockManager

    assert prefect.__version__ == PREFECT_TESTED, (
        f"Prefect {prefect.__version__} is installed, tasks/locks.py was checked against {PREFECT_TESTED}: "
        "re-read FileSystemLockManager's private helpers, then update PREFECT_TESTED")
    plain = FileSystemLockManager(tmp_path)
    assert all(hasattr(plain, name) for name in PRIVATE_HOOKS), [n for n in PRIVATE_HOOKS if not hasattr(plain, n)]


# ------------------------------------------------------------------------------------------------
# cache hits check their outputs; file inputs are keyed on content


@task(name="write-text")
def write_text(text: str, out_path: Path) -> Path:
    with open(out_path.parent / "calls.log", "a") as log:
        log.write(f"write {text}\n")
    out_path.write_text(text)
    return out_path


def _dir_written(p: dict) -> list[Path]:
    return [p["out_dir"]]


@task(name="fill-dir")
def fill_dir(n: int, out_dir: Path) -> int:
    """Returns no path: its output folder is declared through `outputs=`."""
    with open(out_dir.parent / "calls.log", "a") as log:
        log.write(f"fill {n}\n")
    out_dir.mkdir(exist_ok=True)
    for k in range(n):
        (out_dir / f"{k}.txt").write_text(str(k))
    return n


@task(name="count-lines")
def count_lines(src: Path, tag: str) -> int:
    with open(src.parent / "calls.log", "a") as log:
        log.write(f"count {tag}\n")
    return len(src.read_text().splitlines())


def _calls(tmp_path: Path) -> list[str]:
    log = tmp_path / "calls.log"
    return log.read_text().splitlines() if log.exists() else []


def test_cache_hit_with_missing_or_changed_output_recomputes(prefect_harness, tmp_path):
    store = tmp_path / "storage"
    wt = with_storage(write_text.with_options(**cached_options(code=("atomic",))), store)
    fd = with_storage(fill_dir.with_options(**cached_options(code=("atomic",), outputs=_dir_written)), store)

    @flow(task_runner=ThreadPoolTaskRunner(max_workers=1))
    def run() -> tuple[Path, int]:
        return wt("hello", tmp_path / "out.txt"), fd(3, tmp_path / "d")

    assert run() == (tmp_path / "out.txt", 3) and _calls(tmp_path) == ["write hello", "fill 3"]
    run()
    assert len(_calls(tmp_path)) == 2  # both cached
    (tmp_path / "out.txt").unlink()  # deleted returned file
    (tmp_path / "d" / "1.txt").unlink()  # part of a declared output folder
    run()
    assert _calls(tmp_path)[2:] == ["write hello", "fill 3"] and (tmp_path / "out.txt").read_text() == "hello"
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["0.txt", "1.txt", "2.txt"]
    time.sleep(0.01)
    (tmp_path / "out.txt").write_text("edited by hand")  # changed returned file
    run()
    assert _calls(tmp_path)[4:] == ["write hello"] and (tmp_path / "out.txt").read_text() == "hello"
    run()
    assert len(_calls(tmp_path)) == 5  # valid again: cached


def test_file_inputs_are_keyed_on_content_not_path(prefect_harness, tmp_path):
    store = tmp_path / "storage"
    cl = with_storage(count_lines.with_options(**cached_options(code=("atomic",), reads=("src",))), store)
    src = tmp_path / "grasps.txt"
    src.write_text("a\nb\n")

    @flow
    def run(path: Path) -> int:
        return cl(path, "t")

    assert run(src) == 2 and run(src) == 2 and _calls(tmp_path) == ["count t"]
    src.write_text("a\nb\nc\n")  # edited in place: same path, new content
    assert run(src) == 3 and len(_calls(tmp_path)) == 2
    os.utime(src, ns=(time.time_ns(), time.time_ns() + 10**9))  # touched only: same content, still cached
    assert run(src) == 3 and len(_calls(tmp_path)) == 2


# ------------------------------------------------------------------------------------------------
# a changed dataset gets a fresh training folder instead of "trained on other data" forever


@pytest.mark.slow
def test_changed_dataset_does_not_block_training(tmp_path, torch_one_thread):
    from ragrasp.models.checkpoints import load_checkpoint
    from ragrasp.models.data import training_cache_key
    from ragrasp.models.train_config import TrainConfig
    from ragrasp.testing.fixtures import synthetic_fixture
    from tasks.inputs import TrainData
    from tasks.learning import train

    tiny = dict(batch_size=8, n_points=64, val_every=2, val_batches=1, ckpt_every=2, max_iter=2,
                model={"flow_layers": 2, "flow_K": 4, "flow_hidden": 16, "head_hidden": 16, "type_dim": 8,
                       "encoder": {"out_dim": 16, "n_centres": (8, 4), "k_neighbours": (8, 4), "sa1_widths": (16,),
                                   "sa2_widths": (16,), "global_widths": (16,)}})  # fmt: skip
    cfg = TrainConfig.preset_config("tiny", **tiny)
    ckpts = []
    for n_grasps in (4, 5):  # the dataset changes between the two runs
        ds, pc = tmp_path / f"ds{n_grasps}", tmp_path / f"pc{n_grasps}"
        scenes = synthetic_fixture(ds, pc, n_objects=3, grasps_per_type=n_grasps, n_views=2, n_points_view=128)
        key = training_cache_key(cfg, ds, scenes)
        data = TrainData(data_key=key, dataset_root=ds, pointcloud_root=pc, train_scenes=scenes, val_scenes=scenes[:1])
        ckpts.append(train.fn(cfg, data, tmp_path / "models" / "nflow"))
    assert ckpts[0].parent != ckpts[1].parent and ckpts[0].parent.parent == ckpts[1].parent.parent
    assert all(load_checkpoint(c)["step"] == 2 for c in ckpts)


# ------------------------------------------------------------------------------------------------
# kill -9 mid-stage, then resume: finishes by itself, outputs identical to a clean run


EVAL_PROFILE = """name: killrun
storage_root: {root}
objects: {{source: procedural, n_objects: 2, seed: 0, kinds: [box, cylinder], scales: [0.06]}}
builtin_grasps: {{per_scene: 3, seed: 0}}
evaluation: {{workers: 1, grasps_per_task: 1}}
"""


def _start_evaluation(root: Path, grasps: Path, log: Path) -> subprocess.Popen:
    """`python -m flows.evaluate` (6 one-grasp chunks over a 2-process pool) in its own process group."""
    from prefect.settings import PREFECT_API_URL

    env = {**os.environ, "PREFECT_API_URL": PREFECT_API_URL.value(), "OMP_NUM_THREADS": "1",
           "PYTHONPATH": str(ROOT)}  # fmt: skip
    cmd = [sys.executable, "-m", "flows.evaluate", "--grasps", str(grasps), "--profile", str(root / "profile.yaml"),
           "--out-dir", str(root / "out")]  # fmt: skip
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=log.open("ab"), stderr=subprocess.STDOUT,
                            start_new_session=True)  # fmt: skip


def _records(root: Path) -> int:
    d = root / "prefect-results"
    return len(list(d.iterdir())) if d.is_dir() else 0


def _locks(root: Path) -> list[Path]:
    d = root / "prefect-locks"
    return list(d.glob("*.lock")) if d.is_dir() else []


def _kill_when(proc: subprocess.Popen, ready, timeout: float = 90.0) -> None:
    """SIGKILL the run's whole process group (flow + pool workers) once `ready()`; fail if it ends first."""
    t0 = time.monotonic()
    while not ready():
        assert proc.poll() is None, "the run ended before the kill point"
        assert time.monotonic() - t0 < timeout, "kill point not reached"
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _finish(proc: subprocess.Popen, log: Path, timeout: float = 120.0) -> None:
    try:
        rc = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        pytest.fail(f"resumed run hung (> {timeout} s); log:\n{log.read_text()[-3000:]}")
    assert rc == 0, log.read_text()[-3000:]


def _outputs(root: Path) -> str:
    """The run's outputs as canonical JSON (NaN-safe, independent of the root folder)."""
    results = pq.read_table(root / "out" / "results.parquet")
    chunks = sorted((root / "out" / "chunks").iterdir())
    meta = {k.decode(): v.decode() for k, v in (results.schema.metadata or {}).items()}
    out = {"results": [results.to_pylist(), meta],
           "chunks": [[p.name, pq.read_table(p).to_pylist()] for p in chunks]}  # fmt: skip
    return json.dumps(out, sort_keys=True, default=str).replace(str(root), "<root>")


@pytest.mark.slow
def test_kill_9_mid_stage_then_resume_matches_a_clean_run(prefect_harness, tmp_path):
    from ragrasp.cli import main

    clean_root, killed_root = tmp_path / "clean", tmp_path / "killed"
    for root in (clean_root, killed_root):
        root.mkdir()
        (root / "profile.yaml").write_text(EVAL_PROFILE.format(root=root))
    grasps, log = tmp_path / "grasps.parquet", tmp_path / "runs.log"
    assert main(["heuristic-grasps", "--profile", str(clean_root / "profile.yaml"), "-o", str(grasps)]) in (0, None)
    chunk_dir = killed_root / "out" / "chunks"

    # kill 1: while the first chunks run (their locks taken, nothing cached yet)
    _kill_when(_start_evaluation(killed_root, grasps, log), lambda: bool(_locks(killed_root)))
    assert _locks(killed_root), "the kill left no lock behind: the test would not test stale locks"
    # kill 2: mid-stage, with some chunks cached and another in flight holding its lock
    done = _records(killed_root)
    _kill_when(_start_evaluation(killed_root, grasps, log),
               lambda: _records(killed_root) >= done + 2 and bool(_locks(killed_root)))  # fmt: skip
    assert _locks(killed_root) and 0 < len(list(chunk_dir.glob("*.parquet"))) < 6
    _finish(_start_evaluation(killed_root, grasps, log), log)  # resumes by itself, no hand-deleted locks
    assert not _locks(killed_root) and "breaking lock" in log.read_text()

    from flows.evaluate import evaluate  # the clean run, in this process (saves a process start)

    evaluate.with_options(task_runner=ThreadPoolTaskRunner(max_workers=1))(
        str(grasps), str(clean_root / "profile.yaml"), str(clean_root / "out"))
    assert _outputs(killed_root) == _outputs(clean_root)
    assert not [p for p in chunk_dir.parent.rglob("*") if p.name.startswith(".")]  # no temp file left


# ------------------------------------------------------------------------------------------------
# the local server's UI talks to the port it was started on


@pytest.mark.server
@pytest.mark.slow
def test_prefect_ui_uses_the_servers_port(tmp_path):
    import urllib.request

    from prefect.testing.utilities import _find_available_port  # noqa: PLC2701 (a free port, as Prefect finds one)

    port = _find_available_port()
    env = dict(os.environ, PREFECT_HOME=str(tmp_path / "home"), PREFECT_PORT=str(port),
               RAGRASP_LOGS=str(tmp_path / "logs"), RAGRASP_VENV=sys.prefix)  # fmt: skip
    env.pop("PREFECT_API_URL", None)
    script = str(ROOT / "scripts" / "prefect_local.sh")
    try:
        up = subprocess.run(["bash", script, "server"], env=env, capture_output=True, text=True, timeout=200)
        assert up.returncode == 0, up.stdout + up.stderr
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/ui-settings", timeout=10) as resp:
            settings = json.loads(resp.read())
        assert settings["api_url"] == f"http://127.0.0.1:{port}/api"
    finally:
        subprocess.run(["bash", script, "down"], env=env, capture_output=True, timeout=60)


# ------------------------------------------------------------------------------------------------
# everything a run writes stays under its storage root; knobs come from the profile


def test_decomposition_cache_lives_under_the_profiles_storage_root(tmp_path):
    import trimesh

    from ragrasp.config import load_profile
    from ragrasp.objects.decompose import DEFAULT_CACHE_DIR
    from ragrasp.objects.library import build_object_set

    meshes = tmp_path / "meshes"
    meshes.mkdir()
    trimesh.creation.annulus(r_min=0.5, r_max=1.0, height=0.5, sections=12).export(meshes / "ring.stl")  # non-convex
    profile = tmp_path / "p.yaml"
    profile.write_text(f"name: ring\nstorage_root: {tmp_path / 'storage'}\n"
                       f"objects: {{source: mesh_folder, mesh_dir: {meshes}, scales: [0.08], decomposition: coacd}}\n")
    before = sorted(DEFAULT_CACHE_DIR.glob("*.npz")) if DEFAULT_CACHE_DIR.is_dir() else []
    prof = load_profile(profile)
    assert prof.objects.decomposition_cache == tmp_path / "storage" / "cache" / "decomposition"
    objects = build_object_set(prof.objects)
    assert objects.manifest.to_pylist()[0]["status"] == "ok_coacd"
    assert len(list((tmp_path / "storage" / "cache" / "decomposition").glob("*.npz"))) == 1
    after = sorted(DEFAULT_CACHE_DIR.glob("*.npz")) if DEFAULT_CACHE_DIR.is_dir() else []
    assert after == before  # nothing written into the package's storage/


@pytest.mark.slow
def test_stage0_flow_uses_the_profiles_worker_count(prefect_harness, tmp_path):
    from flows.runners import task_runner
    from flows.stage0 import stage0_synthesize
    from ragrasp.config import load_profile

    profile = tmp_path / "p.yaml"
    profile.write_text(f"""name: w1
storage_root: {tmp_path / 'storage'}
objects: {{source: procedural, n_objects: 1, seed: 0, kinds: [box], scales: [0.06]}}
evaluation: {{workers: 1}}
synthesis: {{types: [6], n_inits: 1}}
""")
    assert task_runner(load_profile(profile))._max_workers == 1
    assert task_runner(load_profile("tiny"))._max_workers == load_profile("tiny").evaluation.workers == 2
    summary = stage0_synthesize(str(profile))
    assert summary["scenes"] == 1
    assert (tmp_path / "storage" / "runs" / "w1" / "dataset" / "manifest.parquet").exists()


# ------------------------------------------------------------------------------------------------
# the scenario on the real evaluate flow: deleted results, a deleted chunk, an edited input


@pytest.mark.slow
def test_evaluate_flow_recovers_deleted_outputs_and_sees_an_edited_grasp_file(prefect_harness, tmp_path,
                                                                             tiny_profile_yaml):  # fmt: skip
    from flows.evaluate import evaluate
    from ragrasp.cli import main
    from ragrasp.sim.grasp_set import load_grasp_set, save_grasp_set

    grasps, out = tmp_path / "g.parquet", tmp_path / "out"
    assert main(["heuristic-grasps", "--profile", str(tiny_profile_yaml), "-o", str(grasps)]) == 0
    run = evaluate.with_options(task_runner=ThreadPoolTaskRunner(max_workers=1))
    first = run(str(grasps), str(tiny_profile_yaml), str(out))
    results = pq.read_table(out / "results.parquet").to_pylist()
    chunks = sorted((out / "chunks").glob("*.parquet"))
    stamp = chunks[1].stat().st_mtime_ns

    (out / "results.parquet").unlink()  # used to fail every rerun with FileNotFoundError
    chunks[0].unlink()
    assert run(str(grasps), str(tiny_profile_yaml), str(out)) == first
    assert json.dumps(pq.read_table(out / "results.parquet").to_pylist()) == json.dumps(results)
    assert chunks[0].exists() and chunks[1].stat().st_mtime_ns == stamp  # only the missing chunk re-ran

    kept = load_grasp_set(grasps).subset(np.arange(3))  # edit the grasp file in place
    save_grasp_set(kept, grasps)
    third = run(str(grasps), str(tiny_profile_yaml), str(out))
    assert third["n_grasps"] == 3 and first["n_grasps"] == 4
    assert pq.read_table(out / "results.parquet").column("record_id").to_pylist() == kept.record_ids.tolist()


def test_tasks_declare_what_they_write_and_read(tmp_path):
    """The wiring of the generic checks: shards and views (not returned) are declared outputs; the
    file-reading tasks key on content."""
    from ragrasp.dataset.store import shard_dir
    from ragrasp.perception.store import scene_dir
    from tasks.evaluation import evaluate_chunk, merge_results
    from tasks.learning import evaluate
    from tasks.perception import render_views
    from tasks.synthesis import synthesize

    sid = "box_000/scale060"
    assert list(synthesize.cache_policy.outputs({"dataset_root": tmp_path, "scene_id": sid})) == [shard_dir(tmp_path, sid)]
    assert list(render_views.cache_policy.outputs({"root": tmp_path, "scene_ids": [sid]})) == [scene_dir(tmp_path, sid)]
    assert evaluate_chunk.cache_policy.reads == ("grasp_path",)
    assert merge_results.cache_policy.reads == ("chunk_paths",)
    assert evaluate.cache_policy.reads == ("checkpoint",)
    moved = with_storage(synthesize, tmp_path)
    assert moved.cache_policy.outputs is synthesize.cache_policy.outputs
    assert moved.cache_policy.results_dir == tmp_path / "prefect-results"
