"""Severity metrics (SPEC 9) against hand-computed values."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from evaluation.severity import (
    CHEST,
    BodyRegion,
    impact_energy,
    permissible_speed,
    reduced_mass,
    severity_table,
)
from ttd_gym.errors import ConfigError


def test_reduced_mass_energy_and_the_chest_speed_by_hand() -> None:
    mu = 58.0 * 40.0 / 98.0  # 23.673... kg
    assert reduced_mass() == pytest.approx(mu, rel=1e-15)
    assert impact_energy(0.5) == pytest.approx(0.5 * mu * 0.25, rel=1e-15)  # 2.959 J
    assert permissible_speed() == pytest.approx(280.0 / math.sqrt(mu * 25e3), rel=1e-15)
    assert permissible_speed() == pytest.approx(0.364, abs=1e-3)
    # a light region of the standard's kind (values given by the user): higher permissible speed
    hand = BodyRegion("hand", transient_force=280.0, spring_constant=75e3, effective_mass=0.6)
    mu_hand = 58.0 * 0.6 / 58.6
    assert permissible_speed(hand) == pytest.approx(280.0 / math.sqrt(mu_hand * 75e3), rel=1e-15)
    np.testing.assert_array_equal(impact_energy(np.array([np.nan])), [np.nan])


def test_severity_table_counts_collisions_above_the_limit() -> None:
    df = pd.DataFrame({
        "policy": ["a"] * 4 + ["b"] * 2,
        "collided": [True, True, True, False, True, False],
        "normal_speed": [0.2, 0.5, 0.4, np.nan, 0.1, np.nan],
    })
    t = severity_table(df)
    mu = reduced_mass()
    assert t.loc["a", "collisions"] == 3 and t.loc["b", "collisions"] == 1
    assert t.loc["a", "max energy [J]"] == pytest.approx(0.5 * mu * 0.25)
    assert t.loc["a", "mean energy [J]"] == pytest.approx(0.5 * mu * (0.04 + 0.25 + 0.16) / 3)
    col = [c for c in t.columns if c.startswith("above")][0]
    assert t.loc["a", col] == pytest.approx(200.0 / 3)  # 0.5 and 0.4 close faster than 0.364
    assert t.loc["b", col] == 0.0
    assert 0.0 <= t.loc["b", "95 % low"] <= t.loc["b", "95 % high"] <= 100.0


@pytest.mark.parametrize("kwargs", [{"transient_force": 0.0}, {"spring_constant": -1.0},
                                    {"effective_mass": float("nan")}])
def test_bad_regions_are_named(kwargs) -> None:
    values = {"name": "x", "transient_force": 1.0, "spring_constant": 1.0, "effective_mass": 1.0, **kwargs}
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        BodyRegion(**values)
    with pytest.raises(ConfigError, match="robot_mass"):
        reduced_mass(robot_mass=0.0)
    assert CHEST.spring_constant == 25e3
