"""The MPC build's fast paths give exactly what the plainer code they replace gives, bit for bit.

The model computes both axes' constants at once (``_com_maps_both``, ``_feet_both``, the walking,
objectives and stop blocks), keeps what depends on the gait pattern or the layout only, and the
controller stacks the blocks in one pass; each is compared here with the per-axis code (the
blocks with ``terms.stacked = None`` take it) or with the code it replaced, on real MPC steps of
both presets and strategies (with the paper's perception errors, and from the standing double
support on, where the walking block takes its hull branch).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import ttd_gym  # noqa: F401  (registers the environment)
from baselines.lexls import sequential_
from baselines.mpc import controller as controller_module
from baselines.mpc.model import Block, _block
from ttd_gym.errors import ConfigError
from ttd_gym.robot.gait import DOUBLE_SUPPORT, Support


def _same(a: np.ndarray | None, b: np.ndarray | None) -> bool:
    if a is None or b is None:
        return a is None and b is None
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _steps(controller: str, preset: str, steps: int, seed: int = 3):
    """(env, controller, state, zones, reference velocity) before each of ``steps`` MPC steps."""
    env = gym.make("ttd_gym/CrowdWalk-v0", controller=controller, preset=preset, crowd_size=16,
                   position_error=0.15, velocity_error=0.05)
    env.reset(seed=seed)
    u = env.unwrapped
    action = np.zeros(2, np.float32)
    for _ in range(steps):
        world = u.world
        yield u, u.controller, world.state, world.zones, u._reference.copy()
        _obs, _r, terminated, truncated, _info = env.step(action)
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)


def _old_predicted_com(ctrl, state, reference_velocity):
    """The code ``predicted_com`` had before its index arrays were kept per (age, plan length)."""
    model = ctrl.model
    N, J = model.horizon, model.settle_steps
    if ctrl._plan is None:
        t = model.period * np.arange(N + 1 + J)
        return state.com[0][None, :] + t[:, None] * np.asarray(reference_velocity)[None, :]
    plan = ctrl._plan
    idx = ctrl._age + np.arange(N + 1 + J)
    out = plan.com[np.minimum(idx, plan.horizon), 0, :]
    if ctrl._age + N + J > plan.horizon:
        beyond = idx > plan.horizon
        last = plan.com[plan.horizon]
        p_end = last[0] - last[2] / model.omega**2
        decay = np.exp(-model.omega * model.period * (idx[beyond] - plan.horizon))
        out[beyond] = p_end + (last[0] - p_end) * decay[:, None]
    return out


def _old_stop(model, terms) -> tuple[np.ndarray, np.ndarray]:
    state, layout = terms.state, terms.layout
    stop_A = np.zeros((2, layout.n))
    stop_b = np.zeros(2)
    for a in (0, 1):
        p0 = state.com[0, a] - state.com[2, a] / model.omega**2
        xi0 = state.com[0, a] + state.com[1, a] / model.omega
        stop_A[a, layout.cop(a)] = model.stop_row[1:]
        stop_b[a] = (xi0 - p0) - model.stop_row[0] * p0
    return stop_A, stop_b


@pytest.mark.parametrize("controller,preset,steps", [("mpc_ttd", "fine", 70), ("mpc_ps", "fine", 40),
                                                     ("mpc_ttd", "paper", 12), ("mpc_ps", "paper", 8)])
def test_both_axes_at_once_are_the_per_axis_blocks_bit_for_bit(controller: str, preset: str, steps: int) -> None:
    hull_seen = single_seen = False
    for _env, ctrl, state, zones, vref in _steps(controller, preset, steps):
        model = ctrl.model
        predicted = ctrl.predicted_com(state, vref)
        assert _same(predicted, _old_predicted_com(ctrl, state, vref))
        fast = model.terms(state, zones, vref, predicted)
        plain = model.terms(state, zones, vref, predicted)
        plain.stacked = None  # the per-axis code
        # the maps and the support centres: the rows of the (2, .) arrays are the per-axis arrays
        for a in (0, 1):
            ref = model.com_maps(state, fast.layout, a)
            for name, (mat, const) in ref.items():
                assert fast.maps[a][name][0] is mat
                assert _same(fast.maps[a][name][1], const)
            sel, const = model._foot_terms(state, fast.support, fast.layout, a, fast.pattern)
            assert fast.feet[a][0] is sel and _same(fast.feet[a][1], const)
            assert _same(fast.stacked["feet"][a], const)
        standing = bool((fast.support.foot[1:] == DOUBLE_SUPPORT).any())
        hull_seen |= standing
        single_seen |= not standing
        for name in ("walking", "objectives", "stop"):
            got = getattr(model, f"block_{name}")(fast)
            want = getattr(model, f"block_{name}")(plain)
            for field in ("A", "lower", "upper", "weights"):
                assert _same(getattr(got, field), getattr(want, field)), (name, field)
        rows = model.collision_rows(fast)
        if rows is not None and model.settle_steps:  # the settling tail: views, not np.vstack's copy
            settle = model.block_settle(fast)
            N = model.horizon
            assert _same(settle.A, np.vstack(rows.A[N:]))
            assert _same(settle.lower, np.concatenate(rows.lower[N:]))
            assert _same(settle.upper, np.full(settle.A.shape[0], np.inf))
        stop_A, stop_b = _old_stop(model, fast)
        stop = model.block_stop(fast)
        assert _same(stop.A, stop_A) and _same(stop.lower, stop_b) and _same(stop.upper, stop_b)
    assert hull_seen and single_seen  # both branches of the walking block were compared


def test_the_controllers_stack_is_its_blocks_in_level_order() -> None:
    for _env, ctrl, state, zones, vref in _steps("mpc_ttd", "fine", 15):
        problem, index, _support, _layout = ctrl.build(state, zones, vref)
        blocks, _s, _l = ctrl.model.blocks(state, zones, vref, ctrl.predicted_com(state, vref),
                                           names=ctrl._block_names)
        parts, ends, levels = [], [], []
        for i, names in enumerate(ctrl._levels):
            got = [blocks[n] for n in names if n in blocks and blocks[n].A.shape[0] > 0]
            if got:
                parts += got
                ends.append(sum(b.A.shape[0] for b in parts))
                levels.append(i)
        A, lo, up, w, bp = problem.stacked()
        assert index == levels and bp.tolist() == ends
        assert _same(A, np.concatenate([b.A for b in parts]))
        assert _same(lo, np.concatenate([b.lower for b in parts]))
        assert _same(up, np.concatenate([b.upper for b in parts]))
        assert _same(w, np.concatenate([np.ones(b.A.shape[0]) if b.weights is None else b.weights
                                        for b in parts]))
        assert [problem.levels[k].name for k in range(len(problem))] == [ctrl.level_names[i] for i in index]


def test_the_stack_still_names_a_block_with_weights_of_the_wrong_shape(monkeypatch) -> None:
    gen = _steps("mpc_ttd", "fine", 3)
    _env, ctrl, state, zones, vref = next(gen)
    plain_blocks = ctrl.model.blocks

    def bad_blocks(*args, **kwargs):
        blocks, support, layout = plain_blocks(*args, **kwargs)
        good = blocks["objectives"]
        blocks["objectives"] = Block(good.A, good.lower, good.upper, np.ones(3))
        return blocks, support, layout

    monkeypatch.setattr(ctrl.model, "blocks", bad_blocks)
    with pytest.raises(ConfigError, match=r"block 'objectives' has 64 rows but weights of shape \(3,\)"):
        ctrl.build(state, zones, vref)


def test_fast_blocks_are_ordinary_frozen_blocks() -> None:
    A, lo, up = np.zeros((2, 3)), np.zeros(2), np.ones(2)
    b = _block(A, lo, up)
    assert b == Block(A, lo, up) and b.rows == 2 and b.weights is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.A = A  # frozen like any Block


def test_support_properties_are_computed_once_and_right() -> None:
    for foot in ([-1, -1, 0, 0, 1, 1, 2], [3, 3, 4], [2, 2, 2], [-1, -1, -1]):
        s = Support(g0=5, foot=np.array(foot))
        first, last = int(foot[0]), int(foot[-1])
        want = np.arange(max(first, 0) + 1, last + 1) if last > first else np.arange(0)
        assert s.first == first and s.last == last
        assert s.future.tolist() == want.tolist() and s.future is s.future
        with pytest.raises(ValueError):
            s.future[...] = 0  # shared: read-only


def test_the_merged_qps_cost_matrix_is_found_again_only_for_the_same_rows() -> None:
    rng = np.random.default_rng(0)
    A = rng.normal(size=(8, 5))
    w = rng.uniform(0.5, 2.0, size=8)
    w2 = w**2
    sequential_._COST_CACHE.clear()

    def fresh(A: np.ndarray, w2: np.ndarray, reg: float) -> np.ndarray:
        P = 2.0 * (A.T @ (w2[:, None] * A))
        P.flat[:: P.shape[0] + 1] += 2.0 * reg * sequential_._norm2(A, w2)
        return P

    P = sequential_._merged_cost_matrix(A, w, w2, 1e-10)
    assert _same(P, fresh(A, w2, 1e-10))
    assert sequential_._merged_cost_matrix(A.copy(), w.copy(), w2, 1e-10) is P  # the same bytes
    A2 = A.copy()
    A2[3, 1] = np.nextafter(A2[3, 1], np.inf)  # one ulp: another matrix
    assert _same(sequential_._merged_cost_matrix(A2, w, w2, 1e-10), fresh(A2, w2, 1e-10))
    w3 = w.copy()
    w3[0] *= 2.0
    assert _same(sequential_._merged_cost_matrix(A, w3, w3**2, 1e-10), fresh(A, w3**2, 1e-10))
    assert _same(sequential_._merged_cost_matrix(A, w, w2, 1e-6), fresh(A, w2, 1e-6))
    assert _same(sequential_._merged_cost_matrix(A.reshape(5, 8)[:, :5], w[:5], w2[:5], 1e-10),
                 fresh(A.reshape(5, 8)[:, :5], w2[:5], 1e-10))
    for i in range(3 * sequential_._COST_CACHE_SIZE):  # the cache stays bounded
        sequential_._merged_cost_matrix(A + i, w, w2, 1e-10)
    assert len(sequential_._COST_CACHE) == sequential_._COST_CACHE_SIZE


def test_predicted_com_indices_depend_on_age_and_plan_length_only() -> None:
    seen = set()
    for _env, ctrl, state, _zones, vref in _steps("mpc_ps", "fine", 30):
        if ctrl._plan is not None:
            seen.add((ctrl._age, ctrl._plan.horizon))
        assert _same(ctrl.predicted_com(state, vref), _old_predicted_com(ctrl, state, vref))
    assert controller_module.MPCController is not None and seen


def test_plan_and_support_arrays_are_computed_once_read_only_and_right() -> None:
    for _env, ctrl, _state, _zones, _vref in _steps("mpc_ttd", "fine", 12):
        plan = ctrl.plan
        if plan is None:
            continue
        want = np.diff(plan.cop, axis=0) / plan.period
        assert _same(plan.cop_velocities, want) and plan.cop_velocities is plan.cop_velocities
        assert plan.horizon == plan.cop.shape[0] - 1
        f = plan.support.foot
        assert _same(plan.support.transfers, (f[1:] != f[:-1]) & (f[:-1] >= 0))
        with pytest.raises(ValueError):
            plan.cop_velocities[0, 0] = 1.0
        with pytest.raises(ValueError):
            plan.support.transfers[0] = True


def test_remaining_trajectory_keeps_its_standing_tail_per_count() -> None:
    for _env, ctrl, state, _zones, _vref in _steps("mpc_ttd", "paper", 10):
        if ctrl.plan is None:
            continue
        got = ctrl.remaining_trajectory(state)
        again = ctrl.remaining_trajectory(state)  # from the kept arrays
        for field in ("times", "states", "cop_velocities"):
            assert _same(getattr(got, field), getattr(again, field))
        model = ctrl.model
        w, T = model.omega, model.period
        beta = np.exp(-w * T)
        K = got.states.shape[0]
        assert _same(got.times, state.time + T * np.arange(K + 1))
        for (m0, count), decay in ctrl._stand_decay.items():
            assert _same(decay, np.array([beta**m for m in range(m0, count)]))


@pytest.mark.parametrize("controller,preset,steps", [("mpc_ttd", "fine", 120), ("mpc_ps", "fine", 80),
                                                     ("mpc_ttd", "paper", 30), ("mpc_ps", "paper", 20)])
def test_the_stack_in_one_pass_is_the_blocks_stack_bit_for_bit(controller: str, preset: str, steps: int,
                                                               monkeypatch) -> None:
    """MPCModel.stacked_problem (the built-in blocks' stack in one compiled pass) against the
    controller's stack of MPCModel.blocks, step by step, and the maps it leaves for decode()."""
    from baselines.mpc import model as model_module

    stock = model_module._stock
    used = 0
    people_seen = nobody_seen = False
    for _env, ctrl, state, zones, vref in _steps(controller, preset, steps):
        model = ctrl.model
        vref = np.asarray(vref, dtype=np.float64)
        fast = model.stacked_problem(state, zones, vref, ctrl.predicted_com(state, vref), ctrl._levels)
        fast_maps = model._last_maps
        monkeypatch.setattr(model_module, "_stock", lambda m: False)
        problem, index, support, layout = ctrl.build(state, zones, vref)
        monkeypatch.setattr(model_module, "_stock", stock)
        plain_maps = model._last_maps
        if fast is None:
            continue
        used += 1
        people_seen |= len(zones) > 0
        nobody_seen |= len(zones) == 0
        arrays, fast_index, fast_support, fast_layout = fast
        for got, want in zip(arrays, problem.stacked(), strict=True):
            assert _same(got, want)
        assert fast_index == index and fast_support is support and fast_layout is layout
        assert fast_maps[0] is state and fast_maps[1] == plain_maps[1]
        for a in (0, 1):
            for name in ("c", "v", "p"):
                assert fast_maps[2][a][name][0] is plain_maps[2][a][name][0]
                assert _same(fast_maps[2][a][name][1], plain_maps[2][a][name][1])
        # and the controller's own build takes it, with the levels' names
        built, built_index, _s, _l = ctrl.build(state, zones, vref)
        assert _same(built.stacked()[0], arrays[0]) and built_index == index
        assert [lev.name for lev in built.levels] == [lev.name for lev in problem.levels]
    assert used >= steps // 2  # (not on a pattern's first step, nor in the standing double support)
    if preset == "fine":
        assert people_seen


def test_the_stack_in_one_pass_stands_aside_where_it_does_not_apply(monkeypatch) -> None:
    from baselines.mpc import model as model_module
    from baselines.strategies import mpc_ttd

    _env, ctrl, state, zones, vref = _last(_steps("mpc_ttd", "fine", 40))
    model = ctrl.model
    vref = np.asarray(vref, dtype=np.float64)
    pred = ctrl.predicted_com(state, vref)
    assert model.stacked_problem(state, zones, vref, pred, ctrl._levels) is not None
    # a block it does not build (the curb), a predicted CoM without its tail, a replaced method
    assert model.stacked_problem(state, zones, vref, pred, (("walking", "stop"), ("curb@1",), ("objectives",))) is None
    assert model.stacked_problem(state, zones, vref, pred[: model.horizon + 1], ctrl._levels) is None
    monkeypatch.setattr(model, "collision_rows", lambda terms: None)
    assert model.stacked_problem(state, zones, vref, pred, ctrl._levels) is None
    monkeypatch.undo()
    monkeypatch.setattr(model_module.MPCModel, "block_stop", lambda self, terms: None)
    assert model.stacked_problem(state, zones, vref, pred, ctrl._levels) is None
    monkeypatch.undo()
    # the standing double support (the walking block's hull): the first steps of an episode
    fresh = mpc_ttd()
    start = fresh.model.support(fresh_state := _first_state())
    assert (start.foot[1:] == DOUBLE_SUPPORT).any()
    fresh.build(fresh_state, zones, vref)  # fills the pattern's cache entry
    assert fresh.model.stacked_problem(fresh_state, zones, vref, fresh.predicted_com(fresh_state, vref),
                                       fresh._levels) is None


def test_a_non_finite_state_is_still_named_by_the_validating_path() -> None:
    from baselines.lexls import ProblemError
    from ttd_gym.robot.plant import RobotState

    _env, ctrl, state, zones, vref = _last(_steps("mpc_ttd", "fine", 30))
    vref = np.asarray(vref, dtype=np.float64)
    assert ctrl.model.stacked_problem(state, zones, vref, ctrl.predicted_com(state, vref), ctrl._levels) is not None
    com = state.com.copy()
    com[1, 0] = np.nan
    bad = RobotState(time=state.time, com=com, feet=state.feet, phase=state.phase)
    pred = ctrl.predicted_com(state, vref)
    assert ctrl.model.stacked_problem(bad, zones, vref, pred, ctrl._levels) is None
    with pytest.raises(ProblemError, match="walking"):
        ctrl.build(bad, zones, vref)


def _last(steps):
    """The last of an iterator's items."""
    item = None
    for item in steps:  # noqa: B007
        pass
    return item


def _first_state():
    from ttd_gym.config import RobotConfig
    from ttd_gym.config import preset as preset_of
    from ttd_gym.robot.plant import Plant

    return Plant(RobotConfig(), preset_of("fine")).initial_state()


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
def test_the_compiled_shift_is_the_python_one_bit_for_bit(preset_name: str) -> None:
    """MPCModel.shift of a solution's read-only x (the compiled copy) against the same x writable
    (the Python code), for every gait instant and every distance that follows, random answers."""
    from baselines.mpc.model import MPCModel
    from ttd_gym.config import RobotConfig
    from ttd_gym.config import preset as preset_of

    model = MPCModel(RobotConfig(), preset_of(preset_name))
    N = model.horizon
    rng = np.random.default_rng(7)
    compared = 0
    for g in range(-2, 3 * N):
        for d in range(0, N + 1):
            old_s, new_s = model.gait.support(max(g, 0), N), model.gait.support(max(g, 0) + d, N)
            old_l, new_l = model.layout(old_s), model.layout(new_s)
            x = rng.normal(size=old_l.n) * 10.0 ** rng.integers(-3, 3)
            frozen = x.copy()
            frozen.setflags(write=False)
            plain = model.shift(x, old_s, old_l, new_s, new_l)
            fast = model.shift(frozen, old_s, old_l, new_s, new_l)
            if plain is None:
                assert fast is None
                continue
            assert _same(fast, plain), (g, d)
            compared += 1
    assert compared > 2 * N
