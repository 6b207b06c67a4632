"""Lazy package exports (`ragrasp.lazy`): reading a profile imports no heavy library, and every name a
package exports still resolves to the object its module defines.

Why a subprocess: the test session has long imported everything; only a fresh interpreter shows what
an import costs a user's `ragrasp grasp` or `ragrasp --help`.
"""

from __future__ import annotations

import importlib
import json
import pkgutil
import subprocess
import sys

import pytest

LAZY_PACKAGES = ("ragrasp.objects", "ragrasp.dataset", "ragrasp.hand", "ragrasp.perception", "ragrasp.das",
                 "ragrasp.inference")  # fmt: skip
HEAVY = ("torch", "trimesh", "scipy", "zarr", "mujoco", "networkx", "pyarrow", "matplotlib", "pandas", "numcodecs")


def _fresh_modules(code: str) -> set[str]:
    probe = f"import sys, json\n{code}\nprint(json.dumps(sorted(m.split('.')[0] for m in sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True).stdout
    return set(json.loads(out.splitlines()[-1]))


def test_reading_a_profile_imports_no_heavy_library():
    """`ragrasp.config` + a profile load: before the lazy inits this pulled in trimesh (objects),
    zarr (dataset via synthesis.fit), scipy, networkx and MuJoCo (hand)."""
    loaded = _fresh_modules("from ragrasp.config import load_profile\nload_profile('tiny')")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_grasp_argument_checks_import_no_heavy_library():
    """What `ragrasp grasp` imports before its work (argument, input-kind and output checks)."""
    loaded = _fresh_modules("import ragrasp.cli, ragrasp.inference.cli, ragrasp.inference.inputs, "
                            "ragrasp.inference.outputs, ragrasp.inference.request, ragrasp.inference.runs")  # fmt: skip
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


@pytest.mark.parametrize("package", LAZY_PACKAGES)
def test_every_exported_name_resolves_to_its_module_object(package):
    pkg = importlib.import_module(package)
    where = pkg._WHERE
    assert pkg.__all__ == sorted(where)
    # a name that is also a submodule's would be shadowed by the submodule once anything imports it
    # (``ragrasp.perception.resample`` the function vs the module), so the package may not export it
    submodules = {m.name for m in pkgutil.iter_modules(pkg.__path__)}
    assert not set(where) & submodules, sorted(set(where) & submodules)
    for name, module in where.items():
        defined = getattr(importlib.import_module(f"{package}.{module}"), name)
        assert getattr(pkg, name) is defined, f"{package}.{name}"
        assert name in dir(pkg)
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        pkg.not_a_name  # noqa: B018


def test_loading_a_run_and_reading_views_import_no_renderer():
    """What `ragrasp grasp`'s main process runs (the companion renders): the models, GAI sampling, stored
    views and the heads' joint limits. They imported MuJoCo and OpenGL for a seed hash
    (`perception.partial_cloud.derive_seed`) and for joint limits (a compiled hand model)."""
    loaded = _fresh_modules("import ragrasp.models.sampling, ragrasp.gai.sampler, ragrasp.gai.retrieve, "
                            "ragrasp.perception.store, ragrasp.inference.pipeline\n"
                            "from ragrasp.hand.limits import joint_limits\njoint_limits()")  # fmt: skip
    renderers = loaded & {"mujoco", "OpenGL", "trimesh", "scipy"}
    assert not renderers, sorted(renderers)
