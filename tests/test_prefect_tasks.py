"""Task wiring without a server: storage bound once per root, keyword/config-section task inputs and
their cache keys (stable for equal inputs, different for any changed input)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import pytest

from tasks.bound import StageTasks, stage_tasks
from tasks.common import code_scope


def test_stage_tasks_bind_every_cached_task_to_one_root(tmp_path):
    t = stage_tasks(tmp_path / "a")
    assert stage_tasks(tmp_path / "a") is t  # one binding per root per process
    assert t.evaluate_chunk is t.evaluate_chunk  # each task bound once, then reused
    other = stage_tasks(tmp_path / "b")
    names = [n for n, v in vars(StageTasks).items() if hasattr(v, "task")]
    assert len(names) >= 16
    for name in names:
        declared, bound, moved = getattr(StageTasks, name), getattr(t, name), getattr(other, name)
        assert bound.cache_policy.results_dir == tmp_path / "a" / "prefect-results", name
        assert bound.cache_policy.lock_manager.lock_files_directory == (tmp_path / "a" / "prefect-locks").resolve()
        assert Path(bound.result_storage) == tmp_path / "a" / "prefect-results"
        assert moved.cache_policy.results_dir == tmp_path / "b" / "prefect-results"
        # the declared scope (code units, content-keyed reads, declared outputs) survives the binding
        assert code_scope(bound) == code_scope(declared) and bound.cache_policy.reads == declared.cache_policy.reads
        assert bound.cache_policy.outputs is declared.cache_policy.outputs
        assert bound.fn is declared.fn and bound.name == declared.name


def test_uncached_tasks_cannot_be_bound():
    from tasks.bound import _Bound
    from tasks.gai import ledger_task

    with pytest.raises(TypeError, match="stage1-ledger.*no ragrasp cache policy"):
        _Bound(ledger_task)


def _key(task, **inputs) -> str:
    """The cache key the task's policy computes for these inputs (what Prefect looks up)."""
    return task.cache_policy.compute_key(SimpleNamespace(task=task), inputs, {})


def test_bound_tasks_keep_the_declared_cache_key(tmp_path, tiny_profile_yaml):
    from ragrasp.config import load_profile

    prof = load_profile(tiny_profile_yaml)
    inputs = dict(cfg=prof.objects, manifest_path=tmp_path / "m.parquet")
    declared = _key(StageTasks.build_objects, **inputs)
    assert _key(stage_tasks(tmp_path / "x").build_objects, **inputs) == declared  # where records live: not the key
    assert _key(StageTasks.build_objects, **{**inputs, "manifest_path": tmp_path / "n.parquet"}) != declared


# ------------------------------------------------------------------------------------------------
# keyword / config-section inputs: equal inputs -> equal keys (also in another process); any change -> new key


def _inputs(root: Path) -> dict[str, tuple]:
    """(task, inputs) of the tasks whose positional lists became input models, with fixed values."""
    from ragrasp.gai.config import Stage2Config, Stage3Config
    from ragrasp.models.train_config import TrainConfig
    from ragrasp.sim.protocol import EvalProtocol
    from tasks.inputs import SampleSpec, TrainData

    data = TrainData(data_key="abc-0123456789abcdef", dataset_root=root / "ds", pointcloud_root=root / "pc",
                     train_scenes=("box_000/scale060", "cyl_001/scale060"), val_scenes=("cap_002/scale060",))  # fmt: skip
    spec = SampleSpec(scene_ids=("cap_002/scale060",), types=(1, 6), pointcloud_root=root / "pc", n=8, keep=2)
    ckpt = root / "ckpt.bin"  # evaluate-model keys the checkpoint's content
    if not ckpt.exists():
        root.mkdir(parents=True, exist_ok=True)
        ckpt.write_bytes(b"weights v1")
    return {
        "train": (StageTasks.train, dict(cfg=TrainConfig.preset_config("tiny"), data=data, out_dir=root / "m",
                                         completion=None)),  # fmt: skip
        "gai_sample": (StageTasks.gai_sample, dict(checkpoint=root / "c.pt", index_dir=root / "i", bank_root=root / "b",
                                                   spec=spec, cfg=Stage3Config(), source_name="dsucc",
                                                   out_root=root / "o")),  # fmt: skip
        "random_sample": (StageTasks.random_sample, dict(checkpoint=root / "c.pt", spec=spec, cfg=Stage3Config(),
                                                         mode="completion", out_root=root / "o")),  # fmt: skip
        "type_plans": (StageTasks.type_plans, dict(das_ckpt=root / "d", single_ckpt=root / "s", comp_ckpt=root / "c.pt",
                                                   index_dir=root / "i", ledger_path=root / "l", oracle_results=root / "r",
                                                   test_scenes=["cap_002/scale060"], pointcloud_root=root / "pc",
                                                   cfg=Stage2Config(), keep=2)),  # fmt: skip
        "random_sample_copy": (StageTasks.random_sample, dict(checkpoint=root / "c.pt", spec=spec.model_copy(),
                                                              cfg=Stage3Config(), mode="completion",
                                                              out_root=root / "o")),  # fmt: skip
        "evaluate_model": (StageTasks.evaluate_model, dict(checkpoint=ckpt, spec=spec, mode="base", objects_cfg=None,
                                                           protocol=EvalProtocol(), out_dir=root / "e",
                                                           data_key="abc-0123456789abcdef")),  # fmt: skip
        "protocol": (StageTasks.collect_scene, dict(checkpoint=root / "c.pt", objects_cfg=None, scene_id="box_000/scale060",
                                                    types=[1, 6], cfg=None, pointcloud_root=root / "pc",
                                                    succ_root=root / "succ", protocol=EvalProtocol())),  # fmt: skip
    }


def _keys(root: Path) -> dict[str, str]:
    return {name: _key(task, **inputs) for name, (task, inputs) in _inputs(root).items()}


def test_input_model_keys_are_stable_across_processes(tmp_path):
    import json
    import subprocess
    import sys

    here = _keys(tmp_path)
    assert here == _keys(tmp_path)  # rebuilt models, same values: same keys
    assert here["random_sample_copy"] == here["random_sample"]  # a copied spec keys like the original
    code = ("import json, sys; from pathlib import Path; sys.path[:0] = ['.', 'tests']; "
            "from tests.test_prefect_tasks import _keys; print(json.dumps(_keys(Path(sys.argv[1]))))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=300,
                         cwd=Path(__file__).resolve().parents[1], env={**__import__("os").environ, "OMP_NUM_THREADS": "1"})  # fmt: skip
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == here  # another run (process): the same keys


@pytest.mark.parametrize("name, field, value", [
    ("train", "data.data_key", "abc-fedcba9876543210"),
    ("train", "data.train_scenes", ("box_000/scale060",)),
    ("train", "data.val_scenes", ()),
    ("train", "data.pointcloud_root", Path("/elsewhere/pc")),
    ("train", "cfg.max_iter", 7),
    ("train", "completion", Path("/c/completion.pt")),
    ("gai_sample", "spec.n", 9),
    ("gai_sample", "spec.keep", 3),
    ("gai_sample", "spec.types", (1,)),
    ("gai_sample", "spec.types", {"cap_002/scale060": {1: 2}}),
    ("gai_sample", "spec.scene_ids", ("box_000/scale060",)),
    ("gai_sample", "cfg.n_retr", 5),
    ("gai_sample", "source_name", "stage0"),
    ("gai_sample", "bank_root", Path("/other/bank")),
    ("random_sample", "mode", "base"),
    ("evaluate_model", "spec.n", 9),
    ("evaluate_model", "mode", "completion"),
    ("evaluate_model", "data_key", "abc-fedcba9876543210"),
    ("type_plans", "cfg.taus", (0.5,)),
    ("type_plans", "cfg.float32_tau_one", False),
    ("type_plans", "cfg.seed", 1),
    ("type_plans", "cfg.selector", {"max_iter": 3}),
    ("type_plans", "keep", 3),
])  # fmt: skip
def test_any_changed_input_changes_the_key(tmp_path, name, field, value):
    task, inputs = _inputs(tmp_path)[name]
    before = _key(task, **inputs)
    head, _, rest = field.partition(".")
    new = inputs[head].model_copy(update={rest: value}) if rest else value
    assert _key(task, **{**inputs, head: new}) != before, field


def test_evaluate_model_keys_the_checkpoint_content_not_its_path(tmp_path):
    task, inputs = _inputs(tmp_path)["evaluate_model"]
    before = _key(task, **inputs)
    inputs["checkpoint"].write_bytes(b"weights v2")
    assert _key(task, **inputs) != before


def test_plan_specs_validate_and_keep_their_form(tmp_path):
    from pydantic import ValidationError

    from tasks.inputs import SampleSpec

    plan = SampleSpec(scene_ids=("a/s",), types={"a/s": {1: 2, 6: 1}}, pointcloud_root=tmp_path, n=4, keep=2)
    assert plan.type_ids() == {"a/s": {1: 2, 6: 1}}
    flat = SampleSpec(scene_ids=["a/s"], types=[6, 1], pointcloud_root=tmp_path, n=4, keep=2)
    assert flat.type_ids() == [6, 1] and flat.scene_ids == ("a/s",)
    with pytest.raises(ValidationError, match="keep"):
        SampleSpec(scene_ids=("a/s",), types=(1,), pointcloud_root=tmp_path, n=4, keep=0)
    with pytest.raises(ValidationError, match="extra"):
        SampleSpec(scene_ids=("a/s",), types=(1,), pointcloud_root=tmp_path, n=4, keep=1, budget=3)
