"""Time to Danger and first contact in continuous time (ttd_gym.geometry)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numerics import numpy_rounds_like_libm

from ttd_gym.config import RobotConfig
from ttd_gym.crowd import Crowd
from ttd_gym.errors import ConfigError
from ttd_gym.geometry import (
    DEFAULT_TOL,
    clearance,
    first_contact,
    first_danger,
    time_to_danger,
)
from ttd_gym.robot.lipm import LIPMTrajectory, propagate
from ttd_gym.zones import DangerZones

OMEGA = RobotConfig().omega
R = 0.5  # robot and person radius [m]
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def chain(state: np.ndarray, cop_velocities: np.ndarray, period: float, t0: float = 0.0) -> LIPMTrajectory:
    """A trajectory of len(cop_velocities) intervals chained exactly from ``state``."""
    states = []
    s = np.asarray(state, dtype=float)
    for u in cop_velocities:
        states.append(s)
        s = propagate(s, u, np.array(period), OMEGA)
    k = len(cop_velocities)
    return LIPMTrajectory(t0 + period * np.arange(k + 1), np.array(states), np.asarray(cop_velocities, float), OMEGA)


def constant_velocity(c0, v, period: float, intervals: int = 1, t0: float = 0.0) -> LIPMTrajectory:
    """c(t) = c0 + v (t - t0): a LIPM with c_ddot = 0 and the CoP under the CoM (p_dot = v)."""
    state = np.zeros((3, 2))
    state[0], state[1] = c0, v
    return chain(state, np.tile(np.asarray(v, float), (intervals, 1)), period, t0)


def zones_of(time, centres, velocities, radii, growth) -> DangerZones:
    centres = np.atleast_2d(np.asarray(centres, float))
    p = centres.shape[0]
    return DangerZones(
        time,
        centres,
        np.atleast_2d(np.asarray(velocities, float)).reshape(p, 2),
        np.asarray(radii, float).reshape(p),
        np.asarray(growth, float).reshape(p),
        np.arange(p) + 100,
    )


def analytic_entry(d0: np.ndarray, dv: np.ndarray, reach: float) -> float:
    """First t >= 0 with |d0 + dv t| = reach (d0 outside), or inf."""
    a = dv @ dv
    b = 2.0 * d0 @ dv
    c = d0 @ d0 - reach**2
    disc = b * b - 4 * a * c
    if a == 0.0 or disc <= 0.0:
        return math.inf
    t = (-b - math.sqrt(disc)) / (2 * a)
    return t if t >= 0.0 else math.inf


# --- contacts between sampling instants -------------------------------------------------------


@pytest.mark.parametrize("period, speed", [(0.1, 30.0), (1.0, 3.0)])
def test_fast_crossing_inside_one_interval_is_found_with_analytic_time(period: float, speed: float) -> None:
    # Robot standing at its CoP (c constant); a person crosses its path at x = 0.6 within one
    # interval, with no overlap at either end of the interval.
    traj = chain(np.zeros((3, 2)), np.zeros((1, 2)), period)
    start_y = -speed * period / 2.0
    crowd = Crowd.from_people([[0.6, start_y]], [[0.0, speed]], radius=R)
    ends = crowd.positions_at(np.array([0.0, period]))[:, 0]
    assert np.all(np.linalg.norm(ends, axis=1) > 2 * R)  # no overlap at the sampling instants
    assert clearance(traj, crowd, R, 0.0, period, dt=period, tol=None) > 0.0  # sampling at T misses it
    assert clearance(traj, crowd, R, 0.0, period, dt=period) == pytest.approx(0.6 - 2 * R, abs=1e-9)  # exact

    contact = first_contact(traj, crowd, R)
    assert contact is not None
    expected = (-0.8 - start_y) / speed  # |(0.6, y)| = 1 at y = -0.8
    assert contact.time == pytest.approx(expected, abs=1e-3)
    assert contact.time >= expected - 1e-12  # never reported before the true entry
    assert contact.person == 0
    assert contact.relative_velocity == pytest.approx(speed, rel=1e-9)
    assert contact.robot_speed == pytest.approx(0.0, abs=1e-12)
    assert contact.normal_speed == pytest.approx(0.8 * speed, rel=1e-3)  # closing along (0.6, -0.8)
    assert contact.distance == pytest.approx(2 * R, abs=1e-3)
    assert contact.distance < 2 * R


@SETTINGS
@given(
    vr=st.tuples(st.floats(-1.0, 1.0), st.floats(-0.5, 0.5)),
    z0=st.tuples(st.floats(-6.0, 6.0), st.floats(-6.0, 6.0)),
    vz=st.tuples(st.floats(-8.0, 8.0), st.floats(-8.0, 8.0)),
)
def test_contact_time_and_velocity_match_constant_velocity_analytic(vr, z0, vz) -> None:
    vr, z0, vz = np.array(vr), np.array(z0), np.array(vz)
    period = 0.1
    traj = constant_velocity((0.0, 0.0), vr, period, intervals=16)
    crowd = Crowd.from_people([z0], [vz], radius=R)
    d0 = -z0
    if abs(np.linalg.norm(d0) - 2 * R) < 1e-9 and np.linalg.norm(vr - vz) < 1e-9:
        # touching exactly and moving together: the distance stays 2R, and whether rounding puts
        # it one ulp inside (a contact) or not is not a property of the model
        return
    if np.linalg.norm(d0) < 2 * R:  # overlapping from the start
        assert first_contact(traj, crowd, R).time == 0.0
        return
    expected = analytic_entry(d0, vr - vz, 2 * R)
    contact = first_contact(traj, crowd, R)
    if expected > traj.end - 1e-3:
        if expected > traj.end:
            assert contact is None
        return
    assert contact is not None
    assert expected - 1e-12 <= contact.time <= expected + 1e-3
    assert contact.relative_velocity == pytest.approx(np.linalg.norm(vr - vz), rel=1e-9, abs=1e-12)
    assert contact.robot_speed == pytest.approx(np.linalg.norm(vr), rel=1e-9, abs=1e-12)
    assert contact.normal_speed >= 0.0


def test_contact_window_and_person_index() -> None:
    traj = constant_velocity((0.0, 0.0), (0.5, 0.0), 0.1, intervals=20)  # x = 0.5 t, t in [0, 2]
    crowd = Crowd.from_people([[20.0, 0.0], [1.6, 0.0]], [[0.0, 0.0], [0.0, 0.0]], radius=R)
    contact = first_contact(traj, crowd, R)  # enters person 1 when 0.5 t = 0.6
    assert contact.person == 1
    assert contact.time == pytest.approx(1.2, abs=1e-5)
    assert first_contact(traj, crowd, R, t_start=0.0, t_end=1.1) is None
    late = first_contact(traj, crowd, R, t_start=1.5)  # already overlapping at t_start
    assert late.time == 1.5
    assert first_contact(traj, Crowd.empty(), R) is None
    with pytest.raises(ConfigError, match="window"):
        first_contact(traj, crowd, R, t_start=-1.0)


# --- Time to Danger ------------------------------------------------------------------------


def test_ttd_zero_when_starting_inside_and_inf_when_never() -> None:
    traj = constant_velocity((0.0, 0.0), (0.5, 0.0), 0.1, intervals=16)
    inside = zones_of(0.0, [[0.9, 0.0]], [[0.0, 0.0]], [0.5], [0.0])
    assert time_to_danger(traj, inside, R) == 0.0
    assert first_danger(traj, inside, R) == (0.0, 100)
    away = zones_of(0.0, [[-3.0, 0.0]], [[-1.0, 0.0]], [0.8], [0.1])  # recedes faster than it grows
    assert time_to_danger(traj, away, R) == math.inf
    assert first_danger(traj, away, R) == (math.inf, None)
    assert time_to_danger(traj, DangerZones.empty(0.0), R) == math.inf


def test_ttd_counts_growth_and_is_relative_to_zones_time() -> None:
    # Robot standing still at the origin; a static zone at distance 2 whose radius 0.5 grows at
    # 0.25 m/s: entry when 0.5 + 0.25 t = 1.5, i.e. t = 4 s after the perception instant.
    traj = chain(np.zeros((3, 2)), np.zeros((10, 2)), 1.0)
    zones = zones_of(1.0, [[2.0, 0.0]], [[0.0, 0.0]], [0.5], [0.25])
    ttd = time_to_danger(traj, zones, R)
    assert 4.0 <= ttd <= 4.0 + 1e-5
    with pytest.raises(ConfigError, match="zones.time"):
        time_to_danger(traj, zones_of(11.0, [[2.0, 0.0]], [[0.0, 0.0]], [0.5], [0.0]), R)


def random_trajectory(draw_state, draw_u, period: float) -> LIPMTrajectory:
    state = np.zeros((3, 2))
    state[1] = draw_state[:2]
    state[2] = (-OMEGA * state[1]) + np.asarray(draw_state[2:])  # near-capturable start
    return chain(state, np.asarray(draw_u, float).reshape(-1, 2), period)


small = st.floats(-0.6, 0.6)
states_st = st.tuples(small, small, small, small)
controls_st = st.lists(st.tuples(small, small), min_size=16, max_size=16)
zone_st = st.tuples(
    st.floats(0.02, 2.5), st.floats(0.0, 2 * math.pi), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5),
    st.floats(0.5, 0.8), st.floats(0.0, 0.1),
).map(
    # (gap, bearing, vx, vy, radius, growth) -> (x, y, vx, vy, radius, growth), outside at t = 0
    lambda z: (
        (R + z[4] + z[0]) * math.cos(z[1]), (R + z[4] + z[0]) * math.sin(z[1]), z[2], z[3], z[4], z[5]
    )
)


def f_dense(traj: LIPMTrajectory, zones: DangerZones, t: np.ndarray) -> np.ndarray:
    c = traj.position(t)
    centres, radii = zones.at(t)
    return np.linalg.norm(c[:, None, :] - centres, axis=2) - R - radii


@SETTINGS
@given(x=states_st, u=controls_st, zs=st.lists(zone_st, min_size=1, max_size=6))
def test_ttd_is_certified_against_dense_sampling(x, u, zs) -> None:
    traj = random_trajectory(x, u, 0.1)
    z = np.array(zs)
    zones = zones_of(0.0, z[:, :2], z[:, 2:4], z[:, 4], z[:, 5])
    ttd, who = first_danger(traj, zones, R)
    t = np.linspace(0.0, traj.end, 4001)
    f = f_dense(traj, zones, t)
    inside = np.nonzero(np.any(f < 0.0, axis=1))[0]
    if math.isinf(ttd):
        assert inside.size == 0
        return
    # what it reports is a real entry, and no sample enters earlier
    hit = f_dense(traj, zones, np.array([ttd]))[0]
    assert hit[int(np.nonzero(zones.ids == who)[0][0])] < 0.0
    if inside.size:
        assert ttd <= t[inside[0]] + DEFAULT_TOL


def refine(zone_row, period: float, fractions) -> tuple:
    """A zone at t + period contained in ``zone_row``'s zone at every later time.

    Old zone ball(c + v s, r + g s). New one at s' = s - period: centre c' = c + v T + dc,
    velocity v + dv, radius r + g T - |dc| - a, growth g - |dv| - b (a, b >= 0), which is
    contained because |dc + dv s'| + (r' + g' s') <= (r + g T) + g s'.
    """
    cx, cy, vx, vy, r, g = zone_row
    fdc, adc, fdv, adv, fa, fb = fractions
    r_old = r + g * period
    dc_mag = fdc * 0.9 * r_old
    dc = dc_mag * np.array([math.cos(adc), math.sin(adc)])
    dv_mag = fdv * g
    dv = dv_mag * np.array([math.cos(adv), math.sin(adv)])
    new_r = (r_old - dc_mag) * (1.0 - 0.9 * fa)
    new_g = (g - dv_mag) * (1.0 - fb)
    return (cx + vx * period + dc[0], cy + vy * period + dc[1], vx + dv[0], vy + dv[1], new_r, new_g)


fractions_st = st.tuples(
    st.floats(0, 1), st.floats(0, 2 * math.pi), st.floats(0, 1), st.floats(0, 2 * math.pi),
    st.floats(0, 1), st.floats(0, 1),
)


@SETTINGS
@given(
    x=states_st,
    u=controls_st,
    zs=st.lists(st.tuples(zone_st, fractions_st), min_size=1, max_size=6),
    steps=st.integers(1, 4),
)
def test_lemma1_ttd_never_decreases_when_zones_refine(x, u, zs, steps) -> None:
    period = 0.1
    traj = random_trajectory(x, u, period)
    rows = np.array([z for z, _ in zs])
    old = zones_of(0.0, rows[:, :2], rows[:, 2:4], rows[:, 4], rows[:, 5])
    t_refined = steps * period
    new_rows = np.array([refine(z, t_refined, fr) for z, fr in zs])
    new = zones_of(t_refined, new_rows[:, :2], new_rows[:, 2:4], new_rows[:, 4], new_rows[:, 5])
    # the construction really nests the zones (checked on a grid of times)
    s = np.linspace(t_refined, traj.end, 50)
    c_old, r_old = old.at(s)
    c_new, r_new = new.at(s)
    assert np.all(np.linalg.norm(c_new - c_old, axis=2) + r_new <= r_old + 1e-12)

    before = time_to_danger(traj, old, R)
    after = time_to_danger(traj, new, R)
    # absolute entry times: t_{i+1} + T_{i+1} >= t_i + T_i, up to the documented tolerance
    assert t_refined + after >= 0.0 + before - DEFAULT_TOL


def test_ttd_along_receding_horizon_of_fixed_plan_with_real_perception() -> None:
    # one person walking at the robot; perceptions with shrinking error bounds each T: zones nest
    traj = constant_velocity((0.0, 0.0), (0.5, 0.0), 0.1, intervals=16)
    z0, v = np.array([2.5, 0.3]), np.array([-0.5, 0.0])
    entries = []
    for i in range(5):
        t = 0.1 * i
        ep, ev = 0.3 - 0.05 * i, 0.1 - 0.02 * i  # shrinking bounds: each zone inside the last
        zone = zones_of(t, [z0 + v * t], [v], [0.5 + ep], [ev])
        entries.append(t + time_to_danger(traj, zone, R))
    assert all(b >= a - DEFAULT_TOL for a, b in zip(entries[:-1], entries[1:], strict=True))
    assert entries[-1] > entries[0]


def test_timing_typical_calls_are_fast() -> None:
    rng = np.random.default_rng(0)
    traj = random_trajectory((0.3, 0.0, 0.0, 0.0), rng.uniform(-0.3, 0.6, (16, 2)), 0.1)
    zones = zones_of(0.0, rng.uniform(-4, 4, (32, 2)) + [6.0, 0.0], rng.uniform(-0.5, 0.5, (32, 2)),
                     np.full(32, 0.8), np.full(32, 0.1))
    import time as _time

    start = _time.perf_counter()
    for _ in range(50):
        time_to_danger(traj, zones, R)
    per_call = (_time.perf_counter() - start) / 50
    assert per_call < 0.02  # generous: ~0.2 ms measured on an idle core


# --- clearance -----------------------------------------------------------------------------


def test_clearance_matches_closest_approach() -> None:
    traj = chain(np.zeros((3, 2)), np.zeros((10, 2)), 0.1)  # robot standing at the origin
    crowd = Crowd.from_people([[3.0, -2.0], [10.0, 10.0]], [[0.0, 2.0], [0.0, 0.0]], radius=R)
    # person 0 passes x = 3 at y = 0 when t = 1: closest surface distance 3 - 1 = 2
    assert clearance(traj, crowd, R, 0.0, 1.0) == pytest.approx(2.0, abs=1e-12)
    assert clearance(traj, crowd, R, 0.0, 0.5) == pytest.approx(math.hypot(3.0, 1.0) - 1.0, abs=1e-12)
    assert clearance(traj, Crowd.empty(), R, 0.0, 1.0) == math.inf
    with pytest.raises(ConfigError, match="dt"):
        clearance(traj, crowd, R, 0.0, 1.0, dt=0.0)


# --- the compiled first-entry search -----------------------------------------------------------

LIBM = pytest.mark.skipif(not numpy_rounds_like_libm(), reason="NumPy's cosh/sinh/hypot here are not the C library's")


def _balls(traj: LIPMTrajectory, z: np.ndarray, t_ref: float, tol: float = DEFAULT_TOL):
    from ttd_gym.geometry import _Balls

    return _Balls(traj, z[:, :2].copy(), z[:, 2:4].copy(), z[:, 4].copy(), z[:, 5].copy(), t_ref, R, tol)


@LIBM
@SETTINGS
@given(x=states_st, u=controls_st, zs=st.lists(zone_st, min_size=1, max_size=8),
       window=st.tuples(st.floats(0.0, 1.6), st.floats(0.0, 1.6)), t_ref=st.floats(-0.5, 0.5),
       tol=st.sampled_from([DEFAULT_TOL, 1e-3, 0.05]))
def test_compiled_search_is_the_numpy_search_bit_for_bit(x, u, zs, window, t_ref, tol) -> None:
    """Random trajectories, balls, windows (zero-length ones included) and tolerances: the compiled
    search returns exactly the NumPy reference's ``(t, j)`` (or None with it)."""
    traj = random_trajectory(x, u, 0.1)
    z = np.array(zs)
    z[:, :2] *= 0.6  # closer balls: more entries, deeper refinements
    a, b = sorted(window)
    balls = _balls(traj, z, t_ref, tol)
    assert balls.search(a, b) == balls.search_numpy(a, b)
    assert balls.search(a, a) == balls.search_numpy(a, a)


@LIBM
def test_compiled_search_edge_cases_match_the_numpy_search() -> None:
    traj = constant_velocity([0.0, 0.0], [0.5, 0.0], 0.1, intervals=16)
    z = np.array([[2.0, 0.0, -0.5, 0.0, 0.3, 0.0], [0.0, 0.0, 0.0, 0.0, 0.3, 0.0]])
    for rows in (z[:1], z[1:], z, z[:0]):
        balls = _balls(traj, rows, 0.0)
        for a, b in ((0.0, 1.6), (0.7, 0.7), (1.6, 1.6), (0.0, 5e-324), (0.35, 0.35 + 1e-310)):
            assert balls.search(a, b) == balls.search_numpy(a, b), (rows.shape, a, b)
    # an entry at the window's start, an entry inside an interval, and none at all
    assert _balls(traj, z[1:], 0.0).search(0.0, 1.6) == (0.0, 0)
    assert _balls(traj, z[:1], 0.0).search(0.0, 1.6) is not None
    assert _balls(traj, z[:0], 0.0).search(0.0, 1.6) is None
