"""Validated configuration: bad values raise ConfigError naming field, value and what is allowed."""

from __future__ import annotations

import dataclasses
import math

import pytest

from ttd_gym.config import (
    PRESETS,
    CrowdConfig,
    Discretisation,
    PerceptionConfig,
    RobotConfig,
    preset,
    preset_names,
)
from ttd_gym.errors import ConfigError, TTDGymError
from ttd_gym.validation import from_mapping

NAN = float("nan")

# (class, field, bad value, text naming the value, text stating what is allowed)
BAD = [
    (RobotConfig, "radius", -0.5, "-0.5", "> 0"),
    (RobotConfig, "radius", 0.0, "0.0", "> 0"),
    (RobotConfig, "com_height", NAN, "nan", "finite real number"),
    (RobotConfig, "gravity", "9.81", "'9.81'", "finite real number"),
    (RobotConfig, "cop_margin", -0.01, "-0.01", ">= 0"),
    (RobotConfig, "cop_margin", 0.07, "0.07", "< half the smallest sole dimension"),
    (RobotConfig, "foot_separation", True, "True", "finite real number"),
    (Discretisation, "period", 0.0, "0.0", "> 0"),
    (Discretisation, "period", -0.1, "-0.1", "> 0"),
    (Discretisation, "period", math.inf, "inf", "finite real number"),
    (Discretisation, "horizon", 0, "0", ">= 1"),
    (Discretisation, "horizon", 16.0, "16.0", "an integer"),
    (Discretisation, "samples_per_step", 0, "0", ">= 1"),
    (Discretisation, "initial_double_support", 0, "0", ">= 1"),
    (Discretisation, "name", "", "''", "a non-empty string"),
    (CrowdConfig, "size", -1, "-1", ">= 0"),
    (CrowdConfig, "size", 8.5, "8.5", "an integer"),
    (CrowdConfig, "person_radius", -0.5, "-0.5", "> 0"),
    (CrowdConfig, "velocity_x", NAN, "nan", "finite real number"),
    (CrowdConfig, "allow_overlap", "no", "'no'", "True or False"),
    (CrowdConfig, "max_attempts", 0, "0", ">= 1"),
    (PerceptionConfig, "fov_radius", 0.0, "0.0", "> 0"),
    (PerceptionConfig, "position_error", -0.15, "-0.15", ">= 0"),
    (PerceptionConfig, "velocity_error", NAN, "nan", "finite real number"),
    (PerceptionConfig, "error_model", "gaussian", "'gaussian'", "['fixed', 'disc']"),
]


@pytest.mark.parametrize("cls, field, value, value_text, allowed", BAD, ids=lambda v: repr(v)[:20])
def test_bad_value_raises_config_error_naming_field_value_and_allowed(
    cls, field, value, value_text, allowed
) -> None:
    with pytest.raises(ConfigError) as info:
        cls(**{field: value})
    message = str(info.value)
    assert f"{cls.__name__}.{field}" in message
    assert value_text in message
    assert allowed in message
    assert isinstance(info.value, TTDGymError) and isinstance(info.value, ValueError)


@pytest.mark.parametrize(
    "cls, field, value, where, allowed",
    [
        (RobotConfig, "sole_size", (0.2, -0.1), "RobotConfig.sole_size[1]", "> 0"),
        (RobotConfig, "sole_size", 0.2, "RobotConfig.sole_size", "a pair of numbers"),
        (RobotConfig, "step_x", (0.5, 0.1), "RobotConfig.step_x", "low < high"),
        (RobotConfig, "step_y", (-0.1, 0.4), "RobotConfig.step_y[0]", "> 0 (legs must never cross)"),
        (CrowdConfig, "area_x", (14.0, 4.0), "CrowdConfig.area_x", "low < high"),
        (CrowdConfig, "area_y", (0.0, NAN), "CrowdConfig.area_y[1]", "finite real number"),
        (CrowdConfig, "velocity_y", (0.2, -0.2), "CrowdConfig.velocity_y", "low <= high"),
    ],
)
def test_bad_pairs_and_intervals(cls, field, value, where, allowed) -> None:
    with pytest.raises(ConfigError) as info:
        cls(**{field: value})
    assert where in str(info.value) and allowed in str(info.value)


def test_replace_revalidates() -> None:
    with pytest.raises(ConfigError, match=r"RobotConfig.radius must be > 0, got -1.0"):
        dataclasses.replace(RobotConfig(), radius=-1.0)
    with pytest.raises(ConfigError, match="Discretisation.period"):
        dataclasses.replace(preset("fine"), period=0.0)
    with pytest.raises(ConfigError, match="Discretisation.horizon"):
        dataclasses.replace(preset("paper"), horizon=0)
    with pytest.raises(ConfigError, match="CrowdConfig.size"):
        dataclasses.replace(CrowdConfig(), size=-3)
    with pytest.raises(ConfigError, match="PerceptionConfig.error_model"):
        dataclasses.replace(PerceptionConfig(), error_model="fixd")
    assert dataclasses.replace(CrowdConfig(), size=32).size == 32


def test_configs_are_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        RobotConfig().radius = 1.0  # type: ignore[misc]


def test_unknown_preset_suggests_the_closest() -> None:
    with pytest.raises(ConfigError, match=r"preset must be one of \['fine', 'paper'\], got 'papr'; did you mean 'paper'"):
        preset("papr")
    with pytest.raises(ConfigError, match="preset"):
        preset(1.0)  # type: ignore[arg-type]
    custom = Discretisation(name="mine", period=0.2)
    assert preset(custom) is custom


def test_unknown_field_suggests_the_closest() -> None:
    with pytest.raises(ConfigError, match="unknown CrowdConfig field 'sise'; did you mean 'size'"):
        from_mapping(CrowdConfig, {"sise": 8})
    assert from_mapping(CrowdConfig, {"size": 8}) == CrowdConfig(size=8)


def test_presets_have_the_specs_numbers() -> None:
    assert preset_names() == ["fine", "paper"]
    fine, paper = PRESETS["fine"], PRESETS["paper"]
    assert (fine.period, fine.horizon, fine.samples_per_step) == (0.1, 16, 8)
    assert fine.horizon_time == pytest.approx(1.6)
    assert Discretisation() == fine  # fine is the default
    assert (paper.period, paper.horizon, paper.samples_per_step) == (1.0, 16, 1)
    assert paper.horizon_time == pytest.approx(16.0)
    assert fine.initial_double_support >= 1 and paper.initial_double_support >= 1


def test_defaults_have_the_specs_numbers() -> None:
    robot = RobotConfig()
    assert robot.com_height == 0.814 and robot.gravity == 9.81 and robot.radius == 0.5
    assert robot.omega == pytest.approx(3.4715, abs=1e-4)
    assert robot.sole_size == (0.2172, 0.138)
    assert robot.cop_half_size == pytest.approx((0.0686, 0.029))
    assert robot.com_half_size == (0.3, 0.2)
    crowd = CrowdConfig()
    assert crowd.person_radius == 0.5
    assert crowd.area_x == (4.0, 14.0) and crowd.area_y == (-4.0, 4.0)
    assert crowd.velocity_x == -0.5 and crowd.velocity_y == (-0.2, 0.2)
    assert not crowd.allow_overlap
    perception = PerceptionConfig()
    assert perception.fov_radius == 4.0 and perception.error_model == "fixed"
    assert perception.position_error == 0.0 and perception.velocity_error == 0.0
    for ep in (0.0, 0.15, 0.30):
        for ev in (0.0, 0.05, 0.10):
            PerceptionConfig(position_error=ep, velocity_error=ev)  # the paper's grid is valid
    for size in (0, 8, 16, 24, 32):
        CrowdConfig(size=size)
