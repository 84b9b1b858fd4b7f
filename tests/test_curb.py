"""MPC_TTD_CURB: the curb on fast collisions is active exactly where its design says."""

from __future__ import annotations

import numpy as np
import pytest
from mpc_helpers import closed_loop

from baselines.mpc.controller import MPCController
from baselines.mpc.hierarchy import time_to_danger_curb
from baselines.registry import make_controller, strategy
from ttd_gym.config import RobotConfig, preset
from ttd_gym.errors import ConfigError
from ttd_gym.robot.plant import Plant
from ttd_gym.zones import DangerZones

ROBOT = RobotConfig()


def _zones() -> DangerZones:
    # an oncoming person on the robot's path, one crossing near it, one far away
    return DangerZones(0.0, np.array([[1.9, 0.1], [1.0, -1.6], [6.0, 3.0]]),
                       np.array([[-0.5, 0.0], [0.0, 0.5], [-0.5, 0.0]]),
                       np.array([0.65, 0.5, 0.5]), np.array([0.05, 0.0, 0.0]), np.arange(3))


def _unmet(ctrl, state, zones, pred, margin=0.0):
    """Independently: per instant k = 1..N, the people whose (C) row the predicted CoM violates
    (or meets by less than ``margin``)."""
    N = ctrl.model.horizon
    times = state.time + ctrl.model.period * np.arange(1, N + 1)
    centres, radii = zones.at(times)
    gap = np.linalg.norm(pred[1 : N + 1, None, :] - centres, axis=2)
    return gap < ROBOT.radius + radii + ctrl.model.collision_margin + margin


@pytest.mark.parametrize("margin", [0.0, 0.3])
@pytest.mark.parametrize("mode", ["towards", "closing", "speed", "relative", "lateral"])
def test_curb_rows_exist_exactly_at_the_unmet_instants_and_people(mode, margin):
    ctrl = make_controller("mpc_ttd_curb", curb_mode=mode, curb_speed=0.2, curb_margin=margin)
    state = Plant(ROBOT, preset("fine")).initial_state()
    zones = _zones()
    vref = np.array([0.5, 0.0])
    pred = ctrl.predicted_com(state, vref)
    unmet = _unmet(ctrl, state, zones, pred, margin)
    assert unmet.any() and not unmet.all() and not unmet[:, 2].any()  # the test has both cases
    if margin:  # the margin adds instants where the rows are met, but by less than it
        assert (unmet & ~_unmet(ctrl, state, zones, pred)).any()
    blocks, _, layout = ctrl.model.blocks(state, zones, vref, pred, names=("curb",))
    maps = [ctrl.model.com_maps(state, layout, a)["v"] for a in (0, 1)]
    N = ctrl.model.horizon
    assert set(blocks) == {f"curb@{k}" for k in range(1, N + 1) if unmet[k - 1].any()}
    times = state.time + ctrl.model.period * np.arange(1, N + 1)
    centres, _ = zones.at(times)
    single = 0
    for k in range(1, N + 1):
        if not unmet[k - 1].any():
            continue
        b = blocks[f"curb@{k}"]
        if mode == "speed":  # |c_dot_x|, |c_dot_y| <= 0.2 at t_k
            np.testing.assert_allclose(b.A, np.vstack([maps[0][0][k], maps[1][0][k]]))
            np.testing.assert_allclose(b.upper, 0.2 - np.array([maps[0][1][k], maps[1][1][k]]))
            np.testing.assert_allclose(b.lower, -0.2 - np.array([maps[0][1][k], maps[1][1][k]]))
            continue
        if mode == "lateral":  # |c_dot_y| <= 0.2 at t_k
            np.testing.assert_allclose(b.A, maps[1][0][k][None, :])
            np.testing.assert_allclose(b.upper, [0.2 - maps[1][1][k]])
            np.testing.assert_allclose(b.lower, [-0.2 - maps[1][1][k]])
            continue
        people = np.nonzero(unmet[k - 1])[0]
        if mode == "relative":
            # the CoM's velocity relative to every such person in the octagon of inradius 0.2:
            # checked on velocities, c_dot_k = V u + v0, against each person separately
            V = np.vstack([maps[0][0][k], maps[1][0][k]])
            v0 = np.array([maps[0][1][k], maps[1][1][k]])
            angles = np.arange(8) * np.pi / 4
            d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
            assert b.rows == 8 and np.all(b.lower == -np.inf)
            rng = np.random.default_rng(3)
            verdicts = set()
            for cdot in zones.velocities[people[0]] + rng.uniform(-0.4, 0.4, size=(200, 2)):
                u = np.linalg.pinv(V) @ (cdot - v0)  # a decision variable giving this velocity
                inside = all(np.all(d @ (cdot - zones.velocities[p]) <= 0.2) for p in people)
                assert inside == bool(np.all(b.A @ u <= b.upper + 1e-12))
                verdicts.add(inside)
            if people.size == 1:  # both sides of the octagon drawn (two people's may not meet)
                assert verdicts == {True, False}
                single += 1
            continue
        assert b.rows == people.size
        n = pred[k] - centres[k - 1, people]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        # n^T c_dot_k >= -0.2: the CoM approaches each such person at 0.2 m/s at most ("closing": the
        # robot and the person close in at 0.2 m/s at most, n^T (c_dot_k - z_hat_dot) >= -0.2)
        shift = np.einsum("pa,pa->p", n, zones.velocities[people]) if mode == "closing" else 0.0
        np.testing.assert_allclose(b.A, n[:, :1] * maps[0][0][k] + n[:, 1:] * maps[1][0][k], atol=1e-12)
        np.testing.assert_allclose(b.lower, -0.2 + shift - n[:, 0] * maps[0][1][k] - n[:, 1] * maps[1][1][k],
                                   atol=1e-12)
        assert np.all(b.upper == np.inf)
    if mode == "relative":
        assert single  # some instant has one such person


def test_no_curb_without_unmet_rows_and_then_exactly_mpc_ttd():
    state = Plant(ROBOT, preset("fine")).initial_state()
    far = DangerZones(0.0, np.array([[9.0, 3.0]]), np.array([[-0.5, 0.0]]), np.array([0.5]), np.array([0.0]),
                      np.arange(1))
    ctrl = make_controller("mpc_ttd_curb")
    blocks, _, _ = ctrl.model.blocks(state, far, np.array([0.5, 0.0]), ctrl.predicted_com(state, np.array([0.5, 0.0])),
                                     names=("curb",))
    assert blocks == {}
    curb = closed_loop(make_controller("mpc_ttd_curb"), "fine", seconds=3.0)
    ttd = closed_loop(make_controller("mpc_ttd"), "fine", seconds=3.0)
    for a, b in zip(curb.states, ttd.states, strict=True):
        np.testing.assert_array_equal(a.com, b.com)


def test_curb_hierarchy_and_options():
    levels = time_to_danger_curb(3).expand(3)
    assert levels == (("walking", "stop"), ("collision@1",), ("curb@1",), ("collision@2",), ("curb@2",),
                      ("collision@3",), ("curb@3",), ("objectives",))
    assert dict(strategy("mpc_ttd_curb").options) == {"curb_mode": "speed", "curb_speed": 0.1}
    with pytest.raises(ConfigError, match="curb_mode"):
        MPCController(time_to_danger_curb, curb_mode="fast")
    with pytest.raises(ConfigError, match="curb_speed"):
        MPCController(time_to_danger_curb, curb_speed=float("nan"))


def test_curb_margin_must_be_a_nonnegative_distance():
    with pytest.raises(ConfigError, match="curb_margin"):
        make_controller("mpc_ttd_curb", curb_margin=-0.1)
    with pytest.raises(ConfigError, match="curb_margin"):
        make_controller("mpc_ttd_curb", curb_margin=float("nan"))


def _relative_excess(plan, zones, gate, speed=0.4):
    """Independently: the squared excess, summed over the gated instants and the octagon's 8
    directions, of the plan's CoM velocity relative to the gated people (each direction held to
    the tightest of them), i.e. the cost of MPC_TTD_GENTLE's curb level."""
    angles = np.arange(8) * np.pi / 4
    d = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    velocity = plan.com[1:, 1]  # (N, 2)
    cost = 0.0
    for k, row in enumerate(gate):
        people = np.nonzero(row)[0]
        if people.size:
            bound = speed + np.min(zones.velocities[people] @ d.T, axis=0)
            cost += float(np.sum(np.maximum(0.0, d @ velocity[k] - bound) ** 2))
    return cost


def test_gentle_hierarchy_and_options():
    from baselines.mpc.hierarchy import time_to_danger_gentle

    assert time_to_danger_gentle(3).expand(3) == (
        ("walking", "stop"), ("curb@1", "curb@2", "curb@3"), ("collision@1",), ("collision@2",),
        ("collision@3",), ("objectives",))
    assert dict(strategy("mpc_ttd_gentle").options) == {"curb_mode": "relative", "curb_speed": 0.4}


def test_gentle_never_trades_its_curb_for_time_to_danger():
    """On the same instant, MPC_TTD's plan moves faster than 0.4 m/s relative to a person it is
    planned to collide with; MPC_TTD_GENTLE's plan meets its curb level (it is the level right below
    the walking constraints, which MPC_TTD's plan meets too, so its cost can be no higher)."""
    state = Plant(ROBOT, preset("fine")).initial_state()
    zones = _zones()
    vref = np.array([0.5, 0.0])
    costs = {}
    for name in ("mpc_ttd", "mpc_ttd_gentle"):
        ctrl = make_controller(name)
        ctrl.configure(ROBOT, preset("fine"))
        gate = _unmet(ctrl, state, zones, ctrl.predicted_com(state, vref))
        assert gate.any()
        step = ctrl.step(state, zones, vref)
        assert not step.fallback
        costs[name] = _relative_excess(step.plan, zones, gate)
    assert costs["mpc_ttd"] > 1e-3  # MPC_TTD does move fast relative to the person here
    assert costs["mpc_ttd_gentle"] <= 1e-9


def test_curb_window_keeps_only_the_near_instants():
    state = Plant(ROBOT, preset("fine")).initial_state()
    zones = _zones()
    vref = np.array([0.5, 0.0])
    full = make_controller("mpc_ttd_curb", curb_mode="relative", curb_speed=0.4, curb_margin=0.3)
    near = make_controller("mpc_ttd_curb", curb_mode="relative", curb_speed=0.4, curb_margin=0.3, curb_window=0.75)
    pred = full.predicted_com(state, vref)
    a, _, _ = full.model.blocks(state, zones, vref, pred, names=("curb",))
    b, _, _ = near.model.blocks(state, zones, vref, pred, names=("curb",))
    period = full.model.period
    assert any(int(k.split("@")[1]) * period > 0.75 for k in a)  # the window does remove some
    assert set(b) == {k for k in a if int(k.split("@")[1]) * period <= 0.75 + 1e-9} and b
    for k in b:
        np.testing.assert_array_equal(a[k].A, b[k].A)
        np.testing.assert_array_equal(a[k].upper, b[k].upper)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match="curb_window"):
            make_controller("mpc_ttd_curb", curb_window=bad)
