"""The blind crowd and the paper's scenario generator (ttd_gym.crowd)."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from ttd_gym.config import CrowdConfig
from ttd_gym.crowd import Crowd, generate_crowd
from ttd_gym.errors import ConfigError, TTDGymError


@pytest.mark.parametrize("size", [8, 16, 24, 32])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generated_crowd_respects_the_scenario(size: int, seed: int) -> None:
    config = CrowdConfig(size=size)
    crowd = generate_crowd(config, np.random.default_rng(seed))
    assert len(crowd) == size
    x, y = crowd.positions[:, 0], crowd.positions[:, 1]
    assert np.all((4.0 <= x) & (x <= 14.0)) and np.all((-4.0 <= y) & (y <= 4.0))
    assert np.all(np.linalg.norm(crowd.positions, axis=1) > 4.0)  # outside the field of view
    gaps = np.linalg.norm(crowd.positions[:, None] - crowd.positions[None], axis=2)
    gaps[np.diag_indices(size)] = np.inf
    assert np.all(gaps >= 2 * config.person_radius)  # no overlaps
    np.testing.assert_array_equal(crowd.velocities[:, 0], -0.5)
    assert np.all((-0.2 <= crowd.velocities[:, 1]) & (crowd.velocities[:, 1] <= 0.2))
    assert np.unique(crowd.velocities[:, 1]).size == size  # really drawn, not constant
    assert crowd.radius == 0.5


def test_field_of_view_follows_robot_position_and_radius() -> None:
    config = CrowdConfig(size=24, area_x=(-6.0, 6.0), area_y=(-6.0, 6.0))
    crowd = generate_crowd(config, np.random.default_rng(3), fov_radius=3.0, robot_position=(1.0, -1.0))
    assert np.all(np.linalg.norm(crowd.positions - [1.0, -1.0], axis=1) > 3.0)


def test_overlap_allowed_when_configured() -> None:
    config = CrowdConfig(size=40, area_x=(4.0, 7.0), area_y=(-1.5, 1.5), allow_overlap=True)
    crowd = generate_crowd(config, np.random.default_rng(0))
    gaps = np.linalg.norm(crowd.positions[:, None] - crowd.positions[None], axis=2)
    gaps[np.diag_indices(40)] = np.inf
    assert np.min(gaps) < 1.0  # 40 discs of radius 0.5 cannot fit apart in 3 x 3 m^2


def test_exhausted_attempts_raise_a_clear_error() -> None:
    config = CrowdConfig(size=40, area_x=(4.0, 7.0), area_y=(-1.5, 1.5), max_attempts=5000)
    with pytest.raises(ConfigError, match="max_attempts") as info:
        generate_crowd(config, np.random.default_rng(0))
    assert isinstance(info.value, TTDGymError)
    assert "of 40 people" in str(info.value)


GENERATE = (
    "import numpy as np, sys\n"
    "from ttd_gym.config import CrowdConfig\n"
    "from ttd_gym.crowd import generate_crowd\n"
    "c = generate_crowd(CrowdConfig(size=32), np.random.default_rng(int(sys.argv[1])))\n"
    "sys.stdout.write(c.positions.tobytes().hex() + ' ' + c.velocities.tobytes().hex())\n"
)


def test_same_seed_gives_same_crowd_in_another_process() -> None:
    out = subprocess.run(
        [sys.executable, "-c", GENERATE, "1234"], capture_output=True, text=True, check=True, timeout=120
    ).stdout
    positions_hex, velocities_hex = out.split()
    here = generate_crowd(CrowdConfig(size=32), np.random.default_rng(1234))
    assert here.positions.tobytes().hex() == positions_hex
    assert here.velocities.tobytes().hex() == velocities_hex
    # and in this process, twice
    assert generate_crowd(CrowdConfig(size=32), np.random.default_rng(1234)) == here


def test_different_seeds_differ() -> None:
    a = generate_crowd(CrowdConfig(size=16), np.random.default_rng(1))
    b = generate_crowd(CrowdConfig(size=16), np.random.default_rng(2))
    assert a != b
    assert not np.any(np.all(a.positions == b.positions, axis=1))


def test_global_numpy_random_is_untouched() -> None:
    np.random.seed(99)
    np.random.random(3)
    _, key, pos, _, _ = np.random.get_state()
    generate_crowd(CrowdConfig(size=16), np.random.default_rng(5))
    _, key_after, pos_after, _, _ = np.random.get_state()
    np.testing.assert_array_equal(key_after, key)
    assert pos_after == pos  # nothing drawn from the global Mersenne Twister


def test_empty_crowd() -> None:
    crowd = generate_crowd(CrowdConfig(size=0), np.random.default_rng(0))
    assert len(crowd) == 0
    assert crowd.positions.shape == (0, 2) and crowd.velocities.shape == (0, 2)
    assert crowd.positions_at(3.0).shape == (0, 2)
    assert crowd == Crowd.empty()
    assert Crowd.from_people([], []) == Crowd.empty()


@pytest.mark.parametrize("rng", [0, None, np.random.RandomState(0), np.random])
def test_non_generator_rng_is_rejected(rng: object) -> None:
    with pytest.raises(ConfigError, match="numpy.random.Generator"):
        generate_crowd(CrowdConfig(size=4), rng)  # type: ignore[arg-type]


def test_generator_argument_checks() -> None:
    with pytest.raises(ConfigError, match="fov_radius"):
        generate_crowd(CrowdConfig(size=4), np.random.default_rng(0), fov_radius=-1.0)
    with pytest.raises(ConfigError, match="robot_position"):
        generate_crowd(CrowdConfig(size=4), np.random.default_rng(0), robot_position=(0.0,))
    with pytest.raises(ConfigError, match="CrowdConfig"):
        generate_crowd({"size": 4}, np.random.default_rng(0))  # type: ignore[arg-type]


# --- the Crowd container ---------------------------------------------------------------------


def test_positions_at_is_constant_velocity() -> None:
    crowd = Crowd.from_people([[1.0, 2.0], [3.0, -1.0]], [[-0.5, 0.1], [0.0, 0.2]], radius=0.4)
    np.testing.assert_allclose(crowd.positions_at(2.0), [[0.0, 2.2], [3.0, -0.6]])
    many = crowd.positions_at(np.array([0.0, 1.0, 2.0]))
    assert many.shape == (3, 2, 2)
    np.testing.assert_allclose(many[1], [[0.5, 2.1], [3.0, -0.8]])
    assert crowd.radius == 0.4


def test_from_people_single_pair_and_validation() -> None:
    one = Crowd.from_people((1.0, 2.0), (0.0, -0.5))
    assert len(one) == 1
    np.testing.assert_array_equal(one.positions, [[1.0, 2.0]])
    with pytest.raises(ConfigError, match="one velocity per position"):
        Crowd.from_people([[0, 0], [1, 1]], [[0, 0]])
    with pytest.raises(ConfigError, match="finite"):
        Crowd.from_people([[np.nan, 0.0]], [[0.0, 0.0]])
    with pytest.raises(ConfigError, match="shape"):
        Crowd.from_people([[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0]])
    with pytest.raises(ConfigError, match="pairs"):
        Crowd.from_people([["a", "b"]], [[0.0, 0.0]])
    with pytest.raises(ConfigError, match=r"Crowd.radius must be > 0, got -0.5"):
        Crowd.from_people([[0.0, 0.0]], [[0.0, 0.0]], radius=-0.5)


def test_crowd_validation_and_immutability() -> None:
    with pytest.raises(ConfigError, match=r"Crowd.velocities must have shape \(2, 2\)"):
        Crowd(np.zeros((2, 2)), np.zeros((3, 2)))
    with pytest.raises(ConfigError, match="Crowd.positions"):
        Crowd(np.full((1, 2), np.inf), np.zeros((1, 2)))
    with pytest.raises(ConfigError, match="Crowd.radius"):
        Crowd(np.zeros((1, 2)), np.zeros((1, 2)), radius=float("nan"))
    crowd = Crowd(np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(ValueError):
        crowd.positions[0, 0] = 1.0  # read-only
    with pytest.raises(dataclasses.FrozenInstanceError):
        crowd.radius = 1.0  # type: ignore[misc]
    with pytest.raises(ConfigError, match="Crowd.radius"):
        dataclasses.replace(crowd, radius=0.0)


def test_equality_is_exact() -> None:
    a = Crowd.from_people([[1.0, 2.0]], [[0.0, 0.0]])
    assert a == Crowd.from_people([[1.0, 2.0]], [[0.0, 0.0]])
    assert a != Crowd.from_people([[1.0, 2.0 + 1e-15]], [[0.0, 0.0]])
    assert a != Crowd.from_people([[1.0, 2.0]], [[0.0, 0.0]], radius=0.6)
    assert a != "crowd"
