"""`ragrasp bundle`: a real (small) trained run built in tmp, packed by the command, then `ragrasp grasp` /
`serve` on the bundle give exactly the run's grasps (same seeds, DAS and explicit types, retrieval on the
bundled training views); every sha256 is checked at load (a tampered, unlisted or missing file is one
line, exit 2, nothing written); the bundle holds inference weights only; with no run in storage the
shipped (default) bundle is used and named."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import trimesh

from ragrasp.inference.bundle.files import FILES, MANIFEST, sha256_file
from ragrasp.inference.bundle.load import load_bundle, open_bundle
from ragrasp.cli import main as cli_main
from ragrasp.inference.errors import InputError
from ragrasp.inference.inputs import load_user_object
from ragrasp.inference.pipeline import grasp_object, load_trained
from ragrasp.inference.request import GraspRequest
from ragrasp.inference.runs import resolve_run, stage3_settings
from ragrasp.inference.serve import GraspService
from ragrasp.inference.sources import source_settings
from tests.grasp_run import build_run, write_stage3_samples

pytestmark = pytest.mark.usefixtures("torch_one_thread")


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """(storage, run dir, bundle dir): the run with DAS and Stage III samples (3 retrieved + jitter), and
    its bundle made by the command."""
    root = tmp_path_factory.mktemp("bundle")
    storage = root / "storage"
    build_run(storage, "withdas", das=True)
    write_stage3_samples(storage, "withdas", n_retr=3)
    run_dir = storage / "runs" / "withdas"
    assert cli_main(["bundle", "--run", str(run_dir), "-o", str(root / "b")]) == 0
    return storage, run_dir, root / "b"


@pytest.fixture(scope="module")
def mesh_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("mesh") / "mug_body.stl"
    trimesh.creation.cylinder(radius=30.0, height=90.0, sections=24).export(path)  # millimetres
    return path


def _same(a, b) -> None:
    assert a.plan == b.plan and a.type_source.split(" (")[0] == b.type_source.split(" (")[0]
    assert a.from_retrieval == b.from_retrieval
    for key in ("pregrasp", "grasp", "squeeze", "log_prob", "type_id", "completed"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key), err_msg=key)


def test_bundle_gives_the_runs_grasps(made, mesh_file):
    storage, run_dir, bundle_dir = made
    run = resolve_run(run_dir, storage)
    bundle = open_bundle(bundle_dir)
    from_run, from_bundle = load_trained(run), load_bundle(bundle)
    assert from_bundle.das is not None and from_bundle.types == from_run.types
    ours, theirs = source_settings(bundle), stage3_settings(run)
    assert (ours.n_retr, ours.fill, ours.jitter, ours.candidates_per_grasp) == (3, "jitter", 0.25, theirs.candidates_per_grasp)
    assert (theirs.n_retr, theirs.fill, theirs.jitter) == (3, "jitter", 0.25)
    for req in (GraspRequest(k=6, seed=0), GraspRequest(k=4, seed=7, types=[2, 1]), GraspRequest(k=3, seed=3, type_id=1)):
        req = req.with_settings(stage3_settings(run))
        a = grasp_object(from_run, load_user_object(mesh_file, units="mm"), req)
        b = grasp_object(from_bundle, load_user_object(mesh_file, units="mm"), req)
        assert sum(a.from_retrieval.values()) > 0  # retrieval inverted D^succ grasps on the bundled training views
        _same(a, b)
    assert a.type_source == "--type 1" and "DAS" in grasp_object(from_bundle, load_user_object(mesh_file, units="mm"),
                                                                  GraspRequest(k=2)).type_source  # fmt: skip


def test_cli_and_server_on_the_bundle_name_it_and_match_the_run(made, mesh_file, tmp_path, capsys):
    storage, run_dir, bundle_dir = made
    args = [str(mesh_file), "--units", "mm", "-k", "4", "--seed", "5", "--no-sheet", "--no-dgb"]
    assert cli_main(["grasp", *args, "--run", str(run_dir), "-o", str(tmp_path / "r.npz")]) == 0
    assert f"models: run {run_dir}" in capsys.readouterr().out
    assert cli_main(["grasp", *args, "--bundle", str(bundle_dir), "-o", str(tmp_path / "b.npz")]) == 0
    out = capsys.readouterr().out
    assert f"models: bundle {bundle_dir} (profile withdas, run commit unknown, format v1)" in out
    with np.load(tmp_path / "r.npz") as r, np.load(tmp_path / "b.npz") as b:
        for key in ("pregrasp", "grasp", "squeeze", "type_id"):
            np.testing.assert_array_equal(r[key], b[key])
    service = GraspService(open_bundle(bundle_dir), storage)
    _, body, _ = service.answer({"name": [mesh_file.name], "units": ["mm"], "k": ["4"], "seed": ["5"]}, mesh_file.read_bytes())
    reply = json.loads(body)
    with np.load(tmp_path / "r.npz") as r:
        np.testing.assert_array_equal(np.array([g["squeeze"] for g in reply["grasps"]]), r["squeeze"].astype(np.float64))
    assert service.health()["models"].startswith(f"bundle {bundle_dir}")


def test_manifest_checksums_and_inference_weights_only(made):
    storage, run_dir, bundle_dir = made
    manifest = json.loads((bundle_dir / MANIFEST).read_text())
    on_disk = {p.relative_to(bundle_dir).as_posix() for p in bundle_dir.rglob("*") if p.is_file()} - {MANIFEST}
    assert set(manifest["files"]) == on_disk == set(FILES.values())
    for name, f in manifest["files"].items():
        assert f == {"bytes": (bundle_dir / name).stat().st_size, "sha256": sha256_file(bundle_dir / name)}
    assert manifest["format"] == "ragrasp.inference.bundle" and manifest["format_version"] == 1 and manifest["profile"] == "withdas"
    assert manifest["contents"]["types"] == [1, 2] and manifest["contents"]["das"] is True
    assert manifest["training_objects"]["n_objects"] == 4 and manifest["total_bytes"] < 5e6
    from safetensors import safe_open

    from ragrasp.models.checkpoints import load_checkpoint

    state = load_checkpoint(resolve_run(run_dir, storage).checkpoint)
    assert "optimizer" in state  # the run's checkpoint has loop state ...
    with safe_open(str(bundle_dir / FILES["model"]), "np") as fh:
        assert set(fh.keys()) == set(state["model"])  # ... the bundle only the model's weights
    text = (bundle_dir / FILES["config"]).read_text() + (bundle_dir / MANIFEST).read_text()
    assert not any(word in text for word in ("optimizer", "scheduler", "torch_rng", "numpy_rng", "history"))


@pytest.mark.parametrize("damage", ["flip a byte", "extra file", "missing file", "format version", "no manifest"])
def test_a_damaged_bundle_is_refused_in_one_line(made, mesh_file, tmp_path, capsys, damage):
    _, _, bundle_dir = made
    bad = tmp_path / "bad"
    shutil.copytree(bundle_dir, bad)
    if damage == "flip a byte":
        data = bytearray((bad / FILES["model"]).read_bytes())
        data[len(data) // 2] ^= 1
        (bad / FILES["model"]).write_bytes(bytes(data))
        expect = f"{bad / FILES['model']}: sha256"
    elif damage == "extra file":
        (bad / "index" / "evil.pt").write_bytes(b"x")
        expect = "evil.pt: not listed in manifest.json"
    elif damage == "missing file":
        (bad / FILES["views"]).unlink()
        expect = f"{bad / FILES['views']}: missing"
    elif damage == "no manifest":
        (bad / MANIFEST).unlink()
        expect = f"--bundle {bad}: no manifest.json there"
    else:
        m = json.loads((bad / MANIFEST).read_text())
        (bad / MANIFEST).write_text(json.dumps({**m, "format_version": 99}))
        expect = "field 'format_version' is 99"
    out = tmp_path / "o" / "g.parquet"
    rc = cli_main(["grasp", str(mesh_file), "--units", "mm", "--bundle", str(bad), "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and expect in err, err
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_no_run_in_storage_uses_the_shipped_bundle(made, mesh_file, tmp_path, capsys, monkeypatch):
    import ragrasp.inference.bundle.load as bundle_load

    _, _, bundle_dir = made
    (tmp_path / "empty").mkdir()
    monkeypatch.setattr(bundle_load, "DEFAULT_BUNDLE", bundle_dir)
    rc = cli_main(["grasp", str(mesh_file), "--units", "mm", "--storage", str(tmp_path / "empty"), "-k", "2",
                   "--no-sheet", "--no-dgb", "-o", str(tmp_path / "g.parquet")])  # fmt: skip
    assert rc == 0 and f"models: bundle {bundle_dir}" in capsys.readouterr().out
    monkeypatch.setattr(bundle_load, "DEFAULT_BUNDLE", tmp_path / "none")
    rc = cli_main(["grasp", str(mesh_file), "--units", "mm", "--storage", str(tmp_path / "empty"), "-o", str(tmp_path / "h.parquet")])
    err = capsys.readouterr().err
    assert rc == 2 and "no trained run" in err and "--bundle DIR (no shipped bundle at" in err


def test_bundle_command_refuses_bad_arguments_before_writing(made, tmp_path, capsys):
    storage, run_dir, bundle_dir = made
    for argv, expect in ((["--run", str(tmp_path / "nope"), "-o", str(tmp_path / "x")], "no such run directory"),
                         (["--run", str(run_dir), "-o", str(bundle_dir)], "already exists"),
                         (["--run", str(run_dir), "-o", str(run_dir / "b")], "overlaps the run"),
                         (["--run", str(storage), "-o", str(tmp_path / "y")], "not a trained GAI run"),
                         (["--run", str(run_dir), "-o", str(tmp_path / "z"), "--max-mb", "0.5"], "over --max-mb 0.5")):  # fmt: skip
        assert cli_main(["bundle", *argv]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and expect in err, err
    assert not any((tmp_path / d).exists() for d in ("x", "y", "z")) and not (run_dir / "b").exists()
    assert [p.name for p in tmp_path.iterdir()] == []  # no temporary folder left behind
    with pytest.raises(InputError, match="expected one of them"):
        from ragrasp.inference.sources import resolve_source

        resolve_source(run_dir, bundle_dir, storage)


def test_view_codec_is_bit_exact():
    from ragrasp.inference.bundle.codec import pack_views, unpack_views

    v = np.random.default_rng(0).normal(0, 0.05, (3, 2, 50, 3)).astype(np.float32)
    v[0, 0, 0] = (-0.0, np.inf, 1e-42)  # signed zero, inf, a subnormal
    back = unpack_views(pack_views(v), v.shape)
    assert back.dtype == np.float32 and back.shape == v.shape and back.tobytes() == v.tobytes()
