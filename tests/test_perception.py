"""Perception: field of view, estimation errors, danger zones and the random stream."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ttd_gym.config import CrowdConfig, PerceptionConfig
from ttd_gym.crowd import Crowd, generate_crowd
from ttd_gym.errors import ConfigError
from ttd_gym.perception import crowd_zone_contains, draw_errors, perceive, zone_contains

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

coord = st.floats(-3.0, 3.0)
speed = st.floats(-1.0, 1.0)
person_st = st.tuples(coord, coord, speed, speed)


@SETTINGS
@given(
    people=st.lists(person_st, min_size=1, max_size=8),
    position_error=st.one_of(st.sampled_from([0.0, 0.15, 0.30]), st.floats(0.0, 0.5)),
    velocity_error=st.one_of(st.sampled_from([0.0, 0.05, 0.10]), st.floats(0.0, 0.3)),
    model=st.sampled_from(["fixed", "disc"]),
    seed=st.integers(0, 2**32 - 1),
    time=st.floats(0.0, 10.0),
    ahead=st.lists(st.floats(0.0, 30.0), min_size=1, max_size=10),
)
def test_true_person_is_inside_its_zone_at_every_future_time(
    people, position_error, velocity_error, model, seed, time, ahead
) -> None:
    arr = np.array(people)
    crowd = Crowd.from_people(arr[:, :2], arr[:, 2:], radius=0.5)
    com = crowd.positions_at(time).mean(axis=0)  # everyone is within 20 m of it
    config = PerceptionConfig(
        fov_radius=20.0, position_error=position_error, velocity_error=velocity_error, error_model=model
    )
    zones = perceive(crowd, time, com, config, np.random.default_rng(seed))
    np.testing.assert_array_equal(zones.ids, np.arange(len(crowd)))
    assert zones.time == time
    np.testing.assert_array_equal(zones.radii, 0.5 + position_error)
    np.testing.assert_array_equal(zones.growth, velocity_error)
    # the errors have the stated magnitudes (exactly for "fixed", at most for "disc")
    pos_err = np.linalg.norm(crowd.positions_at(time) - zones.centres, axis=1)
    vel_err = np.linalg.norm(crowd.velocities - zones.velocities, axis=1)
    if model == "fixed":
        np.testing.assert_allclose(pos_err, position_error, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(vel_err, velocity_error, rtol=1e-12, atol=1e-12)
    else:
        assert np.all(pos_err <= position_error * (1 + 1e-12))
        assert np.all(vel_err <= velocity_error * (1 + 1e-12))
    for s in ahead:
        t = time + s
        truth = crowd.positions_at(t)
        for j in range(len(crowd)):
            inside = zone_contains(zones, truth[j], t, radius=crowd.radius)
            assert inside[j], f"person {j} left its zone {s} s after perception"


def test_fixed_error_zone_is_tight() -> None:
    # with the fixed model the true disc touches the zone boundary at the perception instant:
    # the zone is not larger than it must be, and a disc 1 mm larger would stick out
    crowd = Crowd.from_people([[1.0, 1.0]], [[0.3, 0.0]])
    config = PerceptionConfig(position_error=0.3, velocity_error=0.1)
    zones = perceive(crowd, 0.0, (0.0, 0.0), config, np.random.default_rng(0))
    assert zone_contains(zones, (1.0, 1.0), 0.0, radius=0.5)[0]
    assert not zone_contains(zones, (1.0, 1.0), 0.0, radius=0.501)[0]


def test_field_of_view_filters_on_true_positions() -> None:
    # distances from the CoM (1, 0) at t = 2: 3.9, 4.1, 0, exactly 4 -> perceived 0, 2, 3
    positions = np.array([[4.9, 0.0], [1.0, 4.1], [1.0, 0.0], [1.0, -4.0]])
    velocities = np.array([[0.5, 0.0], [0.0, 0.0], [-0.25, 0.0], [0.0, 0.0]])
    crowd = Crowd.from_people(positions - 2.0 * velocities, velocities)
    config = PerceptionConfig(fov_radius=4.0, position_error=0.3)  # errors do not affect who is seen
    zones = perceive(crowd, 2.0, (1.0, 0.0), config, np.random.default_rng(1))
    np.testing.assert_array_equal(zones.ids, [0, 2, 3])
    assert len(zones) == 3
    np.testing.assert_allclose(np.linalg.norm(zones.centres - positions[[0, 2, 3]], axis=1), 0.3)
    far = perceive(crowd, 2.0, (50.0, 0.0), config, np.random.default_rng(1))
    assert len(far) == 0 and far.centres.shape == (0, 2)


def test_generated_crowd_is_unseen_at_start() -> None:
    crowd = generate_crowd(CrowdConfig(size=32), np.random.default_rng(4))
    assert len(perceive(crowd, 0.0, (0.0, 0.0), PerceptionConfig(), np.random.default_rng(0))) == 0
    assert len(perceive(crowd, 12.0, (6.0, 0.0), PerceptionConfig(), np.random.default_rng(0))) > 0


@SETTINGS
@given(
    seed=st.integers(0, 2**32 - 1),
    com_a=st.tuples(st.floats(-10, 20), st.floats(-6, 6)),
    com_b=st.tuples(st.floats(-10, 20), st.floats(-6, 6)),
    model=st.sampled_from(["fixed", "disc"]),
)
def test_random_stream_does_not_depend_on_the_com(seed, com_a, com_b, model) -> None:
    crowd = generate_crowd(CrowdConfig(size=16), np.random.default_rng(11))
    config = PerceptionConfig(position_error=0.15, velocity_error=0.05, error_model=model)
    rng_a, rng_b = np.random.default_rng(seed), np.random.default_rng(seed)
    for step in range(5):
        t = 0.5 * step
        za = perceive(crowd, t, com_a, config, rng_a)
        zb = perceive(crowd, t, com_b, config, rng_b)
        # a person seen by both robots gets the same estimate
        common, ia, ib = np.intersect1d(za.ids, zb.ids, return_indices=True)
        np.testing.assert_array_equal(za.centres[ia], zb.centres[ib])
        np.testing.assert_array_equal(za.velocities[ia], zb.velocities[ib])
    assert rng_a.random() == rng_b.random()  # the same amount was consumed


def test_random_stream_does_not_depend_on_errors_or_model() -> None:
    crowd = generate_crowd(CrowdConfig(size=8), np.random.default_rng(0))
    states = []
    for config in (
        PerceptionConfig(),
        PerceptionConfig(position_error=0.3, velocity_error=0.1),
        PerceptionConfig(position_error=0.3, error_model="disc"),
    ):
        rng = np.random.default_rng(42)
        perceive(crowd, 1.0, (0.0, 0.0), config, rng)
        states.append(rng.bit_generator.state["state"]["state"])
    assert states[0] == states[1] == states[2]
    # exactly rng.random((Z, 4)) per call
    rng, ref = np.random.default_rng(42), np.random.default_rng(42)
    perceive(crowd, 1.0, (0.0, 0.0), PerceptionConfig(), rng)
    ref.random((8, 4))
    assert rng.random() == ref.random()


def test_disc_errors_fill_the_disc() -> None:
    config = PerceptionConfig(position_error=0.3, velocity_error=0.1, error_model="disc")
    z_err, v_err = draw_errors(20000, config, np.random.default_rng(0))
    r = np.linalg.norm(z_err, axis=1)
    assert r.max() <= 0.3 and v_err.max() <= 0.1
    # uniform in the disc: P(r < 0.3 / 2) = 1/4
    assert np.mean(r < 0.15) == pytest.approx(0.25, abs=0.02)
    assert abs(np.mean(z_err[:, 0])) < 0.01 and abs(np.mean(z_err[:, 1])) < 0.01
    fixed, _ = draw_errors(1000, PerceptionConfig(position_error=0.3), np.random.default_rng(0))
    np.testing.assert_allclose(np.linalg.norm(fixed, axis=1), 0.3)
    angles = np.arctan2(fixed[:, 1], fixed[:, 0])
    assert np.histogram(angles, bins=4, range=(-np.pi, np.pi))[0].min() > 200  # all directions


def test_crowd_zone_contains_is_the_union() -> None:
    crowd = Crowd.from_people([[0.0, 0.0], [3.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]])
    zones = perceive(crowd, 0.0, (1.0, 0.0), PerceptionConfig(), np.random.default_rng(0))
    assert crowd_zone_contains(zones, (0.4, 0.0), 0.0)
    assert crowd_zone_contains(zones, (2.6, 0.0), 0.0)
    assert not crowd_zone_contains(zones, (1.5, 0.0), 0.0)
    with pytest.raises(ConfigError, match="zones.time"):
        zone_contains(zones, (0.0, 0.0), -1.0)


def test_bad_perception_inputs() -> None:
    crowd = Crowd.from_people([[0.0, 0.0]], [[0.0, 0.0]])
    config = PerceptionConfig()
    with pytest.raises(ConfigError, match="numpy.random.Generator"):
        perceive(crowd, 0.0, (0.0, 0.0), config, 3)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="com_position"):
        perceive(crowd, 0.0, (0.0, np.nan), config, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="time"):
        perceive(crowd, float("inf"), (0.0, 0.0), config, np.random.default_rng(0))
    with pytest.raises(ConfigError, match="PerceptionConfig"):
        perceive(crowd, 0.0, (0.0, 0.0), {"fov_radius": 4.0}, np.random.default_rng(0))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="Crowd"):
        perceive(np.zeros((1, 2)), 0.0, (0.0, 0.0), config, np.random.default_rng(0))  # type: ignore[arg-type]


def test_perceived_zones_equal_the_validating_constructor() -> None:
    from ttd_gym.perception import perceive_people
    from ttd_gym.zones import DangerZones

    rng = np.random.default_rng(4)
    pos = rng.uniform(-5, 5, (20, 2))
    vel = rng.uniform(-1, 1, (20, 2))
    config = PerceptionConfig(position_error=0.15, velocity_error=0.05)
    zones = perceive_people(pos, vel, 0.3, 1.5, (0.0, 0.0), config, np.random.default_rng(0))
    checked = DangerZones(zones.time, zones.centres, zones.velocities, zones.radii, zones.growth, zones.ids)
    assert zones == checked and 0 < len(zones) < 20
    for name in ("centres", "velocities", "radii", "growth", "ids"):
        a, b = getattr(zones, name), getattr(checked, name)
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes() and not a.flags.writeable
    with pytest.raises(ConfigError, match="person_radius"):
        perceive_people(pos, vel, float("nan"), 1.5, (0.0, 0.0), config, np.random.default_rng(0))


def test_perceive_people_reads_float_arrays_without_a_copy_and_still_checks_them() -> None:
    """The world's own float64 arrays are read as they are (no copy): the zones are new arrays,
    unchanged when the inputs change afterwards, and the same zones as from lists; non-finite
    values and wrong shapes are still named."""
    from ttd_gym.perception import perceive_people

    rng = np.random.default_rng(5)
    pos = rng.uniform(-3, 3, (12, 2))
    vel = rng.uniform(-1, 1, (12, 2))
    config = PerceptionConfig(position_error=0.15, velocity_error=0.05)
    zones = perceive_people(pos, vel, 0.3, 0.0, np.zeros(2), config, np.random.default_rng(1))
    from_lists = perceive_people(pos.tolist(), vel.tolist(), 0.3, 0.0, [0.0, 0.0], config,
                                 np.random.default_rng(1))
    assert zones.centres.tobytes() == from_lists.centres.tobytes()
    assert zones.velocities.tobytes() == from_lists.velocities.tobytes()
    before = zones.centres.copy()
    pos += 10.0
    assert zones.centres.tobytes() == before.tobytes()
    bad = pos.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ConfigError, match="perceive positions must contain only finite values"):
        perceive_people(bad, vel, 0.3, 0.0, np.zeros(2), config, np.random.default_rng(1))
    with pytest.raises(ConfigError, match=r"perceive velocities must have shape \(12, 2\)"):
        perceive_people(pos, vel[:5], 0.3, 0.0, np.zeros(2), config, np.random.default_rng(1))
    with pytest.raises(ConfigError, match=r"perceive com_position must have shape \(2,\)"):
        perceive_people(pos, vel, 0.3, 0.0, np.zeros(3), config, np.random.default_rng(1))
