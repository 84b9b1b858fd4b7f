"""The LIPM robot: exact discretisation, trajectories, gait schedule, plant, stop constraint."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from ttd_gym.config import PRESETS, RobotConfig, preset
from ttd_gym.errors import ConfigError
from ttd_gym.robot.gait import DOUBLE_SUPPORT, LEFT, RIGHT, Gait
from ttd_gym.robot.lipm import LIPMTrajectory, capture_point, cop, discretisation, propagate
from ttd_gym.robot.plan import Plan
from ttd_gym.robot.plant import Plant

ROBOT = RobotConfig()
OMEGA = ROBOT.omega


def integrate(state: np.ndarray, u: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """States (len(tau), 3, 2) of c_ddot = w^2 (c - p), p_dot = u, integrated numerically."""
    p0 = cop(state, OMEGA)
    y0 = np.concatenate([state[0], state[1], p0])  # c (2), c_dot (2), p (2)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        c, v, p = y[:2], y[2:4], y[4:]
        return np.concatenate([v, OMEGA**2 * (c - p), u])

    sol = solve_ivp(rhs, (0.0, float(tau[-1])), y0, method="DOP853", rtol=1e-13, atol=1e-13, t_eval=tau)
    c, v, p = sol.y[:2].T, sol.y[2:4].T, sol.y[4:].T
    return np.stack([c, v, OMEGA**2 * (c - p)], axis=1)


def test_omega_is_hrp2() -> None:
    assert OMEGA == pytest.approx(np.sqrt(9.81 / 0.814))
    assert OMEGA == pytest.approx(3.4715, abs=1e-3)


@pytest.mark.parametrize("name", ["fine", "paper"])
@pytest.mark.parametrize("seed", range(4))
def test_discretisation_matches_numerical_integration(name: str, seed: int) -> None:
    period = PRESETS[name].period
    rng = np.random.default_rng(seed)
    state = rng.uniform(-0.5, 0.5, (3, 2))
    u = rng.uniform(-0.5, 0.5, 2)
    a, b = discretisation(OMEGA, period)
    exact = a @ state + np.outer(b, u)
    numeric = integrate(state, u, np.array([period]))[0]
    np.testing.assert_allclose(exact, numeric, rtol=0, atol=1e-9)
    # propagate agrees with A, B at the end, and with the integration inside the interval
    np.testing.assert_allclose(propagate(state, u, np.array(period), OMEGA), exact, rtol=0, atol=1e-12)
    tau = np.linspace(period / 7, period, 7)
    np.testing.assert_allclose(propagate(state, u, tau, OMEGA), integrate(state, u, tau), rtol=0, atol=1e-9)


def test_discretisation_entries_are_the_specs() -> None:
    period = 0.1
    a, b = discretisation(OMEGA, period)
    ch, sh = np.cosh(OMEGA * period), np.sinh(OMEGA * period)
    np.testing.assert_allclose(a[0], [1, sh / OMEGA, (ch - 1) / OMEGA**2])
    np.testing.assert_allclose(a[2], [0, OMEGA * sh, ch])
    np.testing.assert_allclose(b, [period - sh / OMEGA, 1 - ch, -OMEGA * sh])
    # capture point dynamics xi_dot = w (xi - p) hold for the propagated states
    state = np.array([[0.1, -0.2], [0.3, 0.1], [0.5, -0.4]])
    u = np.array([0.2, -0.1])
    s = propagate(state, u, np.array([0.0, 0.05, 0.1]), OMEGA)
    xi_dot = s[:, 1] + s[:, 2] / OMEGA
    np.testing.assert_allclose(xi_dot, OMEGA * (capture_point(s, OMEGA) - cop(s, OMEGA)), atol=1e-12)


def chain(state: np.ndarray, us: np.ndarray, period: float) -> LIPMTrajectory:
    states, s = [], state
    for u in us:
        states.append(s)
        s = propagate(s, u, np.array(period), OMEGA)
    return LIPMTrajectory(period * np.arange(len(us) + 1), np.array(states), np.asarray(us), OMEGA)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(["fine", "paper"]),
    seed=st.integers(0, 2**32 - 1),
    window=st.tuples(st.floats(0, 1), st.floats(0, 1)),
)
def test_speed_bound_bounds_sampled_speed(name: str, seed: int, window) -> None:
    period = PRESETS[name].period
    rng = np.random.default_rng(seed)
    state = rng.uniform(-0.5, 0.5, (3, 2))
    state[2] = -OMEGA * state[1] + rng.uniform(-0.1, 0.1, 2)
    traj = chain(state, rng.uniform(-0.6, 0.6, (6, 2)), period)
    lo, hi = sorted(window)
    t0, t1 = traj.start + lo * (traj.end - traj.start), traj.start + hi * (traj.end - traj.start)
    t = np.linspace(t0, t1, 400)
    speed = np.linalg.norm(traj.velocity(t), axis=1)
    assert np.max(speed) <= traj.speed_bound(t0, t1) * (1 + 1e-12) + 1e-12


def test_trajectory_evaluation_uses_each_intervals_state() -> None:
    traj = chain(np.array([[0.0, 0.0], [0.4, 0.0], [-0.4 * OMEGA, 0.0]]), np.full((3, 2), 0.1), 0.1)
    np.testing.assert_array_equal(traj.state(traj.times[:-1]), traj.states)
    with pytest.raises(ValueError):
        traj.position(np.array(0.5))


# --- gait schedule ---------------------------------------------------------------------------


def test_gait_fine_schedule() -> None:
    assert preset("fine").initial_double_support == 4
    gait = Gait(preset("fine"))
    g = np.arange(0, 30)
    foot = gait.foot_index(g)
    np.testing.assert_array_equal(foot[:4], DOUBLE_SUPPORT)  # standing double support
    np.testing.assert_array_equal(foot[4:12], 0)  # first stance foot (right) for 8 instants
    np.testing.assert_array_equal(foot[12:20], 1)
    transfers = [k for k in range(29) if gait.is_transfer(k)]
    assert transfers == [11, 19, 27]  # one double-support interval per 0.8 s step
    assert Gait.side(0) == RIGHT and Gait.side(1) == LEFT and Gait.side(2) == RIGHT
    support = gait.support(0, 16)
    assert support.first == DOUBLE_SUPPORT and support.last == 1
    np.testing.assert_array_equal(support.future, [1])
    np.testing.assert_array_equal(np.nonzero(support.transfers)[0], [11])


def test_gait_paper_schedule() -> None:
    sampling = preset("paper")
    gait = Gait(sampling)
    d = sampling.initial_double_support
    assert sampling.samples_per_step == 1
    foot = gait.foot_index(np.arange(d + 5))
    np.testing.assert_array_equal(foot[:d], DOUBLE_SUPPORT)  # gait initiation
    np.testing.assert_array_equal(foot[d:], np.arange(5))  # then one footstep per interval
    assert not any(gait.is_transfer(k) for k in range(d))
    assert all(gait.is_transfer(k) for k in range(d, 30))
    support = gait.support(d + 2, 16)
    assert support.first == 2
    np.testing.assert_array_equal(support.future, np.arange(3, 19))
    assert np.all(support.transfers)


# --- plant -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["fine", "paper"])
def test_plant_lands_footsteps_only_on_transfer_intervals(name: str) -> None:
    sampling = preset(name)
    plant = Plant(ROBOT, sampling)
    state = plant.initial_state()
    assert plant.stance_foot(state) == DOUBLE_SUPPORT
    np.testing.assert_allclose(plant.cop(state), (0.0, 0.0))
    with pytest.raises(ConfigError, match="landing must be None"):
        plant.step(state, np.zeros(2), landing=np.array([0.3, 0.1]))
    for _ in range(200):
        if plant.gait.is_transfer(state.phase):
            break
        state, _ = plant.step(state, np.zeros(2))
    else:
        pytest.fail("no transfer interval in 200 instants")
    with pytest.raises(ConfigError, match="landing is required"):
        plant.step(state, np.zeros(2))
    with pytest.raises(ConfigError, match="landing"):
        plant.step(state, np.zeros(2), landing=np.array([np.nan, 0.0]))
    side = Gait.side(int(plant.gait.foot_index(state.phase + 1)))
    new, interval = plant.step(state, np.zeros(2), landing=np.array([0.25, 0.095]))
    np.testing.assert_array_equal(new.feet[side], [0.25, 0.095])
    np.testing.assert_array_equal(new.feet[1 - side], state.feet[1 - side])
    assert new.phase == state.phase + 1
    # holding the gait never lands a foot, even on a transfer
    held, _ = plant.step(state, np.zeros(2), advance=False)
    assert held.phase == state.phase
    np.testing.assert_array_equal(held.feet, state.feet)
    np.testing.assert_allclose(interval.state(np.array(new.time)), new.com, atol=1e-12)


def test_plant_step_is_the_exact_discretisation() -> None:
    plant = Plant(ROBOT, preset("fine"))
    state = plant.initial_state((1.0, -2.0))
    u = np.array([0.3, -0.1])
    new, interval = plant.step(state, u)
    a, b = discretisation(OMEGA, 0.1)
    np.testing.assert_allclose(new.com, a @ state.com + np.outer(b, u), atol=1e-15)
    assert new.time == pytest.approx(0.1)
    with pytest.raises(ConfigError, match="cop_velocity"):
        plant.step(state, np.zeros(3))


# --- stop constraint (S) -----------------------------------------------------------------------


def xi_dot(state: np.ndarray) -> np.ndarray:
    return state[..., 1, :] + state[..., 2, :] / OMEGA


def make_plan(state: np.ndarray, us: np.ndarray, name: str) -> Plan:
    sampling = preset(name)
    period = sampling.period
    com = [state]
    for u in us:
        com.append(propagate(com[-1], u, np.array(period), OMEGA))
    com = np.array(com)
    support = Gait(sampling).support(0, len(us))
    return Plan(
        t0=0.0, period=period, support=support, com=com, cop=cop(com, OMEGA),
        footsteps=np.zeros((support.future.size, 2)), omega=OMEGA,
    )


@pytest.mark.parametrize("name", ["fine", "paper"])
def test_plan_at_capture_point_with_still_cop_ends_capturable(name: str) -> None:
    # capture point on the CoP (c_ddot = -w c_dot) and p_dot = 0: xi_dot = 0 throughout and the
    # CoM converges to the CoP, c(t) = p + (c0 - p) e^{-w t}. The states are written in that closed
    # form (chaining 16 s of the paper preset forwards would amplify rounding by e^{w N T} ~ 1e24).
    sampling = preset(name)
    p = np.array([0.2, -0.1])
    offset = np.array([-0.09, -0.015])  # c0 - p
    t = sampling.period * np.arange(sampling.horizon + 1)
    decay = np.exp(-OMEGA * t)[:, None]
    com = np.stack([p + offset * decay, -OMEGA * offset * decay, OMEGA**2 * offset * decay], axis=1)
    support = Gait(sampling).support(0, sampling.horizon)
    plan = Plan(
        t0=0.0, period=sampling.period, support=support, com=com, cop=cop(com, OMEGA),
        footsteps=np.zeros((support.future.size, 2)), omega=OMEGA,
    )
    np.testing.assert_allclose(capture_point(com, OMEGA), cop(com, OMEGA), atol=1e-15)
    np.testing.assert_allclose(plan.cop_velocities, 0.0, atol=1e-15)
    # each interval of the plan is consistent with the exact dynamics
    a, b = discretisation(OMEGA, sampling.period)
    np.testing.assert_allclose(np.einsum("ij,kjl->kil", a, com[:-1]), com[1:], rtol=0, atol=1e-12)
    np.testing.assert_allclose(xi_dot(plan.com[-1]), 0.0, atol=1e-9)
    end = plan.trajectory().state(np.array(plan.times[-1]))
    np.testing.assert_allclose(xi_dot(end), 0.0, atol=1e-9)


@pytest.mark.parametrize("name", ["fine", "paper"])
def test_plan_meeting_stop_constraint_stays_balanced_after_its_end(name: str) -> None:
    # steady walking (c_ddot = 0, CoP under the CoM moving with it), slightly perturbed CoP
    # velocities, the last one solved so that xi_dot_N = 0 (the two (S) equalities)
    rng = np.random.default_rng(7)
    state = np.zeros((3, 2))
    state[1] = (0.4, 0.05)
    n = 3 if name == "paper" else 16
    us = state[1] + rng.uniform(-0.005, 0.005, (n, 2))
    period = preset(name).period
    before = make_plan(state, us[:-1], name).com[-1]
    # xi_dot_N is affine in the last CoP velocity; solve it per axis
    s0 = propagate(before, np.zeros(2), np.array(period), OMEGA)
    s1 = propagate(before, np.ones(2), np.array(period), OMEGA)
    us[-1] = -xi_dot(s0) / (xi_dot(s1) - xi_dot(s0))
    plan = make_plan(state, us, name)
    np.testing.assert_allclose(xi_dot(plan.com[-1]), 0.0, atol=1e-9)
    # beyond the plan the CoP stands still: only the stable mode is left, c - p = (c_N - p) e^{-w t}
    u_after, landing, advance = plan.interval(plan.horizon)
    assert landing is None and not advance
    np.testing.assert_array_equal(u_after, 0.0)
    t = np.linspace(0.0, 3.0, 31)
    later = propagate(plan.com[-1], u_after, t, OMEGA)
    p_end = cop(plan.com[-1], OMEGA)
    expected = p_end + (plan.com[-1, 0] - p_end) * np.exp(-OMEGA * t)[:, None]
    np.testing.assert_allclose(later[:, 0], expected, rtol=0, atol=1e-8)
    # a plan that violates (S) diverges under the same standing still
    bad = plan.com[-1].copy()
    bad[1] += 0.01
    diverging = propagate(bad, np.zeros(2), np.array(3.0), OMEGA)
    assert np.linalg.norm(diverging[0] - p_end) > 1.0
