import pytest

from ragrasp.config import builtin_profiles, load_profile
from ragrasp.errors import ConfigError


def test_builtin_profiles_validate():
    assert {"tiny", "demo", "full"} <= set(builtin_profiles())
    for name in builtin_profiles():
        prof = load_profile(name)
        assert prof.name == name and prof.evaluation.protocol.timestep == 0.004
    demo = load_profile("demo")
    assert demo.objects.n_objects * len(demo.objects.scales) >= 200  # the demo set has >= 200 scenes


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"objectz": {}}, "unknown key 'objectz'"),
        ({"objects": {"n_object": 3}}, "unknown key 'objects.n_object'.*n_objects"),
        ({"evaluation": {"protocol": {"timestepp": 1}}}, "evaluation.protocol.timestepp.*timestep"),
        ({"perception": {"backend": "opengl"}}, "perception.backend"),
    ],
)
def test_bad_keys_and_values_are_named(overrides, message):
    with pytest.raises(ConfigError, match=message):
        load_profile("tiny", overrides)


def test_unknown_profile_lists_choices():
    with pytest.raises(ConfigError, match="built-in profiles.*tiny"):
        load_profile("does-not-exist")


def test_yaml_file_and_hash(tmp_path, tiny_profile_yaml):
    prof = load_profile(tiny_profile_yaml)
    assert prof.name == "testrun" and prof.root == tmp_path / "storage"
    assert prof.version_hash() != load_profile(tiny_profile_yaml, {"builtin_grasps": {"seed": 1}}).version_hash()
    bad = tmp_path / "bad.yaml"
    bad.write_text("- just\n- a list\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_profile(bad)
