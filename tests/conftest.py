import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("DO_NOT_TRACK", "1")
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")


@pytest.fixture(scope="session")
def prefect_harness():
    """One Prefect test server for the whole run (~11 s), only for tests that run flows."""
    from prefect.testing.utilities import prefect_test_harness

    with prefect_test_harness(server_startup_timeout=120):
        yield


@pytest.fixture
def tiny_profile_yaml(tmp_path):
    """A 2-scene profile whose artifacts all live under tmp_path."""
    path = tmp_path / "profile.yaml"
    path.write_text(
        f"""name: testrun
storage_root: {tmp_path / 'storage'}
objects: {{source: procedural, n_objects: 2, seed: 0, kinds: [box, cylinder], scales: [0.06]}}
perception: {{n_views: 2, n_points: 512, backend: multiray}}
builtin_grasps: {{per_scene: 2, seed: 0}}
evaluation: {{workers: 1, grasps_per_task: 2}}
"""
    )
    return path


@pytest.fixture(scope="module")
def torch_one_thread():
    """Many small torch ops: intra-op threads only add overhead and contention on 2 cores (restored after)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
