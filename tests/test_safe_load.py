"""Checkpoints are read without running their code: a planted pickle payload (an object whose unpickling
writes a marker file) is refused in one line by every checkpoint loader and by `ragrasp grasp --run`,
and the marker never appears; the same file under plain ``torch.load`` does write it (the payload is real).
The grasp model's numpy RNG state loads where it is expected, and only there."""

from __future__ import annotations

import pytest
import torch

from ragrasp.cli import main as cli_main
from ragrasp.das.train import load_selector
from ragrasp.models.checkpoints import CHECKPOINT_KIND, CHECKPOINT_VERSION, load_checkpoint, read_completion_state
from ragrasp.safe_torch import UnsafeCheckpointError, load_torch_file


class _Payload:
    """Unpickling calls ``open(marker, "w")``: code run by merely loading the file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))  # pickled as io.open


def _plant(path, marker, **header) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({**header, "model": {"w": torch.zeros(2)}, "extra": _Payload(marker)}, path)


def test_the_payload_is_real(tmp_path):
    _plant(tmp_path / "evil.pt", tmp_path / "marker")
    torch.load(tmp_path / "evil.pt", weights_only=False)  # what the loaders did before
    assert (tmp_path / "marker").exists()


@pytest.mark.parametrize("loader", [load_checkpoint, read_completion_state, load_selector, load_torch_file,
                                    lambda p: load_torch_file(p, numpy_arrays=True)])  # fmt: skip
def test_every_loader_refuses_a_pickle_payload(tmp_path, loader):
    ckpt, marker = tmp_path / "checkpoint.pt", tmp_path / "marker"
    _plant(ckpt, marker, version=CHECKPOINT_VERSION, kind=CHECKPOINT_KIND)
    with pytest.raises(UnsafeCheckpointError) as err:
        loader(ckpt)
    msg = str(err.value)
    assert len(msg.splitlines()) == 1 and str(ckpt) in msg and "io.open" in msg and "refused" in msg
    assert not marker.exists()


def test_grasp_refuses_a_run_whose_checkpoint_is_a_payload(tmp_path, capsys):
    run = tmp_path / "storage" / "runs" / "evil"
    marker = tmp_path / "marker"
    _plant(run / "models" / "nflow_comp" / "checkpoint.pt", marker, version=CHECKPOINT_VERSION, kind=CHECKPOINT_KIND)
    (run / "gai" / "index").mkdir(parents=True)
    (run / "gai" / "index" / "index.json").write_text("{}")
    (run / "gai" / "dsucc").mkdir()
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ragrasp.das.data import LEDGER_SCHEMA

    row = {"scene_id": "a/scale060", "object_id": "a", "scale": 0.06, "type_id": 1, "n_generated": 1,
           "n_evaluated": 1, "n_success": 1}  # fmt: skip
    pq.write_table(pa.Table.from_pylist([row], schema=pa.schema(LEDGER_SCHEMA)), run / "gai" / "stage1_ledger.parquet")
    import trimesh

    trimesh.creation.box(extents=(0.05, 0.08, 0.12)).export(tmp_path / "box.obj")
    out = tmp_path / "out" / "g.parquet"
    rc = cli_main(["grasp", str(tmp_path / "box.obj"), "--run", str(run), "--no-sheet", "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "io.open" in err and "checkpoint.pt" in err, err
    assert not marker.exists() and not out.exists()


def test_numpy_rng_state_loads_only_where_allowed(tmp_path):
    """The grasp-model loop stores numpy's RNG state (an array): its loader allows numpy arrays, no other does.
    (Real checkpoints of every kind load in tests/test_bundle.py, which trains and bundles a run.)"""
    import numpy as np

    torch.save({"numpy_rng": np.random.get_state(), "w": torch.ones(1)}, tmp_path / "c.pt")
    state = load_torch_file(tmp_path / "c.pt", numpy_arrays=True)
    assert state["numpy_rng"][0] == "MT19937" and state["numpy_rng"][1].dtype == np.uint32
    with pytest.raises(UnsafeCheckpointError, match="numpy"):
        load_torch_file(tmp_path / "c.pt")


def test_numpy_rng_state_loads_from_many_threads_at_once(tmp_path):
    """Prefect runs a flow's tasks in threads of one process, and torch's allowance of extra globals is one
    process-wide set: a thread leaving it must not take the allowance from under another thread's load
    (the flywheel's round-1 evaluation failed so, 'refused to load ... numpy')."""
    from concurrent.futures import ThreadPoolExecutor

    import numpy as np

    torch.save({"numpy_rng": np.random.get_state(), "w": torch.ones(64, 64)}, tmp_path / "c.pt")
    with ThreadPoolExecutor(8) as pool:
        states = list(pool.map(lambda _: load_torch_file(tmp_path / "c.pt", numpy_arrays=True), range(400)))
    assert all(s["numpy_rng"][1].dtype == np.uint32 for s in states)
