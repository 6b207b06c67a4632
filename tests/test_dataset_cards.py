"""Stores that explain themselves (issue #35 item 3): description + card, validator, format refusal and
upgrade, and the Parquet export that `datasets` reads with no ragrasp code."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from ragrasp.cli import main
from ragrasp.dataset.describe import generator_info, write_description
from ragrasp.dataset.format_version import FORMAT_VERSION
from ragrasp.dataset.shard import Rejections
from ragrasp.dataset.store import list_shards, read_shard, shard_dir, write_shard
from ragrasp.dataset.validate import validate_store
from ragrasp.errors import StoreError
from ragrasp.hand.constants import JOINT_NAMES
from ragrasp.testing.fixtures import synthetic_fixture

TYPES = (1, 14)


@pytest.fixture()
def store(tmp_path) -> Path:
    """A described synthetic store: 2 boxes x 2 types x 3 grasps, and 2 rejected attempts on the first box."""
    root = tmp_path / "store"
    synthetic_fixture(root, tmp_path / "views", n_objects=2, type_ids=TYPES, grasps_per_type=3, n_views=1,
                      n_points_view=64)  # fmt: skip
    first = read_shard(root, "synthbox_000/scale060")
    rejected = Rejections.from_rows([{"record_id": f"a{i}", "type_id": 14, "stage": "fit", "reason": "no_fit"}
                                     for i in range(2)])  # fmt: skip
    write_shard(root, dataclasses.replace(first, rejected=rejected), overwrite=True)
    write_description(root, generator_info("stage0", {"seed": 7}, profile="unit"))
    return root


def _info(root: Path) -> dict:
    return json.loads((root / "meta" / "info.json").read_text())


def _set_info(root: Path, edit) -> None:
    info = _info(root)
    edit(info)
    (root / "meta" / "info.json").write_text(json.dumps(info))


def _cli_error(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    return err


def test_description_states_features_frames_counts_hashes_and_generator(store):
    info = _info(store)
    assert info["format_version"] == FORMAT_VERSION and info["codebase"] == "ragrasp"
    grasp = info["features"]["grasp"]
    assert grasp["dtype"] == "float64" and grasp["shape"] == [29] and grasp["frame"] == "object"
    assert grasp["names"][3:7] == ["wrist_qw", "wrist_qx", "wrist_qy", "wrist_qz"] and grasp["quaternion_order"] == "wxyz"
    assert grasp["names"][7:] == list(JOINT_NAMES) and grasp["units"][:3] == ["m"] * 3 and grasp["units"][7] == "rad"
    assert info["features"]["type_id"]["dtype"] == "int16" and info["features"]["record_id"]["dtype"] == "string"
    assert "metres" in info["conventions"]["pose_frame"]
    counts = info["counts"]
    assert counts["n_grasps"] == 12 and counts["n_scenes"] == 2 and counts["n_objects"] == 2 and counts["n_rejected"] == 2
    assert {k: v["n_grasps"] for k, v in counts["per_type"].items()} == {"1": 6, "14": 6}
    assert {(r["object_id"], r["type_id"], r["n_grasps"]) for r in counts["per_object_type"]} == {
        (f"synthbox_{i:03d}", t, 3) for i in range(2) for t in TYPES}
    # a sha256 per data file: every chunk of every shard and the manifests, each the file's real hash
    shard_files = [p for p in store.joinpath("shards").rglob("*") if p.is_file()]
    assert set(info["files"]) == {p.relative_to(store).as_posix() for p in shard_files} | {
        "manifest.parquet", "manifest_scenes.parquet"}
    some = shard_files[0]
    assert info["files"][some.relative_to(store).as_posix()]["sha256"] == hashlib.sha256(some.read_bytes()).hexdigest()
    gen = info["generator"]
    assert gen["stage"] == "stage0" and gen["config"] == {"seed": 7} and gen["profile"] == "unit"
    assert gen["commit"] is None or len(gen["commit"]) == 40


def test_card_has_front_matter_and_says_frames(store):
    text = (store / "README.md").read_text()
    assert text.startswith("---\n")
    front = yaml.safe_load(text.split("---\n")[1])
    assert front["license"] == "mit" and front["task_categories"] == ["robotics"] and "shadow-hand" in front["tags"]
    assert front["configs"][0]["data_files"][0]["path"] == "manifest.parquet" and front["size_categories"] == ["n<1K"]
    assert "wxyz" in text and "| 14 | Tripod | 6 |" in text and "`THJ0`" in text


def test_rewriting_unchanged_store_keeps_description_bytes(store):
    before = (store / "meta" / "info.json").read_bytes()
    mtime = (store / "meta" / "info.json").stat().st_mtime_ns
    info = write_description(store, generator_info("stage0", {"seed": 7}, profile="unit"))
    assert (store / "meta" / "info.json").read_bytes() == before and info == json.loads(before)
    assert (store / "meta" / "info.json").stat().st_mtime_ns == mtime
    # a second stage writing into the store keeps the first one's generator under `earlier`
    write_description(store, generator_info("import:dgb", {"src": "peer"}))
    gen = _info(store)["generator"]
    assert gen["stage"] == "import:dgb" and gen["earlier"]["stage0"]["config"] == {"seed": 7}


def test_validator_passes_a_described_store_and_names_each_mismatch(store, capsys):
    assert main(["dataset", "validate", str(store)]) == 0
    assert "valid (format 2" in capsys.readouterr().out
    # a changed chunk: its sha256
    chunk = next(p for p in shard_dir(store, "synthbox_000/scale060").joinpath("grasp").rglob("*") if p.is_file()
                 and p.name != "zarr.json")  # fmt: skip
    original = chunk.read_bytes()
    chunk.write_bytes(original + b"x")
    err = _cli_error(["dataset", "validate", str(store)], capsys)
    assert str(chunk) in err and "sha256" in err and "ragrasp dataset describe" in err
    chunk.write_bytes(original)
    # a file nobody described
    (store / "shards" / "synthbox_000" / "stray.bin").write_bytes(b"1")
    assert "stray.bin: data file not listed" in _cli_error(["dataset", "validate", str(store)], capsys)
    (store / "shards" / "synthbox_000" / "stray.bin").unlink()
    # counts
    _set_info(store, lambda i: i["counts"]["per_type"]["14"].update(n_grasps=5))
    assert "counts.per_type" in _cli_error(["dataset", "validate", str(store)], capsys)


def test_validator_checks_array_dtypes_and_shapes(store, capsys):
    import zarr

    path = shard_dir(store, "synthbox_001/scale060")
    group = zarr.open_group(path, mode="r+", zarr_format=3)
    poses = np.asarray(group["squeeze"][...])
    del group["squeeze"]
    group.create_array("squeeze", data=poses.astype(np.float32))
    write_description(store)  # re-hashed, so only the dtype check can see it
    err = _cli_error(["dataset", "validate", str(store)], capsys)
    assert f"{path}: array 'squeeze' is float32 (6, 29), described as float64 (6, 29)" in err


def test_undescribed_store_is_refused_by_the_validator(tmp_path, capsys):
    root = tmp_path / "old"
    synthetic_fixture(root, tmp_path / "v", n_objects=1, type_ids=(1,), grasps_per_type=2, n_views=1, n_points_view=16)
    err = _cli_error(["dataset", "validate", str(root)], capsys)
    assert "meta/info.json: missing" in err and f"ragrasp dataset upgrade {root}" in err
    assert list_shards(root) == ["synthbox_000/scale060"]  # an undescribed store is still read
    assert main(["dataset", "upgrade", str(root)]) == 0 and validate_store(root).n_grasps == 2


def test_edited_version_is_refused_with_the_conversion_command(store, capsys):
    _set_info(store, lambda i: i.update(format_version=1))
    with pytest.raises(StoreError, match=f"format_version=1 is an old dataset format.*'ragrasp dataset upgrade {store}'"):
        read_shard(store, "synthbox_000/scale060")
    with pytest.raises(StoreError, match="ragrasp dataset upgrade"):
        list_shards(store)
    assert f"ragrasp dataset upgrade {store}" in _cli_error(["dataset", "validate", str(store)], capsys)
    assert "ragrasp dataset upgrade" in _cli_error(["export", "--root", str(store), "-o", str(store.parent / "x"),
                                                    "--format", "hf"], capsys)  # fmt: skip
    assert not (store.parent / "x").exists()
    assert main(["dataset", "upgrade", str(store)]) == 0
    assert "format 1 -> 2" in capsys.readouterr().out
    assert _info(store)["generator"]["config"] == {"seed": 7}  # what generated it survives the conversion
    assert validate_store(store).n_grasps == 12 and len(list_shards(store)) == 2
    # a version this ragrasp does not know: refused, and the converter does not touch it
    _set_info(store, lambda i: i.update(format_version=99))
    assert "not a format this ragrasp knows" in _cli_error(["dataset", "validate", str(store)], capsys)
    before = (store / "meta" / "info.json").read_bytes()
    assert "cannot be converted" in _cli_error(["dataset", "upgrade", str(store)], capsys)
    assert (store / "meta" / "info.json").read_bytes() == before


LOAD = """
import json, sys
import datasets
ds = datasets.load_dataset("parquet", data_files={{"train": {files!r}}}, split="train", cache_dir={cache!r})
rej = datasets.load_dataset("parquet", data_files={{"train": {rejected!r}}}, split="train", cache_dir={cache!r})
print(json.dumps({{"n": ds.num_rows, "columns": ds.column_names, "first": ds[0], "grasp_len": ds.features["grasp"].length,
                   "n_rejected": rej.num_rows, "ragrasp_loaded": any(m.split(".")[0] == "ragrasp" for m in sys.modules)}}))
"""


def test_hf_export_loads_with_datasets_and_no_ragrasp(store, tmp_path, capsys):
    out = tmp_path / "hf"
    assert main(["export", "--root", str(store), "-o", str(out), "--format", "hf"]) == 0
    assert "12 grasps from 2 scenes" in capsys.readouterr().out
    front = yaml.safe_load((out / "README.md").read_text().split("---\n")[1])
    assert front["configs"][0]["data_files"][0]["path"] == "data/grasps-*.parquet"
    meta = json.loads((out / "meta" / "info.json").read_text())
    assert meta["kind"] == "hf-export" and meta["features"]["grasp"]["names"][7:] == list(JOINT_NAMES)
    data = out / "data" / "grasps-00000.parquet"
    assert meta["files"]["data/grasps-00000.parquet"]["sha256"] == hashlib.sha256(data.read_bytes()).hexdigest()
    # a clean interpreter (-I: no PYTHONPATH, no user site), offline, with no ragrasp import
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHONPATH", "HF_"))}
    env.update(HF_HOME=str(tmp_path / "hf_home"), HF_DATASETS_OFFLINE="1", HF_HUB_OFFLINE="1")
    code = LOAD.format(files=str(out / "data" / "grasps-*.parquet"), rejected=str(out / "data" / "rejected-*.parquet"),
                       cache=str(tmp_path / "hf_cache"))  # fmt: skip
    proc = subprocess.run([sys.executable, "-I", "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["n"] == 12 and got["grasp_len"] == 29 and got["ragrasp_loaded"] is False and got["n_rejected"] == 2
    assert {"scene_id", "type_id", "type_name", "valid", "pregrasp", "grasp", "squeeze", "pd"} <= set(got["columns"])
    first = read_shard(store, got["first"]["scene_id"])
    i = first.record_id.tolist().index(got["first"]["record_id"])
    np.testing.assert_array_equal(np.asarray(got["first"]["grasp"]), first.grasp[i])  # float64, bit-exact
    assert got["first"]["type_name"] in ("Large_Diameter", "Tripod")


def test_hf_export_never_replaces_the_store_or_a_foreign_folder(store, tmp_path, capsys):
    assert "must not be the store or inside it" in _cli_error(
        ["export", "--root", str(store), "-o", str(store / "hf"), "--format", "hf"], capsys)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert "not an earlier 'ragrasp export --format hf' folder" in _cli_error(
        ["export", "--root", str(store), "-o", str(mine), "--format", "hf"], capsys)
    assert (mine / "notes.txt").read_text() == "keep"
    out = tmp_path / "hf"
    assert main(["export", "--root", str(store), "-o", str(out), "--format", "hf"]) == 0
    assert main(["export", "--root", str(store), "-o", str(out), "--format", "hf", "--only-valid"]) == 0  # its own: replaced
    assert json.loads((out / "meta" / "info.json").read_text())["only_valid"] is True


def test_the_tiny_runs_stores_validate_and_export(tmp_path, capsys):
    """The real tiny run's Stage 0 store and D^succ (copied: nothing is written into storage/): described
    by the run itself (or, for a run written before descriptions, by the upgrade), they pass the
    validator, and the Parquet export of the Stage 0 store loads in `datasets`."""
    import shutil

    from ragrasp.config import load_profile

    prof = load_profile("tiny")
    stores = {"stage0": prof.dataset_root, "dsucc": prof.run_dir / "gai" / "dsucc"}
    if not all((p / "shards").is_dir() for p in stores.values()):
        if os.environ.get("CI"):
            pytest.fail(f"no tiny run under {prof.run_dir} (.ci/run runs scripts/pipeline.sh tiny before the tests)")
        pytest.skip("no tiny run in storage/ (run the full pipeline first)")
    for stage, src in stores.items():
        root = shutil.copytree(src, tmp_path / stage)
        if not (root / "meta" / "info.json").exists():  # a run of the code before descriptions: format 1
            assert main(["dataset", "upgrade", str(root)]) == 0
        assert main(["dataset", "validate", str(root)]) == 0
        assert "valid (format 2" in capsys.readouterr().out
        assert _info(root)["generator"]["stage"] == stage
    assert main(["export", "--root", str(tmp_path / "stage0"), "-o", str(tmp_path / "hf"), "--format", "hf"]) == 0
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHONPATH", "HF_"))}
    env.update(HF_HOME=str(tmp_path / "hf_home"), HF_DATASETS_OFFLINE="1", HF_HUB_OFFLINE="1")
    code = LOAD.format(files=str(tmp_path / "hf" / "data" / "grasps-*.parquet"),
                       rejected=str(tmp_path / "hf" / "data" / "rejected-*.parquet"), cache=str(tmp_path / "hf_cache"))
    proc = subprocess.run([sys.executable, "-I", "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["n"] == _info(tmp_path / "stage0")["counts"]["n_grasps"] > 0 and got["ragrasp_loaded"] is False
    assert got["n_rejected"] == _info(tmp_path / "stage0")["counts"]["n_rejected"]
