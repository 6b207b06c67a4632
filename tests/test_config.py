import pytest

from ragrasp.config import load_profile
from ragrasp.errors import ConfigError
from ragrasp.profiles import builtin_profiles


def test_builtin_profiles_validate():
    assert {"tiny", "demo", "full"} <= set(builtin_profiles())
    for name in builtin_profiles():
        prof = load_profile(name)
        assert prof.name == name and prof.evaluation.protocol.timestep == 0.004
    demo = load_profile("demo")
    assert demo.objects.n_objects * len(demo.objects.scales) >= 100  # the demo set has >= 100 scenes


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


# ---------------------------------------------------------------------------------------------
# one typed config tree


def test_profile_reaches_the_synthesizer_settings():
    from ragrasp.synthesis.config import FitConfig, SynthesisConfig

    prof = load_profile("tiny")
    assert prof.synthesis.synthesizer == SynthesisConfig()  # the default changes nothing
    tuned = load_profile("tiny", {"name": "tuned", "synthesis": {"synthesizer": {
        "fit": {"iterations": 7}, "refine": {"outer": 9}, "qp_tol": 0.03}}})  # fmt: skip
    syn = tuned.synthesis.synthesizer
    assert isinstance(syn.fit, FitConfig) and syn.fit.iterations == 7 and syn.refine.outer == 9
    assert syn.qp_tol == 0.03 and syn.fit.n_rolls == FitConfig().n_rolls
    assert tuned.version_hash() != prof.version_hash()
    with pytest.raises(ConfigError, match="synthesis.synthesizer.fit.iteration.*iterations"):
        load_profile("tiny", {"synthesis": {"synthesizer": {"fit": {"iteration": 7}}}})


def test_train_overrides_are_typed_and_mean_what_the_dicts_meant():
    from flows.learning import train_configs
    from ragrasp.models.train_config import TrainConfig
    from ragrasp.models.train_settings import PRESETS
    from ragrasp.models.train_settings import PresetName
    from typing import get_args

    assert tuple(PRESETS) == get_args(PresetName)
    gai = load_profile("gai")
    ov = {"batch_size": 64, "n_points": 512, "max_iter": 800, "val_every": 160, "val_batches": 2, "ckpt_every": 160}
    assert gai.learning.train_overrides.as_dict() == ov
    old = TrainConfig.preset_config("demo", **{**ov, "model": {"kind": "nflow"}})  # what the dict override built
    assert train_configs(gai)["nflow"] == old and train_configs(gai)["nflow"].version_hash() == old.version_hash()
    tuned = load_profile("tiny", {"name": "tuned", "learning": {"train_overrides": {"max_iter": 6,
                                                                                  "model": {"flow_layers": 2}}}})
    cfgs = train_configs(tuned)
    assert cfgs["nflow"].max_iter == 6 and cfgs["nflow"].model.flow_layers == 2
    assert cfgs["diffusion"].max_iter == 6 and cfgs["diffusion"].model.kind == "diffusion"
    with pytest.raises(ConfigError, match="learning.train_overrides.max_iters.*max_iter"):
        load_profile("tiny", {"learning": {"train_overrides": {"max_iters": 6}}})
    with pytest.raises(ConfigError, match="learning.train_overrides.batch_size"):
        load_profile("tiny", {"learning": {"train_overrides": {"batch_size": 1}}})  # ge=2, as TrainConfig
    with pytest.raises(ConfigError, match="learning.preset"):
        load_profile("tiny", {"learning": {"preset": "huge"}})


def test_version_hash_is_defined_once():
    import hashlib
    import json

    from ragrasp.models.completion import CompletionRunConfig
    from ragrasp.models.train_config import TrainConfig
    from ragrasp.sim.protocol import EvalProtocol
    from ragrasp.validation import Versioned, config_hash

    from ragrasp.das.model import SelectorConfig

    for cfg in (load_profile("tiny"), TrainConfig(), TrainConfig().model, EvalProtocol(), CompletionRunConfig(),
                SelectorConfig()):  # fmt: skip
        assert isinstance(cfg, Versioned)
        assert "version_hash" not in type(cfg).__dict__  # nobody re-implements it
    p = EvalProtocol()
    want = hashlib.sha256(json.dumps(p.model_dump(mode="json"), sort_keys=True).encode()).hexdigest()[:16]
    assert p.version_hash() == config_hash(p.model_dump(mode="json")) == want  # the pre-refactor formula
    assert EvalProtocol(hold_checks=3).version_hash() != p.version_hash()
