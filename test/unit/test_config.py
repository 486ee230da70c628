"""The one typed, validated configuration: bad values raise named errors."""

from __future__ import annotations

import re
from dataclasses import fields

import pytest

from multicam_policy.config import default_config
from multicam_sim.config import ConfigError, SceneConfig

from helpers.repo import ROOT


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("fps", 0, "> 0"),
        ("fps", float("nan"), "> 0"),
        ("frames", 2.5, "whole number"),
        ("reward_weights", [0.5, 0.5, 0.1], "sum to 1"),
        ("reward_weights", [1.0, 0.0, 0.0], "(0, 1)"),
        ("fov_half_angle_deg", 95.0, "(0, 90)"),
        ("depth_min_mm", 300.0, "below depth_max_mm"),
        ("view_intensity", 100, "uint8"),
        ("min_separation_mm", 30.0, "start triangle"),
        ("tool_hover_mm", [10.0, 2.0], "range"),
        ("pitch_mm", "half", "number"),
        ("motion_penalty_scale", -0.2, "> 0"),
    ],
)
def test_invalid_value_names_the_parameter_and_the_reason(name, value, reason):
    with pytest.raises(ConfigError) as caught:
        SceneConfig().replace(**{name: value})
    assert caught.value.name == name
    assert reason in str(caught.value)
    assert name in str(caught.value)


def test_unknown_parameter_is_refused():
    with pytest.raises(ConfigError, match="unknown parameter"):
        SceneConfig.from_dict({"kappa_r": 50})


def test_round_trip_through_a_dict_keeps_every_value():
    config = SceneConfig(fps=25, reward_weights=(0.6, 0.2, 0.2))
    assert SceneConfig.from_dict(config.to_dict()) == config
    assert config.dt_s == pytest.approx(0.04)


def test_exponent_numbers_are_numbers_in_overrides_and_config_files(tmp_path):
    from multicam_bringup.commands.train import parse_overrides
    from multicam_sim.config import scene_config_file

    parsed = parse_overrides(["learning_rate=3e-4", "w=[1E-1, 0.25]", "n=20", "flag=true"])
    assert parsed == {"learning_rate": 0.0003, "w": [0.1, 0.25], "n": 20, "flag": True}
    path = tmp_path / "scene.yaml"
    path.write_text("motion_penalty_scale: 5e-1\n")
    assert scene_config_file(str(path)).motion_penalty_scale == 0.5


def test_the_hyperparameter_table_in_the_training_docs_matches_the_defaults():
    text = (ROOT / "docs" / "training.md").read_text()
    table = dict(re.findall(r"^\| `(\w+)` \| ([^|]+?) \|", text, flags=re.MULTILINE))
    config = default_config("c3")
    names = [f.name for f in fields(config)]
    assert sorted(table) == sorted(names)  # every field documented, nothing extra
    for name in names:
        value, documented = getattr(config, name), table[name].replace(" ", "").lower()
        if isinstance(value, bool):
            assert documented == str(value).lower(), name
        else:
            assert float(documented) == pytest.approx(value), name
