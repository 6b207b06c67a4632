"""learning.device (issue #34, item 4): auto / cpu / cuda resolved once, CPU the default and the same
hashes as before devices existed, the noise drawn on the CPU on every device, and the GPU check script
a dry run on a machine without CUDA."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from ragrasp.config import load_profile
from ragrasp.errors import ConfigError
from ragrasp.models import device as dev
from ragrasp.models.train_config import TrainConfig

ROOT = Path(__file__).resolve().parents[1]


def test_auto_picks_cuda_only_when_torch_sees_it(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert dev.resolve_device("auto") == "cpu" and dev.resolve_device("cpu") == "cpu"
    with pytest.raises(RuntimeError, match="torch sees no CUDA device"):
        dev.resolve_device("cuda")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert dev.resolve_device("auto") == "cuda" and dev.resolve_device("cuda") == "cuda"


def test_cpu_keeps_every_hash_and_cuda_changes_it():
    """A CPU run keys its caches, checkpoints and model tags as before `device` existed; a CUDA run
    (other floats) gets its own."""
    tiny = load_profile("tiny")
    assert tiny.learning.device == "cpu" and "device" not in tiny.hash_payload()["learning"]
    assert load_profile("tiny", {"learning": {"device": "cpu"}}).version_hash() == tiny.version_hash()
    named = load_profile("tiny", {"name": "tiny_dev"})
    assert load_profile("tiny", {"name": "tiny_dev", "learning": {"device": "auto"}}).version_hash() != named.version_hash()
    cfg = TrainConfig.preset_config("tiny")
    assert "device" not in cfg.hash_payload()
    assert cfg.model_copy(update={"device": "cuda"}).version_hash() != cfg.version_hash()
    from ragrasp.das import SelectorConfig

    assert "device" not in SelectorConfig().hash_payload()
    assert SelectorConfig(device="cuda").version_hash() != SelectorConfig().version_hash()


def test_bad_device_is_a_config_error_and_overrides_cannot_set_it():
    with pytest.raises(ConfigError, match="learning.device"):
        load_profile("tiny", {"learning": {"device": "gpu"}})
    with pytest.raises(ConfigError, match="device"):  # one place sets it: learning.device
        load_profile("tiny", {"learning": {"train_overrides": {"device": "cuda"}}})


def test_training_configs_carry_the_resolved_device(monkeypatch):
    from flows.learning import train_configs

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    cfgs = train_configs(load_profile("tiny", {"name": "tiny_dev", "learning": {"device": "auto"}}))
    assert {c.device for c in cfgs.values()} == {"cpu"} and cfgs["nflow"].fit_config().device == "cpu"


def test_draws_come_from_the_cpu_generator_wherever_they_go():
    """The same numbers as torch's own draw on the CPU, so a CUDA run sees the CPU run's noise."""
    a = dev.randn((5, 3), torch.Generator().manual_seed(3), torch.float64, "cpu")
    b = torch.randn((5, 3), generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    assert torch.equal(a, b)
    c = dev.randint(7, (9,), torch.Generator().manual_seed(1), "cpu")
    assert torch.equal(c, torch.randint(0, 7, (9,), generator=torch.Generator().manual_seed(1)))


def test_device_check_is_a_dry_run_without_cuda():
    env = {**os.environ, "PYTHONPATH": str(ROOT), "RAGRASP_VENV": str(Path(sys.executable).parents[1]),
           "CUDA_VISIBLE_DEVICES": ""}  # fmt: skip
    out = subprocess.run(["bash", str(ROOT / "scripts" / "device_check.sh")], env=env, capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert "dry run" in out.stdout and "training: tiny nflow + diffusion" in out.stdout
    assert "inversion" in out.stdout and "sampling" in out.stdout
