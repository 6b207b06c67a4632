"""`ragrasp serve`: started as a real process on a free loopback port, asked for two different objects
(JSON, then Parquet), each answer equal to what the library gives for the same input and seed; a bad
file gets HTTP 400 with the one line `ragrasp grasp` prints for it; SIGTERM stops it in bounded time."""

from __future__ import annotations

import io
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import threading
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import trimesh

from ragrasp.cli import main as cli_main
from ragrasp.inference.inputs import load_user_object
from ragrasp.inference.pipeline import grasp_object, load_trained
from ragrasp.inference.request import GraspRequest
from ragrasp.inference.runs import resolve_run, stage3_settings
from ragrasp.inference.serve import request_argv
from tests.grasp_run import build_run

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    storage = tmp_path_factory.mktemp("serve") / "storage"
    build_run(storage, "plain", das=False)
    return storage / "runs" / "plain"


@pytest.fixture(scope="module")
def objects(tmp_path_factory):
    d = tmp_path_factory.mktemp("objects")
    trimesh.creation.cylinder(radius=30.0, height=90.0, sections=24).export(d / "mug.stl")  # millimetres
    trimesh.creation.box(extents=(0.05, 0.08, 0.12)).export(d / "carton.obj")  # metres
    (d / "broken.stl").write_bytes(b"\x00garbage" * 40)
    return d


def _start(run_dir: Path) -> tuple[subprocess.Popen, str, threading.Thread, list[str]]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    proc = subprocess.Popen([sys.executable, "-m", "ragrasp.cli", "serve", "--run", str(run_dir), "--port", "0"],
                            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    lines: queue.Queue = queue.Queue()
    seen: list[str] = []
    reader = threading.Thread(target=lambda: [(lines.put(ln), seen.append(ln)) for ln in proc.stdout], daemon=True)
    reader.start()
    try:
        while True:
            line = lines.get(timeout=240)  # imports + loading the run, on a busy machine
            if "listening on http://127.0.0.1:" in line:
                return proc, line.split("listening on ")[1].split()[0], reader, seen
    except queue.Empty:
        proc.kill()
        raise AssertionError(f"ragrasp serve did not start: {proc.stderr.read()[-2000:]}") from None


def _post(url: str, path: Path, accept: str = "", **params) -> tuple[int, bytes]:
    query = "&".join(f"{k}={v}" for k, v in {"name": path.name, **params}.items())
    req = urllib.request.Request(f"{url}/grasp?{query}", data=path.read_bytes(), method="POST",
                                 headers={"Accept": accept} if accept else {})  # fmt: skip
    try:
        with urllib.request.urlopen(req, timeout=120) as resp:
            return resp.status, resp.read()
    except urllib.error.HTTPError as exc:
        return exc.code, exc.read()


def test_serve_answers_twice_like_the_library_and_refuses_bad_input(run_dir, objects, tmp_path, monkeypatch, capsys):
    proc, url, reader, stdout = _start(run_dir)
    try:
        status, body = _post(url, objects / "mug.stl", units="mm", k=4, seed=1)
        assert status == 200, body
        first = json.loads(body)
        status, parquet = _post(url, objects / "carton.obj", accept="application/vnd.apache.parquet", k=3, seed=2)
        assert status == 200, parquet
        second = pq.read_table(io.BytesIO(parquet))
        bad_status, bad_body = _post(url, objects / "broken.stl", k=2)
        dots = urllib.request.Request(f"{url}/grasp?name=..", data=b"x", method="POST")
        with pytest.raises(urllib.error.HTTPError) as no_name:
            urllib.request.urlopen(dots, timeout=60)
        with urllib.request.urlopen(f"{url}/health", timeout=30) as resp:
            health = json.loads(resp.read())
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
        reader.join(timeout=10)  # stdout closed: the last line is in
    assert rc == 0 and "stopped after 2 objects" in "".join(stdout), (rc, stdout, proc.stderr.read()[-2000:])

    run = resolve_run(run_dir, run_dir.parent.parent)
    loaded, settings = load_trained(run), stage3_settings(run)
    want1 = grasp_object(loaded, load_user_object(objects / "mug.stl", units="mm"),
                         GraspRequest(k=4, seed=1).with_settings(settings))  # fmt: skip
    want2 = grasp_object(loaded, load_user_object(objects / "carton.obj"), GraspRequest(k=3, seed=2).with_settings(settings))
    assert first["n_grasps"] == 4 and first["input"] == "mug.stl" and first["meta"]["units"] == 1e-3
    assert [g["record_id"] for g in first["grasps"]] == want1.record_ids
    for key in ("pregrasp", "grasp", "squeeze"):
        np.testing.assert_array_equal(np.array([g[key] for g in first["grasps"]]), getattr(want1, key).astype(np.float64))
    np.testing.assert_array_equal(first["frame"]["offset"], np.asarray(want1.obj.offset, dtype=float))
    assert second.column("record_id").to_pylist() == want2.record_ids
    np.testing.assert_array_equal(np.array(second.column("squeeze").to_pylist()), want2.squeeze.astype(np.float64))
    assert json.loads(second.schema.metadata[b"ragrasp_grasp"])["input"] == "carton.obj"
    assert health["status"] == "ok" and health["served"] == 2 and health["types"] == [1, 2]

    assert bad_status == 400
    assert no_name.value.code == 400 and "?name=..: expected the posted file's name" in json.loads(no_name.value.read())["error"]
    monkeypatch.chdir(objects)
    capsys.readouterr()
    assert cli_main(["grasp", "broken.stl", "--run", str(run_dir), "-o", str(tmp_path / "g.parquet")]) == 2
    cli_line = capsys.readouterr().err.strip().splitlines()[-1]
    assert json.loads(bad_body)["error"] == cli_line and "broken.stl" in cli_line
    assert not (tmp_path / "g.parquet").exists()


def test_request_options_map_to_the_grasp_command_line(tmp_path):
    argv = request_argv(tmp_path / "a.ply", tmp_path / "g.parquet",
                        {"name": ["a.ply"], "k": ["5"], "up": ["-y"], "types": ["1,6"], "verify": ["true"]})  # fmt: skip
    assert argv == ["grasp", str(tmp_path / "a.ply"), "-o", str(tmp_path / "g.parquet"), "--no-sheet", "--no-dgb",
                    "-k=5", "--up=-y", "--types=1,6", "--verify"]  # fmt: skip
    from ragrasp.inference.serve import RequestError

    with pytest.raises(RequestError, match=r"\?run=: not a per-request option"):
        request_argv(tmp_path / "a.ply", tmp_path / "g.parquet", {"run": ["elsewhere"]})
    with pytest.raises(RequestError, match=r"\?verify=maybe: expected true or false"):
        request_argv(tmp_path / "a.ply", tmp_path / "g.parquet", {"verify": ["maybe"]})


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed (scripts/setup.sh)")
def test_serve_view_page_shows_the_users_object_and_grasps_in_3d(run_dir, objects):
    """``GET /view`` in headless Chromium: the page posts a mesh to ``/grasp?format=view`` (as its file
    picker does), then shows one panel per grasp type; no console error, nothing fetched from anywhere
    but the server, and a screenshot of a panel shows the hand and the object."""
    import base64

    from ragrasp.reports.html_check import browser_page
    from tests.viewer_pixels import assert_shows_hand_and_object

    proc, url, reader, _ = _start(run_dir)
    try:
        with pytest.raises(urllib.error.HTTPError) as missing:
            urllib.request.urlopen(f"{url}/viewer/../../pyproject.toml", timeout=30)
        with browser_page(f"{url}/view") as page:
            mesh = base64.b64encode((objects / "carton.obj").read_bytes()).decode()
            shown = page.evaluate(f"""ragraspUpload(new File([Uint8Array.from(atob("{mesh}"), c => c.charCodeAt(0))],
                                      "carton.obj"), {{k: "4", types: "1,2", seed: "5"}})""")  # fmt: skip
            assert shown is True, page.evaluate("document.getElementById('status').textContent")
            page.wait_for("window.ragraspViewerReady === true")
            titles = page.evaluate("RagraspViewer.panels.map(p => p.spec.title)")
            assert titles == ["type 1 Large_Diameter", "type 2 Small_Diameter"]  # side by side, one per type
            assert "4 grasps for carton.obj" in page.evaluate("document.getElementById('status').textContent")
            assert "log-likelihood" in page.evaluate("RagraspViewer.panels[0].caption.textContent")
            assert_shows_hand_and_object(page, 0)
            assert page.console_errors() == []
            assert all(u.startswith(url + "/") for u in page.requests())  # the server only: offline
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        reader.join(timeout=10)
    assert missing.value.code == 404


def test_the_inference_benchmark_times_a_real_server(run_dir, objects):
    """`python -m ragrasp.bench.grasp` reads the server's start-up lines: a server that names its models
    before it listens (the bundle work) broke it unseen ('ragrasp serve did not start')."""
    from ragrasp.bench.grasp import _serve_times

    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    start_s, times = _serve_times(run_dir, objects / "carton.obj", 2, 1, env)
    assert start_s > 0 and len(times) == 1 and times[0] > 0
