"""MPC_PS and MPC_TTD: free walking, the support/CoM/step regions, passive safety, TTD ordering."""

from __future__ import annotations

import numpy as np
import pytest
from mpc_helpers import closed_loop

import baselines
from baselines.mpc.model import MPCModel, _hull_of_boxes
from baselines.strategies import mpc_ps, mpc_ttd
from ttd_gym.config import PerceptionConfig, RobotConfig, preset
from ttd_gym.crowd import Crowd
from ttd_gym.errors import ConfigError
from ttd_gym.perception import perceive
from ttd_gym.robot.gait import Gait
from ttd_gym.robot.plant import Plant, RobotState
from ttd_gym.zones import DangerZones

ROBOT = RobotConfig()


def _check_regions(run, preset_name, tol=1e-6):
    """At every 10 ms of the real motion: CoP in the active support, CoM in its box; steps in S."""
    disc = preset(preset_name)
    gait = Gait(disc)
    hcop = np.array(ROBOT.cop_half_size)
    hcom = np.array(ROBOT.com_half_size)
    for before, after, interval in zip(run.states[:-1], run.states[1:], run.intervals, strict=True):
        g = before.phase
        advanced = after.phase == g + 1
        t = np.linspace(interval.start, interval.end, int(round(disc.period / 0.01)) + 1)
        cop = interval.cop(t)
        com = interval.position(t)
        j = int(gait.foot_index(g))
        if j < 0:
            normals, offsets = _hull_of_boxes(before.feet, ROBOT.cop_half_size)
            assert np.all(cop @ normals.T <= offsets + tol)
        elif advanced and gait.is_transfer(g):
            feet = np.array([before.feet[gait.side(j)], after.feet[gait.side(j + 1)]])
            normals, offsets = _hull_of_boxes(feet, ROBOT.cop_half_size)
            assert np.all(cop @ normals.T <= offsets + tol)
        else:
            foot = before.feet[gait.side(j)]
            assert np.all(np.abs(cop - foot) <= hcop + tol), (g, np.abs(cop - foot).max(axis=0))
        # CoM box around the support of each sampling instant (both ends of the interval)
        for state, pos in ((before, com[0]), (after, com[-1])):
            jj = int(gait.foot_index(state.phase))
            c = state.feet.mean(axis=0) if jj < 0 else state.feet[gait.side(jj)]
            assert np.all(np.abs(pos - c) <= hcom + tol)
        if advanced and gait.is_transfer(g):
            new = after.feet[gait.side(j + 1)]
            old = before.feet[gait.side(j)]
            dx, dy = new - old
            assert ROBOT.step_x[0] - tol <= dx <= ROBOT.step_x[1] + tol
            lat = dy if gait.side(j + 1) == 0 else -dy
            assert ROBOT.step_y[0] - tol <= lat <= ROBOT.step_y[1] + tol


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
@pytest.mark.parametrize("factory", [mpc_ps, mpc_ttd])
def test_free_walking_tracks_reference_and_respects_regions(preset_name, factory):
    run = closed_loop(factory(), preset_name, seconds=20.0)
    assert not any(s.fallback for s in run.steps)
    assert all(s.status == "optimal" for s in run.steps)
    disc = preset(preset_name)
    cycle = 2 * disc.samples_per_step  # a left and a right step
    x = np.array([s.com[0, 0] for s in run.states])
    # steady state: mean velocity over every full gait cycle after 8 s
    start = int(round(8.0 / disc.period))
    means = [(x[k + cycle] - x[k]) / (cycle * disc.period) for k in range(start, len(x) - cycle)]
    assert np.all(np.abs(np.array(means) - 0.5) <= 0.02 * 0.5), (min(means), max(means))
    _check_regions(run, preset_name)


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
def test_zero_reference_comes_to_rest_and_stays_balanced(preset_name):
    run = closed_loop(mpc_ttd(), preset_name, seconds=12.0, vref=(0.0, 0.0))
    assert not any(s.fallback for s in run.steps)
    disc = preset(preset_name)
    cycle = 2 * disc.samples_per_step
    pos = np.array([s.com[0] for s in run.states])
    start = int(round(6.0 / disc.period))
    # no drift: zero mean velocity over every gait cycle (the fixed-timing gait steps in place)
    drift = [np.linalg.norm(pos[k + cycle] - pos[k]) / (cycle * disc.period) for k in range(start, len(pos) - cycle)]
    assert max(drift) < 1e-3
    assert np.all(np.abs(pos[:, 0]) < 0.05)
    # balanced: the capture point stays within reach of the support (0-step capturable plans)
    _check_regions(run, preset_name)


def _wall(x0=4.5, speed=-0.5):
    ys = np.arange(-5.0, 5.01, 1.0)
    return Crowd.from_people([[x0, y] for y in ys], [[speed, 0.0]] * len(ys), radius=0.5)


@pytest.mark.parametrize(
    "preset_name, x0, speed",
    [("fine", 3.9, -0.5), ("fine", 6.0, -0.8), ("fine", 4.5, -0.3), ("paper", 3.9, -0.5)],
)
def test_passive_safety_robot_at_rest_at_unavoidable_contact(preset_name, x0, speed):
    """A wall of people walking at the robot must reach it; MPC_PS is at rest when it does.

    In `paper` only a wall seen by the first plan: one that enters the field of view later makes
    every 16 s passively safe plan infeasible (the robot cannot flee at the people's speed for
    16 s), and the fallback follows the plan made before the wall was seen (measured: walls from
    4.5 m at 0.3 m/s or 6 m at 0.8 m/s are hit at 0.47 and 0.55 m/s). Passive safety holds with
    respect to what was perceived."""
    run = closed_loop(mpc_ps(), preset_name, crowd=_wall(x0=x0, speed=speed), seconds=20.0)
    assert run.contact is not None, "a wall of people walking at the robot must reach it"
    assert run.contact.robot_speed < 0.05, run.contact
    assert any(s.fallback for s in run.steps)


@pytest.mark.parametrize("x0, speed", [(3.9, -0.5), (6.0, -0.8)])
def test_passive_friendly_safety_stops_farther_and_is_at_rest_at_contact(x0, speed):
    """MPC_PFS (SPEC 8): at rest at the unavoidable contact like MPC_PS, but stopped farther from
    the oncoming wall, so touched later. Not by the whole braking distance d_b(|v|) = |v| 0.5 s +
    |v|^2 / 2 (0.375 m at 0.5 m/s, 0.72 m at 0.8 m/s): a wall that keeps coming makes PFS's first
    level infeasible once the robot cannot stop d_b away in time, and the controller then follows
    its last (stopping) plan (measured: 3.2 cm farther for the wall at 3.9 m, 23 cm at 6 m)."""
    from baselines.strategies import mpc_pfs

    runs = {name: closed_loop(factory(), "fine", crowd=_wall(x0=x0, speed=speed), seconds=20.0)
            for name, factory in (("ps", mpc_ps), ("pfs", mpc_pfs))}
    for run in runs.values():
        assert run.contact is not None
        assert run.contact.robot_speed < 0.05, run.contact
    stop = {name: run.states[-1].com[0, 0] for name, run in runs.items()}
    assert stop["pfs"] < stop["ps"] - 0.02, stop
    assert runs["pfs"].contact.time > runs["ps"].contact.time


def test_friendly_block_is_the_rest_rows_shifted_by_the_braking_distance():
    from baselines.mpc.controller import MPCController
    from baselines.mpc.hierarchy import passive_friendly_safety

    ctrl = MPCController(passive_friendly_safety, reaction_time=0.4, braking=2.0)
    ctrl.configure(ROBOT, preset("fine"))
    state = Plant(ROBOT, preset("fine")).initial_state()
    zones = DangerZones(0.0, np.array([[3.0, 0.2], [2.5, -1.0]]), np.array([[-0.5, 0.0], [0.0, 0.3]]),
                        np.array([0.6, 0.7]), np.array([0.05, 0.0]), np.arange(2))
    blocks, _s, _l = ctrl.model.blocks(state, zones, np.array([0.5, 0.0]), ctrl.predicted_com(state, np.array([0.5, 0.0])), names=("friendly", "collision", "settle"))
    N, J = ctrl.model.horizon, ctrl.model.settle_steps
    rest_A = np.vstack([blocks[f"collision@{N}"].A, blocks["settle"].A])
    rest_l = np.concatenate([blocks[f"collision@{N}"].lower, blocks["settle"].lower])
    s = np.array([0.5 + 0.05, 0.3])
    grow = np.tile(s * 0.4 + s**2 / 4.0, J + 1)
    np.testing.assert_array_equal(blocks["friendly"].A, rest_A)
    np.testing.assert_allclose(blocks["friendly"].lower - rest_l, grow, rtol=1e-12, atol=1e-12)
    names = ctrl.hierarchy.expand(N)
    assert "friendly" in names[0] and f"collision@{N}" not in names[0] and "settle" not in names[0]


def test_literal_passive_safety_is_not_at_rest_in_fine_preset():
    """Without the settling tail, (S) alone leaves the CoM converging at t_N: with 1.6 s plans the
    robot is touched as its last safe plan ends, still moving (why MPC_PS has the tail)."""
    from baselines.mpc.controller import MPCController
    from baselines.mpc.hierarchy import passive_safety_literal

    run = closed_loop(MPCController(passive_safety_literal), "fine", crowd=_wall(x0=3.9), seconds=20.0)
    assert run.contact is not None
    assert run.contact.robot_speed > 0.1
    assert run.contact.relative_velocity <= 0.5


def test_settling_tail_length_bounds_the_speed():
    """After J tail instants the CoM speed bound w |c_N - p_N| exp(-w J T) is below rest_speed."""
    robot = RobotConfig()
    for name in ("fine", "paper"):
        model = MPCModel(robot, preset(name))
        bound = robot.omega * (np.hypot(*robot.com_half_size) + np.hypot(*robot.cop_half_size))
        J, T = model.settle_steps, preset(name).period
        assert J >= 1
        assert bound * np.exp(-robot.omega * J * T) <= 0.05
        assert bound * np.exp(-robot.omega * (J - 1) * T) > 0.05  # and no longer than needed
    assert MPCModel(robot, preset("fine")).settle_steps == 10
    assert MPCModel(robot, preset("paper")).settle_steps == 1


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
def test_fallback_tracks_the_followed_plan_in_closed_loop(preset_name):
    """A robot that falls back follows its plan despite a deviation of its state: the capture
    point is servoed onto the plan's (open loop, exp(w T) ~ 32 per interval in `paper` would turn
    1e-4 m/s into ~1e11 m/s over 8 intervals)."""
    import dataclasses

    from baselines.mpc.controller import MPCController
    from baselines.mpc.hierarchy import time_to_danger

    robot, disc = RobotConfig(), preset(preset_name)
    controller = MPCController(time_to_danger, retry_solver=None)
    controller.configure(robot, disc)
    plant = Plant(robot, disc)
    state = plant.initial_state()
    empty = DangerZones.empty(0.0)
    vref = np.array([0.5, 0.0])
    for _ in range(3 * disc.samples_per_step):
        cs = controller.step(state, empty, vref)
        state, _ = plant.step(state, cs.cop_velocity, cs.landing, cs.advance)
    plan = controller.plan
    controller.solver_options = {"iter_limit": 1}  # every later solve fails: the robot falls back
    com = state.com.copy()
    com[1] += 1e-4  # a deviation of the CoM velocity
    state = dataclasses.replace(state, com=com)
    for k in range(1, disc.horizon + 4):
        cs = controller.step(state, empty, vref)
        assert cs.fallback and cs.plan is plan
        state, _ = plant.step(state, cs.cop_velocity, cs.landing, cs.advance)
        if k + 1 <= plan.horizon:  # within the plan: on it
            expected = plan.com[k + 1, 0]
            assert np.all(np.abs(state.com[0] - expected) < 1e-3), (k, state.com[0], expected)
    # standing at the end: the capture point on the CoP
    w = robot.omega
    assert np.all(np.abs(state.com[1] / w + state.com[2] / w**2) < 1e-6)


def test_ttd_strategy_hits_the_same_wall():
    run = closed_loop(mpc_ttd(), "fine", crowd=_wall(x0=3.9), seconds=20.0)
    assert run.contact is not None


def _random_case(rng):
    """A robot state from a short free walk, and a crowd around it."""
    disc = preset("fine")
    walk = closed_loop(mpc_ttd(), "fine", seconds=float(rng.integers(8, 30)) * disc.period)
    state = walk.states[-1]
    n = int(rng.integers(1, 8))
    angles = rng.uniform(-np.pi / 2, np.pi / 2, n)
    dist = rng.uniform(1.3, 3.8, n)
    pos = state.com[0] + np.stack([dist * np.cos(angles), dist * np.sin(angles)], axis=1)
    vel = np.stack([np.full(n, -0.5), rng.uniform(-0.2, 0.2, n)], axis=1)
    crowd = Crowd.from_people(pos - vel * state.time, vel)
    perception = PerceptionConfig(position_error=float(rng.choice([0, 0.15, 0.3])),
                                  velocity_error=float(rng.choice([0, 0.05, 0.1])))
    zones = perceive(crowd, state.time, state.com[0], perception, rng)
    return state, zones


def _sampled_ttd(controller, state, zones, tol=1e-4):
    """Solve the controller's hierarchy once; return (index of the first instant whose linearised
    collision row is violated, N + 1 if none; whether the plan meets (W) and (S))."""
    controller.configure(ROBOT, preset("fine"))
    blocks, support, layout = controller.model.blocks(
        state, zones, np.array([0.5, 0.0]), controller.predicted_com(state, np.array([0.5, 0.0]))
    )
    problem, _, _, _ = controller.build(state, zones, np.array([0.5, 0.0]))
    from baselines.lexls import solve

    x = solve(problem).x
    N = controller.model.horizon
    first = N + 1
    for k in range(1, N + 1):
        b = blocks[f"collision@{k}"]
        if np.any(b.A @ x < b.lower - tol):
            first = k
            break
    valid = all(
        np.all(blk.A @ x >= blk.lower - tol) and np.all(blk.A @ x <= blk.upper + tol)
        for blk in (blocks["walking"], blocks["stop"])
    )
    return first, valid


@pytest.mark.slow  # ~5 s: kept out of the fast subset (-m 'not slow'), in the full suite
def test_ttd_plan_time_to_danger_not_below_passive_safety():
    """Paper eq. (23) on random states and crowds (at least 100, until 50 comparisons): the time
    to danger that MPC_TTD's plan reaches (the first instant whose collision constraint it
    violates) is never earlier than MPC_PS's plan's, among the PS plans that are dynamically valid
    (meet (W) and (S))."""
    rng = np.random.default_rng(7)
    compared = 0
    strictly = 0
    cases = 0
    while cases < 100 or (compared < 50 and cases < 300):
        cases += 1
        state, zones = _random_case(rng)
        a, valid_a = _sampled_ttd(mpc_ttd(), state, zones)
        b, valid_b = _sampled_ttd(mpc_ps(), state, zones)
        assert valid_a, "MPC_TTD's first level is (W) + (S): its plans are always valid"
        if valid_b:
            compared += 1
            assert a >= b, (a, b)
            strictly += a > b
    assert compared >= 50


def test_same_seed_same_trajectory_bit_for_bit():
    rng = np.random.default_rng(3)
    pos = np.stack([rng.uniform(4, 14, 16), rng.uniform(-4, 4, 16)], axis=1)
    vel = np.stack([np.full(16, -0.5), rng.uniform(-0.2, 0.2, 16)], axis=1)
    crowd = Crowd.from_people(pos, vel)
    perception = PerceptionConfig(position_error=0.15, velocity_error=0.05)
    runs = [closed_loop(mpc_ttd(), "fine", crowd=crowd, seconds=6.0, perception=perception, seed=11)
            for _ in range(2)]
    a, b = runs
    assert len(a.states) == len(b.states)
    for sa, sb in zip(a.states, b.states, strict=True):
        assert sa == sb


def test_model_prediction_matches_the_plant_for_a_capturable_plan():
    disc = preset("fine")
    model = MPCModel(ROBOT, disc)
    plant = Plant(ROBOT, disc)
    state = RobotState(time=0.0, com=np.array([[0.0, 0.01], [0.3, -0.1], [0.2, 0.3]]),
                       feet=np.array([[0.0, 0.1], [0.0, -0.1]]), phase=7)
    support = model.support(state)
    layout = model.layout(support)
    rng = np.random.default_rng(0)
    x = rng.normal(scale=0.05, size=layout.n)
    blocks, _, _ = model.blocks(state, DangerZones.empty(0.0), np.zeros(2), np.zeros((17, 2)))
    stop = blocks["stop"]
    for a in (0, 1):
        i = layout.cop(a).start
        x[i] -= (stop.A[a] @ x - stop.lower[a]) / stop.A[a, i]
    plan = model.decode(x, state, support, layout)
    com = state.com
    for k in range(disc.horizon):
        com = plant.A @ com + np.outer(plant.B, plan.cop_velocities[k])
        np.testing.assert_allclose(com, plan.com[k + 1], atol=1e-12)
    xi_dot = plan.com[-1, 1] + plan.com[-1, 2] / ROBOT.omega
    np.testing.assert_allclose(xi_dot, 0.0, atol=1e-12)


def test_paper_preset_problem_is_well_conditioned():
    disc = preset("paper")
    model = MPCModel(ROBOT, disc)
    for M in (model.Mc, model.Mv, model.stop_row[None]):
        assert np.all(np.isfinite(M)) and np.abs(M).max() < 1e3
    assert np.exp(ROBOT.omega * disc.horizon_time) > 1e23  # what a forward condensing would face


def test_policies_by_name():
    assert baselines.names() == ["mpc_ps", "mpc_ttd", "mpc_pfs", "mpc_ttd_curb", "mpc_ttd_gentle"]
    policy = baselines.make("mpc_ttd")
    action, state = policy.predict(np.zeros(10))
    assert action.shape == (2,) and not action.any() and state is None
    assert policy.controller == "mpc_ttd"
    with pytest.raises(ConfigError, match="did you mean 'mpc_ps'"):
        baselines.make("mpc_pss")


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
def test_pattern_cache_builds_the_same_problems_as_a_fresh_model(preset_name):
    """The rows cached per gait pattern (walking, objectives, the support centres' selection)
    and the stacked problem are bit for bit those of a model that has never seen the pattern."""
    rng = np.random.default_rng(5)
    pos = np.stack([rng.uniform(3, 10, 12), rng.uniform(-3, 3, 12)], axis=1)
    vel = np.stack([np.full(12, -0.5), rng.uniform(-0.2, 0.2, 12)], axis=1)
    crowd = Crowd.from_people(pos, vel)
    perception = PerceptionConfig(position_error=0.15, velocity_error=0.05)
    ctrl = mpc_ttd()
    seconds = 6.0 if preset_name == "fine" else 12.0
    run = closed_loop(ctrl, preset_name, crowd=crowd, seconds=seconds, perception=perception, seed=2,
                      stop_at_contact=False)
    zones_of = [perceive(crowd, s.time, s.position, perception, np.random.default_rng(9))
                for s in run.states]
    vref = np.array([0.4, 0.05])
    patterns = set()
    for state, zones in zip(run.states, zones_of, strict=True):
        fresh = mpc_ttd()
        fresh.configure(RobotConfig(), preset(preset_name))
        fresh._plan, fresh._age = ctrl.plan, ctrl._age  # the same followed plan (the linearisation)
        a, ia, _, _ = ctrl.build(state, zones, vref)
        b, ib, _, _ = fresh.build(state, zones, vref)
        patterns.add(ctrl.model.pattern_key(ctrl.model.support(state)))
        assert ia == ib and len(a.levels) == len(b.levels)
        for la, lb in zip(a.levels, b.levels, strict=True):
            for name in ("A", "lower", "upper", "weights"):
                assert getattr(la, name).tobytes() == getattr(lb, name).tobytes(), (state.phase, la.name, name)
                assert not getattr(la, name).flags.writeable
        for sa, sb in zip(a.stacked(), b.stacked(), strict=True):
            assert sa.tobytes() == sb.tobytes()
    # the walk went through the initial double support and several steps of both feet
    assert len(patterns) >= 4
    assert len(ctrl.model._pattern_rows) == len(patterns)


def test_decode_reuses_the_instants_maps_only_for_the_same_state():
    model = MPCModel(RobotConfig(), preset("fine"))
    plant = Plant(RobotConfig(), preset("fine"))
    s0 = plant.initial_state()
    s1 = RobotState(time=0.1, com=s0.com + np.array([[0.01, 0.0], [0.1, 0.0], [0.0, 0.0]]), feet=s0.feet, phase=0)
    blocks, support, layout = model.blocks(s0, DangerZones.empty(0.0), np.array([0.3, 0.0]),
                                           np.zeros((model.horizon + 1, 2)))
    x = np.linspace(-0.1, 0.1, layout.n)
    fresh = MPCModel(RobotConfig(), preset("fine"))
    for state in (s0, s1):  # s0: the maps of the build; s1: another state, its own maps
        a, b = model.decode(x, state, support, layout), fresh.decode(x, state, support, layout)
        assert a.com.tobytes() == b.com.tobytes() and a.cop.tobytes() == b.cop.tobytes()


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
def test_shift_carries_an_answer_one_interval_on(preset_name):
    """MPCModel.shift (the activeset backend's starting point): the CoP plan moves on by the
    instants that passed, its last value repeated; each footstep keeps its value under its
    absolute index, a footstep new to the horizon continues the last stride; None where the
    instants do not follow; a new instant on a footstep the old horizon did not reach has its CoP
    on that footstep."""
    model = MPCModel(RobotConfig(), preset(preset_name))
    N = model.horizon
    shifted_feet = 0
    new_instant_feet = 0
    for g in range(0, 30):
        old_s, new_s = model.gait.support(g, N), model.gait.support(g + 1, N)
        old_l, new_l = model.layout(old_s), model.layout(new_s)
        x = np.arange(old_l.n, dtype=float) + 0.5
        y = model.shift(x, old_s, old_l, new_s, new_l)
        assert y.shape == (new_l.n,)
        for a in (0, 1):
            old_p, new_p = x[old_l.cop(a)], y[new_l.cop(a)]
            np.testing.assert_array_equal(new_p[:N - 1], old_p[1:])
            old_f, new_f = x[old_l.step(a)], y[new_l.step(a)]
            j = int(new_s.foot[N])
            if j != int(old_s.foot[N]) and new_s.future.size and j >= int(new_s.future[0]):
                # the new instant stands on a footstep the old horizon did not reach: its CoP
                # on that footstep (not the old last CoP, which lies on the old foot)
                assert new_p[-1] == new_f[j - int(new_s.future[0])]
                assert new_p[-1] != old_p[-1]
                new_instant_feet += 1
            else:
                assert new_p[-1] == old_p[-1]
            for j, index in enumerate(new_s.future):
                k = int(index) - int(old_s.future[0]) if old_s.future.size else None
                if k is None:  # nothing planned before: where the old CoP plan ends
                    assert new_f[j] == old_p[-1]
                elif k < old_f.size:
                    assert new_f[j] == old_f[k]
                else:
                    stride = old_f[-1] - old_f[-2] if old_f.size >= 2 else 0.0
                    assert new_f[j] == pytest.approx(old_f[-1] + stride * (k - old_f.size + 1))
            shifted_feet += int(new_s.first > old_s.first)
        # the same instant: unchanged; an earlier one, a horizon apart, or a wrong size: None
        np.testing.assert_array_equal(model.shift(x, old_s, old_l, old_s, old_l), x)
        assert model.shift(x, new_s, new_l, old_s, old_l) is None
        assert model.shift(x, old_s, old_l, model.gait.support(g + N, N), model.layout(model.gait.support(g + N, N))) is None
        assert model.shift(x[:-1], old_s, old_l, new_s, new_l) is None
    assert shifted_feet > 0  # the walk crossed footsteps
    assert new_instant_feet > 0  # and new instants started on new footsteps


def test_activeset_start_skips_the_merged_qp_only_after_a_step_that_needed_the_kernel(monkeypatch):
    """Where the last answer was not the merged QP's (a collision level could not be met), the
    next solve is told to skip that QP; a user's own merged_first is never overridden; the
    starting point is the last answer carried on (MPCModel.shift)."""
    import baselines.mpc.controller as controller_module

    calls = []
    real = controller_module.solve

    def recording(problem, backend, x0=None, **options):
        solution = real(problem, backend=backend, x0=x0, **options)
        calls.append((options.get("merged_first", True), x0, solution))
        return solution

    monkeypatch.setattr(controller_module, "solve", recording)
    rng = np.random.default_rng(3)
    pos = np.stack([rng.uniform(1.5, 4.0, 16), rng.uniform(-1.0, 1.0, 16)], axis=1)
    vel = np.stack([np.full(16, -0.5), rng.uniform(-0.1, 0.1, 16)], axis=1)
    perception = PerceptionConfig(position_error=0.15, velocity_error=0.05)
    closed_loop(mpc_ttd(), "fine", crowd=Crowd.from_people(pos, vel), seconds=4.0,
                perception=perception, seed=1, stop_at_contact=False)
    assert calls[0][1] is None  # the first step starts from zero
    skipped = 0
    for (_, _, before), (merged_first, x0, _) in zip(calls[:-1], calls[1:], strict=True):
        kernel = not before.extras["merged"] and not np.all(before.violation_norms[:-1] <= 1e-16)
        assert merged_first == (not kernel)
        assert x0 is not None
        skipped += kernel
    assert skipped > 0  # the crowd made some collision levels infeasible
    calls.clear()
    closed_loop(mpc_ttd(solver_options={"merged_first": True}), "fine", crowd=Crowd.from_people(pos, vel),
                seconds=4.0, perception=perception, seed=1, stop_at_contact=False)
    assert all(merged_first for merged_first, _, _ in calls)


def _numpy_collision_rows(model, terms):
    """The collision rows as numpy expressions (DangerZones.at, the unit normals with their
    fallbacks, the rows and their bounds): the reference of the compiled build."""
    zones, state, maps = terms.zones, terms.state, terms.maps
    N, J, T = model.horizon, model.settle_steps, model.period
    times = state.time + T * np.arange(1, N + 1)
    times = np.concatenate([times, times[-1] + T * np.arange(1, J + 1)])
    centres, radii = zones.at(times)
    sigma = model.robot.radius + radii + model.collision_margin
    pred = terms.predicted_com
    normal = pred[1:N + 1 + J, None, :] - centres
    dist = np.sqrt(np.add.reduce(normal * normal, axis=-1))
    fallback = state.com[0][None, None, :] - centres
    fdist = np.linalg.norm(fallback, axis=-1)
    fallback = np.where((fdist > 1e-9)[..., None], fallback / np.maximum(fdist, 1e-12)[..., None],
                        np.array([-1.0, 0.0]))
    normal = np.where((dist < 1e-9)[..., None], fallback, normal / np.maximum(dist, 1e-12)[..., None])
    F = model.settle_decay
    (cmx, ccx), (pmx, pcx) = maps[0]["c"], maps[0]["p"]
    (cmy, ccy), (pmy, pcy) = maps[1]["c"], maps[1]["p"]
    mx = np.concatenate([cmx[1:N + 1], F[:, None] * cmx[N] + (1.0 - F)[:, None] * pmx[N]])
    my = np.concatenate([cmy[1:N + 1], F[:, None] * cmy[N] + (1.0 - F)[:, None] * pmy[N]])
    kx = np.concatenate([ccx[1:N + 1], F * ccx[N] + (1.0 - F) * pcx[N]])
    ky = np.concatenate([ccy[1:N + 1], F * ccy[N] + (1.0 - F) * pcy[N]])
    A3 = normal[:, :, :1] * mx[:, None, :] + normal[:, :, 1:] * my[:, None, :]
    L2 = (sigma + np.einsum("ipa,ipa->ip", normal, centres)
          - normal[:, :, 0] * kx[:, None] - normal[:, :, 1] * ky[:, None])
    return normal, A3, L2


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
def test_compiled_collision_rows_are_the_numpy_rows_bit_for_bit(preset_name):
    """MPCModel.collision_rows (one compiled pass) gives the bits of the numpy expressions, also
    where a predicted CoM sits on a zone's centre (the normal then from the centre to the CoM
    now) and where the CoM now sits there too (then -x)."""
    model = MPCModel(RobotConfig(), preset(preset_name))
    N, J = model.horizon, model.settle_steps
    state = RobotState(time=1.3, com=np.array([[0.2, 0.05], [0.4, -0.1], [0.1, 0.2]]),
                       feet=np.array([[0.1, 0.1], [0.1, -0.1]]), phase=3)
    rng = np.random.default_rng(11)
    P = 7
    centres = rng.uniform(-2, 4, (P, 2))
    velocities = rng.uniform(-0.6, 0.6, (P, 2))
    centres[5] = state.com[0]  # zone 5 centred on the CoM now, at rest
    velocities[5] = 0.0
    zones = DangerZones(time=1.25, centres=centres, velocities=velocities,
                        radii=rng.uniform(0.2, 0.4, P), growth=rng.uniform(0.0, 0.1, P), ids=np.arange(P))
    pred = state.com[0] + 0.3 * rng.normal(size=(N + 1 + J, 2))
    at, _ = zones.at(state.time + model.period * np.array([3.0]))
    pred[3] = at[0, 2]  # the predicted CoM at instant 3 on zone 2's centre
    pred[4] = state.com[0]  # ... at instant 4 on zone 5's, which is on the CoM now
    terms = model.terms(state, zones, np.array([0.4, 0.0]), pred)
    rows = model.collision_rows(terms)
    normal, A3, L2 = _numpy_collision_rows(model, terms)
    assert np.array_equal(rows.normal[3, 5], [-1.0, 0.0])  # both fallbacks taken
    towards_now = state.com[0] - at[0, 2]
    np.testing.assert_allclose(rows.normal[2, 2], towards_now / np.linalg.norm(towards_now), rtol=1e-14)
    for got, want in ((rows.normal, normal), (rows.A, A3), (rows.lower, L2)):
        assert got.shape == want.shape and got.tobytes() == want.tobytes()


def _loop_remaining_trajectory(ctrl, state):
    """The followed plan from now, instant by instant (the reference of the controller's
    vectorised remaining_trajectory)."""
    from ttd_gym.robot.lipm import LIPMTrajectory

    model, plan = ctrl.model, ctrl.plan
    N, T, w = model.horizon, model.period, model.omega
    k0 = min(ctrl._age, plan.horizon)
    states, velocities = [state.com.copy()], []
    for k in range(k0, plan.horizon):
        if k > k0:
            states.append(plan.com[k].copy())
        velocities.append(plan.cop_velocities[k])
    last = plan.com[plan.horizon] if plan.horizon > k0 else state.com
    p = last[0] - last[2] / w**2
    e = last[0] - last[1] / w - p
    beta = np.exp(-w * T)
    start = len(velocities)
    for m in range(N - start):
        if m > 0 or start > 0:
            ek = e * beta**m
            states.append(np.stack([p + ek / 2.0, -w * ek / 2.0, w**2 * ek / 2.0]))
        velocities.append(np.zeros(2))
    times = state.time + T * np.arange(len(velocities) + 1)
    return LIPMTrajectory(times=times, states=np.array(states[:len(velocities)]),
                          cop_velocities=np.array(velocities), omega=w)


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
def test_remaining_trajectory_is_the_instant_by_instant_one(preset_name):
    """The followed plan's rest plus standing still, at every age of a plan (also past its end)
    and for the standing plan of a controller without one: the same bits as instant by instant."""
    ctrl = mpc_ttd()
    ctrl.configure(RobotConfig(), preset(preset_name))
    state = Plant(RobotConfig(), preset(preset_name)).initial_state()
    zones = DangerZones.empty(0.0)
    ctrl.step(state, zones, np.array([0.4, 0.0]))
    moved = RobotState(time=state.time + 0.05, com=state.com + 0.01, feet=state.feet, phase=state.phase)
    standing = ctrl._standing_plan(moved)
    for plan, ages in ((ctrl.plan, range(0, ctrl.model.horizon + 3)), (standing, (0, 1))):
        ctrl._plan = plan
        for age in ages:
            ctrl._age = age
            a, b = ctrl.remaining_trajectory(moved), _loop_remaining_trajectory(ctrl, moved)
            for name in ("times", "states", "cop_velocities"):
                got, want = getattr(a, name), getattr(b, name)
                assert got.shape == want.shape and got.tobytes() == want.tobytes(), (age, name)


def test_warm_up_compiles_the_signature_the_mpc_calls():
    """baselines.warm_up compiles the collision rows for the argument types of the MPC's own call
    (read-only zones, state and cached maps), so that workers started after it only load the
    cache instead of compiling a second signature (in a fresh process: this one's earlier tests
    may have compiled other signatures)."""
    import subprocess
    import sys

    code = (
        "import numpy as np, baselines, gymnasium as gym, ttd_gym\n"
        "from baselines.mpc import _build_kernel as k\n"
        "baselines.warm_up()\n"
        "after_warm_up = len(k.collision_rows.signatures)\n"
        "env = gym.make('ttd_gym/CrowdWalk-v0', controller='mpc_ttd', crowd_size=16,\n"
        "               position_error=0.15, velocity_error=0.05)\n"
        "env.reset(seed=3)\n"
        "seen = 0\n"
        "for _ in range(20):\n"
        "    env.step(np.zeros(2, np.float32))\n"
        "    seen = max(seen, len(env.unwrapped.world.zones))\n"
        "print(after_warm_up, len(k.collision_rows.signatures), seen > 0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    # one signature after the warm-up and still one after steps that built collision rows
    assert out.stdout.split() == ["1", "1", "True"], out.stdout + out.stderr


def test_parallel_warm_up_compiles_the_solver_in_a_second_process_and_falls_back(monkeypatch):
    """``warm_up(parallel=True)``: where the solver has no cache, a second Python process compiles
    it (here it only loads the cache: it must run and exit 0 from any working directory); where
    that process cannot start or hangs past the timeout (then it is killed), this one compiles the
    solver itself; where the cache exists, no second process starts."""
    import subprocess

    import baselines

    child = baselines._start_solver_compile()
    assert child is not None and child.wait(timeout=300) == 0
    started = []
    monkeypatch.setattr(baselines, "_solver_cached", lambda: False)
    monkeypatch.setattr(baselines, "_start_solver_compile", lambda: started.append(1))  # None: no process
    assert baselines.warm_up(parallel=True) >= 0.0 and started == [1]

    class Hangs:  # a second process that never ends: given up after the timeout, and killed
        killed = False

        def wait(self, timeout=None):
            if timeout is not None and not self.killed:
                raise subprocess.TimeoutExpired("python", timeout)
            return -9

        def kill(self):
            self.killed = True

    hung = Hangs()
    monkeypatch.setattr(baselines, "_start_solver_compile", lambda: hung)
    assert baselines.warm_up(parallel=True) >= 0.0 and hung.killed
    monkeypatch.setattr(baselines, "_solver_cached", lambda: True)
    monkeypatch.setattr(baselines, "_start_solver_compile", lambda: started.append(1))
    assert baselines.warm_up(parallel=True) >= 0.0 and started == [1]
    from baselines.lexls.activeset_ import _compiled

    assert _compiled().solve.signatures  # the solver is ready in this process


def test_blocks_reject_a_predicted_com_of_the_wrong_shape():
    model = MPCModel(RobotConfig(), preset("fine"))
    state = Plant(RobotConfig(), preset("fine")).initial_state()
    zones = DangerZones(time=0.0, centres=np.array([[2.0, 0.0]]), velocities=np.zeros((1, 2)),
                        radii=np.array([0.3]), growth=np.zeros(1), ids=np.arange(1))
    for bad in (np.zeros((model.horizon + 1, 3)), np.zeros(model.horizon + 1), np.zeros((0, 2))):
        with pytest.raises(ConfigError, match="predicted_com must be an array"):
            model.blocks(state, zones, np.zeros(2), bad)
