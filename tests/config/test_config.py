"""The training config: presets, exported copies, overrides and their errors, serialisation."""

import json
from dataclasses import fields, replace
from pathlib import Path

import pytest

from pushgrasp.config.presets import (
    PRESETS,
    apply_overrides,
    describe_keys,
    make_config,
    preset,
    with_agent_variant,
)
from pushgrasp.config.schema import (
    ConfigError,
    TrainConfig,
    config_from_dict,
    config_to_dict,
    load_config,
    save_config,
    valid_keys,
)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_presets_hold_what_the_issue_asks_for():
    paper, cpu, fast = preset("paper"), preset("cpu"), preset("fast")
    assert paper.network.trunk == "densenet121" and paper.heightmap_shape == (224, 224)
    assert paper.network.rotations == 16 and paper.replay.capacity == 580_000
    assert paper.training.learning_starts == 5000
    assert cpu.network.trunk == "densenet121" and cpu.heightmap_shape == (112, 112)
    assert fast.network.trunk == "fast" and fast.heightmap_shape == (112, 112)
    for cfg in (cpu, fast):
        assert cfg.network.precision == "auto" and cfg.network.channels_last
        assert cfg.replay.capacity == 20_000 and 50 <= cfg.training.learning_starts <= 200
    for cfg in (paper, cpu, fast):
        assert cfg.env.num_objects == 10 and cfg.env.scene == "random" and cfg.env.object_set == "blocks"
        assert cfg.env.max_actions == 10
        assert cfg.agent.network == cfg.network  # one source of truth


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_exported_preset_files_match_the_code(name):
    stale = f"configs/{name}.json is stale: re-export with pushgrasp.config.presets.export_presets('configs')"
    assert json.loads((CONFIGS / f"{name}.json").read_text()) == config_to_dict(preset(name)), stale
    assert load_config(CONFIGS / f"{name}.json") == preset(name)
    assert preset(str(CONFIGS / f"{name}.json")) == preset(name)  # --preset accepts a file too


@pytest.mark.parametrize("agent", ["medqn", "medqn-noattention", "medqn-noadvantage", "dqn", "medqn-auto"])
def test_config_round_trips_through_json(agent, tmp_path):
    cfg = make_config(
        "fast", agent=agent, overrides=['network.trunk_kwargs={"widths": [32, 32, 64, 64]}', "agent.lr=3e-4"]
    )
    assert config_from_dict(json.loads(json.dumps(config_to_dict(cfg)))) == cfg
    assert load_config(save_config(cfg, tmp_path / "config.json")) == cfg
    assert "network" not in config_to_dict(cfg)["agent"]


def test_overrides_parse_each_type():
    cfg = apply_overrides(
        preset("fast"),
        [
            "agent.lr=3e-4",
            "env.num_objects=5",
            "network.rotations=8",
            "network.attention=false",
            "network.canvas=96",
            "agent.grad_clip=none",
            "agent.adam_betas=0.9,0.99",
            'network.trunk_kwargs={"widths": [32, 32, 64, 64]}',
            "training.torch_threads=1",
            "env.robot=ur5",
        ],
    )
    assert cfg.agent.lr == 3e-4 and isinstance(cfg.agent.lr, float)
    assert cfg.env.num_objects == 5
    assert cfg.network.rotations == 8 and cfg.agent.network.rotations == 8
    assert cfg.network.attention is False and cfg.network.canvas == 96
    assert cfg.agent.grad_clip is None and cfg.agent.adam_betas == (0.9, 0.99)
    assert cfg.network.trunk_kwargs == {"widths": (32, 32, 64, 64)}
    assert cfg.training.torch_threads == 1 and cfg.env.robot == "ur5"
    assert apply_overrides(cfg, {"agent.lr": 1e-3}).agent.lr == 1e-3  # mappings too


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("agent.lrr=1", "did you mean lr"),
        ("agent.lrr=1", "valid agent keys: agent.gamma"),
        ("foo.bar=1", "sections ['env', 'network', 'agent', 'replay', 'training', 'distributed']"),
        ("foo.bar=1", "env.num_objects"),
        ("lr=1", "valid keys"),
        ("agent.network=x", "network.*"),
        ("agent.lr=fast", "agent.lr: expected a float, got 'fast'"),
        ("env.num_objects=2.5", "env.num_objects: expected an int"),
        ("network.attention=maybe", "expected a bool"),
        ("env.num_objects=0", "env.num_objects must be an integer >= 1, got 0"),
        ("network.rotations=3", "even number of rotations"),
        ("network.precision=fp8", "precision must be one of"),
        ("agent.lr", "must look like section.key=value"),
        ("network.trunk_kwargs=[1]", "expected a JSON object"),
    ],
)
def test_override_errors_are_clear(override, message):
    with pytest.raises(ConfigError) as error:
        apply_overrides(preset("fast"), [override])
    assert message in str(error.value)


def test_a_bad_override_changes_nothing():
    cfg = preset("fast")
    with pytest.raises(ConfigError):
        apply_overrides(cfg, ["agent.lr=1e-3", "agent.nope=1"])
    assert cfg == preset("fast")


def test_agent_variant_fixes_only_what_the_ablation_fixes():
    base = apply_overrides(preset("cpu"), ["agent.epsilon_decay_steps=123", "agent.lr=3e-4"])
    dqn = with_agent_variant(base, "dqn")
    assert dqn.agent_name == "dqn" and dqn.agent.eta == 0.0
    assert not dqn.network.attention and not dqn.network.dueling
    # kept: what the variant does not fix (the preset's, including the ME-DQN family's lr); reset: what it fixes
    assert dqn.agent.epsilon_decay_steps == 123 and dqn.network.trunk == "densenet121"
    assert dqn.network.precision == "auto" and dqn.replay.capacity == 20_000
    assert dqn.agent.lr == 3e-4
    vpg = with_agent_variant(base, "vpg")
    assert vpg.agent.lr == 1e-4 and vpg.agent.epsilon_action == "primitive"  # VPG fixes its own
    assert vpg.env.reward == "vpg" and vpg.replay.mode == "rank" and vpg.training.train_on_current
    assert vpg.agent.optimizer == "sgd" and vpg.network.separate_trunks
    featured = apply_overrides(base, ["network.rotate=features"])
    assert with_agent_variant(featured, "vpg").network.rotate == "input"  # VPG's own network
    assert with_agent_variant(featured, "dqn").network.rotate == "features"  # the ME-DQN family: the config's
    assert (
        with_agent_variant(with_agent_variant(featured, "vpg"), "medqn").network.rotate == "input"
    )  # preset's
    back = with_agent_variant(vpg, "medqn")  # switching back drops every VPG setting
    assert back.env.reward == "paper" and back.replay.mode == "proportional"
    assert not back.training.train_on_current
    assert back.agent == replace(preset("cpu").agent, epsilon_decay_steps=123)
    assert back.network == preset("cpu").network
    noatt = with_agent_variant(base, "medqn-noattention")
    assert not noatt.network.attention and noatt.network.dueling and noatt.agent.eta == 0.1
    assert not with_agent_variant(base, "medqn-noadvantage").network.dueling
    # preset → variant → overrides: an explicit override wins over the variant
    cfg = make_config("fast", agent="dqn", overrides=["agent.eta=0.05"], iterations=7, seed=3)
    assert cfg.agent.eta == 0.05 and cfg.training.iterations == 7 and cfg.training.seed == 3
    with pytest.raises(ConfigError, match="expected one of"):
        with_agent_variant(base, "ppo")


def test_dual_view_is_vpg_on_the_two_camera_rig_and_switching_away_restores_the_preset_heightmap():
    base = preset("fast")
    dual, vpg = with_agent_variant(base, "dual-view"), with_agent_variant(base, "vpg")
    assert dual.env.heightmap_source == "rig" and base.env.heightmap_source == "ortho"
    assert replace(dual, agent_name="vpg", env=replace(dual.env, heightmap_source="ortho")) == vpg
    assert with_agent_variant(dual, "medqn").env.heightmap_source == "ortho"
    # a heightmap the user chose stays with a variant that does not fix one
    camera = apply_overrides(base, ["env.heightmap_source=camera"])
    assert with_agent_variant(camera, "vpg").env.heightmap_source == "camera"
    assert make_config(
        "fast", agent="dual-view", overrides=["env.heightmap_source=camera"]
    ).env.heightmap_source == ("camera")


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(ConfigError, match=r"expected one of \['cpu', 'fast', 'paper'\]"):
        preset("gpu")


def test_keys_are_self_documenting():
    text = describe_keys(preset("fast"))
    for key in valid_keys():
        assert key in text
    assert "agent.network" not in valid_keys()
    assert "Actions before a training episode is cut off" in text  # env docstring
    assert "Discount γ" in text  # the agent engineer's MEDQNConfig docstrings
    assert "Gradient steps per iteration" in text
    assert "env.resolution (float) = 0.004" in text


def test_every_field_has_a_docstring():
    from pushgrasp.config import schema as module

    text = describe_keys()
    for section, cls in module.SECTIONS.items():
        if section in ("env", "replay", "training"):
            docs = module._field_docs(cls)
            assert {f.name for f in fields(cls)} <= set(docs), f"{section} has undocumented fields"
    assert text.count("\n    ") >= len(valid_keys()) - 15  # nearly every key prints a description


def test_registry_names_are_checked_before_work_starts():
    with pytest.raises(ValueError, match=r"env\.robot must be one of"):
        apply_overrides(preset("fast"), ["env.robot=panda"]).check_names()
    with pytest.raises(ValueError, match=r"network\.trunk must be one of"):
        apply_overrides(preset("fast"), ["network.trunk=resnet"]).check_names()
    with pytest.raises(ValueError, match=r"env\.appearance must be one of \['bright-specular', 'camera-off'"):
        apply_overrides(preset("fast"), ["env.appearance=marble"]).check_names()
    apply_overrides(preset("fast"), ["env.appearance=randomized"]).check_names()
    preset("paper").check_names()


def test_config_from_dict_rejects_unknown_entries():
    data = config_to_dict(preset("fast"))
    data["agent"]["bogus"] = 1
    with pytest.raises(ConfigError, match="unknown agent keys"):
        config_from_dict(data)
    with pytest.raises(ConfigError, match="format"):
        config_from_dict({**config_to_dict(preset("fast")), "format": "other/9"})
    assert isinstance(config_from_dict({}), TrainConfig)  # defaults
