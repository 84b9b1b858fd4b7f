"""The env step's fast paths give exactly what the general code they replace gives.

Each helper below has a plainer form (``np.linspace``, ``np.stack``, ``np.outer``, the two public
geometry functions, the validating constructors); these tests compare the two bit for bit and check
that the validation of user input still raises (and warns about nothing else).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from ttd_gym._entry_kernel import frozen
from ttd_gym.config import PerceptionConfig
from ttd_gym.crowd import Crowd
from ttd_gym.crowd_models.base import PeopleMotion
from ttd_gym.errors import ConfigError
from ttd_gym.geometry import (
    _sample_times,
    clearance_motion,
    contact_and_clearance_motion,
    first_contact_motion,
)
from ttd_gym.perception import draw_errors
from ttd_gym.robot.lipm import LIPMTrajectory
from ttd_gym.robot.plant import RobotState
from ttd_gym.validation import check_array, check_finite


def test_check_array_and_check_finite_keep_their_errors_and_raise_no_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for bad in ([np.inf, -np.inf], [np.nan, 1.0], [1.0, np.inf]):
            with pytest.raises(ConfigError, match="finite"):
                check_array("x", bad, (2,))
        big = check_array("x", [1e308, 1e308], (2,))  # finite, though its sum overflows
        assert big.tolist() == [1e308, 1e308]
        with pytest.raises(ConfigError, match="shape"):
            check_array("x", np.zeros((3, 2)), (None, 3))
        with pytest.raises(ConfigError, match="shape"):
            check_array("x", np.zeros(3), (None, 2))
        for bad in (math.inf, math.nan, True, "1.0", None):
            with pytest.raises(ConfigError, match="finite real"):
                check_finite("x", bad)
        assert check_finite("x", 0.25) == 0.25
        assert type(check_finite("x", np.float64(0.25))) is float
        assert check_finite("x", 3) == 3.0


def test_frozen_returns_read_only_float64_arrays_without_touching_its_argument() -> None:
    writable = np.arange(6.0).reshape(3, 2)
    view = frozen(writable)
    assert not view.flags.writeable and writable.flags.writeable and np.shares_memory(view, writable)
    assert frozen(view) is view  # already read-only C-contiguous float64
    strided = frozen(writable[:, 0])
    assert strided.flags.c_contiguous and not strided.flags.writeable
    assert strided.tolist() == [0.0, 2.0, 4.0]
    assert frozen(np.arange(3)).dtype == np.float64
    assert frozen(np.array(2.0)).shape == (1,)  # as np.ascontiguousarray


@pytest.mark.parametrize("a, b, dt", [(0.0, 0.1, 0.01), (1.3, 1.4, 0.01), (19.9, 20.0, 0.01), (0.0, 1.0, 0.01),
                                      (3.0, 3.0, 0.01), (2.0, 2.0 + 1e-300, 0.01), (0.0, 0.37, 0.03),
                                      (5.0, 6.0, 1.0), (0.0, 100.0, 0.01), (1e-310, 3e-310, 1e-311)])
def test_sample_times_are_linspace_bit_for_bit(a: float, b: float, dt: float) -> None:
    count = max(1, math.ceil((b - a) / dt - 1e-9))
    for _ in range(2):  # the first call fills the cache, the second uses it
        got = _sample_times(a, b, dt)
        want = np.linspace(a, b, count + 1)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()


@pytest.mark.parametrize("model", ["fixed", "disc"])
def test_draw_errors_are_magnitude_times_stacked_cos_sin(model: str) -> None:
    config = PerceptionConfig(position_error=0.15, velocity_error=0.05, error_model=model)
    for size in (0, 1, 7, 16, 33):
        z_err, v_err = draw_errors(size, config, np.random.default_rng(size))
        u = np.random.default_rng(size).random((size, 4))
        angle_p, angle_v = 2.0 * math.pi * u[:, 0], 2.0 * math.pi * u[:, 1]
        if model == "disc":
            mag_p, mag_v = 0.15 * np.sqrt(u[:, 2]), 0.05 * np.sqrt(u[:, 3])
        else:
            mag_p, mag_v = np.full(size, 0.15), np.full(size, 0.05)
        want_z = mag_p[:, None] * np.stack([np.cos(angle_p), np.sin(angle_p)], axis=1)
        want_v = mag_v[:, None] * np.stack([np.cos(angle_v), np.sin(angle_v)], axis=1)
        assert z_err.shape == want_z.shape and z_err.tobytes() == want_z.tobytes()
        assert v_err.shape == want_v.shape and v_err.tobytes() == want_v.tobytes()


def _motion(rng: np.random.Generator, t0: float, t1: float, people: int) -> PeopleMotion:
    origins = rng.uniform(-1.5, 1.5, (1, people, 2))
    velocities = rng.uniform(-1.0, 1.0, (1, people, 2))
    return PeopleMotion(np.array([t0, t1]), np.zeros(1), origins, velocities, 0.3)


@pytest.mark.parametrize("seed", range(30))
def test_contact_and_clearance_motion_is_the_two_public_functions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    t0 = float(rng.uniform(0.0, 10.0))
    state = rng.normal(0.0, [[0.3, 0.3], [0.5, 0.5], [2.0, 2.0]])
    trajectory = LIPMTrajectory(np.array([t0, t0 + 0.1]), state[None], rng.normal(0.0, 0.5, (1, 2)), 3.0)
    motion = _motion(rng, t0, t0 + 0.1, int(rng.integers(0, 6)))
    contact, clear = contact_and_clearance_motion(trajectory, motion, 0.3)
    assert contact == first_contact_motion(trajectory, motion, 0.3)
    want = clearance_motion(trajectory, motion, 0.3)
    assert clear == want or (math.isinf(clear) and math.isinf(want))
    with pytest.raises(ConfigError, match="PeopleMotion"):
        contact_and_clearance_motion(trajectory, Crowd.empty(), 0.3)  # type: ignore[arg-type]
    late = _motion(rng, t0 + 1.0, t0 + 1.1, 2)
    with pytest.raises(ConfigError, match="window"):
        contact_and_clearance_motion(trajectory, late, 0.3)


def test_owning_robot_state_is_the_validated_one() -> None:
    com, feet = np.arange(6.0).reshape(3, 2), np.arange(4.0).reshape(2, 2)
    owning = RobotState._owning(1.5, com.copy(), feet.copy(), 7)
    checked = RobotState(time=1.5, com=com, feet=feet, phase=7)
    assert owning == checked
    assert not owning.com.flags.writeable and not owning.feet.flags.writeable


def test_filled_keeps_signed_zeros_apart_and_fills_floats() -> None:
    from ttd_gym.geometry import _filled

    plus, minus = _filled(3, 0.0), _filled(3, -0.0)
    assert plus.tobytes() == np.zeros(3).tobytes() and minus.tobytes() == np.full(3, -0.0).tobytes()
    assert _filled(2, True).dtype == np.float64 and _filled(2, 1.0).tolist() == [1.0, 1.0]
    assert not plus.flags.writeable


def test_the_blind_crowds_burden_is_zero_as_the_full_computation_says() -> None:
    """World skips the burden tracking for the blind crowd: the full computation (what a reactive
    crowd gets) gives exactly 0 at every step of a blind episode."""
    from baselines.strategies import mpc_ttd
    from ttd_gym.config import CrowdConfig, RobotConfig, preset
    from ttd_gym.world import World, WorldConfig

    rng = np.random.default_rng(4)
    crowd = Crowd.from_people(np.stack([rng.uniform(2, 8, 6), rng.uniform(-2, 2, 6)], axis=1),
                              np.stack([np.full(6, -0.4), rng.uniform(-0.2, 0.2, 6)], axis=1))
    ctrl = mpc_ttd()
    ctrl.configure(RobotConfig(), preset("fine"))
    world = World(WorldConfig(robot=RobotConfig(), discretisation=preset("fine"), crowd=CrowdConfig(size=6),
                              perception=PerceptionConfig()))
    world.reset(np.random.default_rng(0), crowd)
    for _ in range(30):
        people = world.step(ctrl, np.array([0.5, 0.0])).people
        offset = people.breakpoints() - world._free_positions(people.times)
        assert not np.sqrt(np.add.reduce(offset * offset, axis=2)).any()
    assert world.burden().max_deviation == 0.0
