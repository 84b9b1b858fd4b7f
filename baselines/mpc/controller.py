"""The receding-horizon lexicographic MPC, as a :class:`ttd_gym.control.WalkingController`."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from baselines.lexls import Level, LexError, LexProblem, solve
from baselines.mpc.hierarchy import Hierarchy
from baselines.mpc.model import Block, MPCModel
from ttd_gym.config import Discretisation, RobotConfig, preset
from ttd_gym.control import ControlStep
from ttd_gym.errors import ConfigError
from ttd_gym.geometry import time_to_danger
from ttd_gym.robot.gait import Gait, Support
from ttd_gym.robot.lipm import LIPMTrajectory
from ttd_gym.robot.plan import Plan
from ttd_gym.robot.plant import RobotState
from ttd_gym.validation import check_choice, check_nonnegative, check_positive, finite_pair
from ttd_gym.zones import DangerZones

__all__ = ["CURB_MODES", "MPCController", "RETRY_OPTIONS"]

#: the squared violation of every level but the last below which a step's next solve tries the
#: merged QP first again (MPCController._activeset_start)
_MERGED_AGAIN = 1e-16

#: How far above the acceptance tolerance the first level's optimum must violate a row for the
#: activeset backend to stop there (option ``stop_above``; MPCController.step): every optimum of
#: a level has the same violations, and on 561 recorded kernel calls the first level's worst
#: violation after it and after the last level agreed to 5e-12, so the accept/fall-back decision
#: is the one the whole solve gives.
_STOP_MARGIN = 1e-9

#: What block ``"curb"`` bounds (MPC_TTD_CURB): the CoM's speed towards each person whose collision
#: row is unmet, the closing speed with that person, both components of the CoM's velocity, or the
#: CoM's velocity relative to each such person (an octagon of inradius ``curb_speed``), or its
#: lateral component alone (``|c_dot_y| <= curb_speed``).
CURB_MODES: tuple[str, ...] = ("towards", "closing", "speed", "relative", "lateral")

#: Options of the cascade when it re-solves a problem DAQP failed on inside the control loop: the
#: kept bands widened 1e-10 and no face polish, the settings the committed results (results/)
#: were produced with. The reference's defaults (tol 1e-13, polish) are tighter; on `paper`
#: problems, where most MPC_TTD steps are retried, they would change the episodes.
RETRY_OPTIONS: dict[str, Any] = {"tol": 1e-10, "polish": False}


class MPCController:
    """Plans with a lexicographic MPC at every instant and follows the first interval.

    When the highest level (which holds the walking constraints in every hierarchy, and collision
    avoidance too in MPC_PS) cannot be met with zero violation (max row violation above
    ``tolerance``, 1 mm by default: the fixed-timing gait makes (W) + (S) only nearly recursively
    feasible, and sub-millimetre violations of a CoP box or a separation are physically
    negligible), or the solver fails, the controller keeps following the plan it already has
    (the paper's fallback: that plan stops the robot safely) and records a fallback. With the
    ``activeset`` solver the lower levels are then not solved at all (option ``stop_above``, the
    tolerance + 1e-9: status ``"stopped"``, their violations NaN), since every optimum of the
    first level has the same violations and so the same verdict. The followed
    plan is tracked in closed loop: the planned CoP velocity plus a dead-beat correction of the
    capture point's deviation from the plan (an accepted plan meets (S) only to ``tolerance``, and
    the unstable mode amplifies any deviation by ``exp(w T)`` per interval, ~32 in ``paper``).
    Beyond the end of the followed plan the robot stands, the CoP servoing the capture point onto
    itself.

    ``solver`` is the lexls backend of every step: ``"activeset"`` (default since 2026-12-17:
    the sequential backend's merged QP, then a primal active-set method compiled by numba; see
    ``docs/solver.md``), ``"sequential"`` (exact, all quadprog; the default from 2026-12-16 to
    2026-12-17, and ``solver="sequential"`` reproduces the results made with it), ``"daqp"``
    (the default before 2026-12-16; reproduces the results made before then) or ``"cascade"``.
    If the solver raises (e.g. a DAQP exit flag it does not document), the same problem is solved
    again with ``retry_solver`` (the reference cascade by default, with ``retry_options``:
    :data:`RETRY_OPTIONS` for the cascade) and ``extras["retried"]`` is set.
    """

    def __init__(
        self,
        hierarchy: Hierarchy | Callable[[int], Hierarchy],
        *,
        solver: str = "activeset",
        solver_options: dict[str, Any] | None = None,
        retry_solver: str | None = "cascade",
        retry_options: dict[str, Any] | None = None,
        velocity_weight: float = 0.5,
        cop_weight: float = 150.0,
        collision_margin: float = 0.01,
        rest_speed: float = 0.05,
        reaction_time: float = 0.5,
        braking: float = 1.0,
        curb_speed: float = 0.1,
        curb_mode: str = "towards",
        curb_margin: float = 0.0,
        curb_window: float = float("inf"),
        tolerance: float = 1e-3,
    ) -> None:
        from baselines.lexls import backends

        if solver not in backends():
            raise ConfigError(f"solver = {solver!r} is not a lexls backend; available: {list(backends())}")
        if retry_solver is not None and retry_solver not in backends():
            raise ConfigError(f"retry_solver = {retry_solver!r} is not a lexls backend; available: "
                              f"{list(backends())} or None")
        self._hierarchy_spec = hierarchy
        self.solver = solver
        self.solver_options = dict(solver_options or {})
        self.retry_solver = retry_solver
        if retry_options is None:
            retry_options = RETRY_OPTIONS if retry_solver == "cascade" else {}
        if not isinstance(retry_options, dict):
            raise ConfigError(f"retry_options = {retry_options!r} must be a dict of options of "
                              f"the retry solver {retry_solver!r}, or None")
        self.retry_options = dict(retry_options)
        self.velocity_weight = check_positive("velocity_weight", velocity_weight)
        self.cop_weight = check_positive("cop_weight", cop_weight)
        self.tolerance = check_positive("tolerance", tolerance)
        self.collision_margin = check_positive("collision_margin", collision_margin)
        self.rest_speed = check_positive("rest_speed", rest_speed)
        self.reaction_time = check_nonnegative("reaction_time", reaction_time)
        self.braking = check_positive("braking", braking)
        self.curb_speed = check_nonnegative("curb_speed", curb_speed)
        self.curb_mode = check_choice("curb_mode", curb_mode, CURB_MODES)
        self.curb_margin = check_nonnegative("curb_margin", curb_margin)
        # [s] inf (every instant of the horizon) or a positive finite window
        self.curb_window = (float("inf") if curb_window == float("inf")
                            else check_positive("curb_window", curb_window))
        self.name = hierarchy.name if isinstance(hierarchy, Hierarchy) else hierarchy(1).name
        self._model: MPCModel | None = None
        self._plan: Plan | None = None
        self._age = 0
        self.configure(RobotConfig(), preset("fine"))

    # ---------------------------------------------------------------- protocol
    def configure(self, robot: RobotConfig, discretisation: Discretisation) -> None:
        """Set the robot and sampling (rebuilds the prediction model)."""
        self._model = MPCModel(
            robot,
            discretisation,
            velocity_weight=self.velocity_weight,
            cop_weight=self.cop_weight,
            collision_margin=self.collision_margin,
            rest_speed=self.rest_speed,
            reaction_time=self.reaction_time,
            braking=self.braking,
            curb_speed=self.curb_speed,
            curb_mode=self.curb_mode,
            curb_margin=self.curb_margin,
            curb_window=self.curb_window,
        )
        spec = self._hierarchy_spec
        self.hierarchy = spec if isinstance(spec, Hierarchy) else spec(discretisation.horizon)
        self._levels = self.hierarchy.expand(discretisation.horizon)
        # only the blocks the hierarchy names are built at each step
        self._block_names = tuple(dict.fromkeys(name for level in self._levels for name in level))
        self.level_names = self.hierarchy.level_names(discretisation.horizon)
        # predicted_com's index arrays per (age, plan horizon): (instants, beyond the plan, decay)
        self._predicted_index: dict[tuple[int, int], tuple[np.ndarray, np.ndarray | None, np.ndarray | None]] = {}
        # remaining_trajectory's standing decays per (first power, count) and time offsets per K
        self._stand_decay: dict[tuple[int, int], np.ndarray] = {}
        self._stand_times: dict[int, np.ndarray] = {}
        self.reset()

    def reset(self) -> None:
        """Forget the followed plan (and the last answer, the activeset backend's warm start)."""
        self._plan = None
        self._age = 0
        self._x_prev: np.ndarray | None = None
        # the last answer's instant (support, layout), to carry it to the next one (MPCModel.shift)
        self._prev_at: tuple[Support, Any] | None = None
        # whether the last answer was the merged QP's (every level but the last met)
        self._prev_merged = True
        # the level names of the stacked fast path's problems, per tuple of hierarchy levels
        self._stack_names: dict[tuple[int, ...], tuple[str, ...]] = {}

    @property
    def model(self) -> MPCModel:
        """The prediction model."""
        assert self._model is not None  # set in __init__
        return self._model

    @property
    def plan(self) -> Plan | None:
        """The plan being followed (None before the first step)."""
        return self._plan

    def predicted_com(self, state: RobotState, reference_velocity: np.ndarray) -> np.ndarray:
        """CoM positions (N+1+J, 2) predicted for instants 0..N and the J settling instants after
        ``t_N``: the followed plan, shifted, then settling at its last CoP."""
        model = self.model
        N, J = model.horizon, model.settle_steps
        if self._plan is None:
            t = model.period * np.arange(N + 1 + J)
            return state.com[0][None, :] + t[:, None] * np.asarray(reference_velocity)[None, :]
        plan = self._plan
        key = (self._age, plan.horizon)
        index = self._predicted_index.get(key)
        if index is None:  # (depends on the age and the plan's length only: once per pair)
            idx = self._age + np.arange(N + 1 + J)
            beyond = decay = None
            if self._age + N + J > plan.horizon:  # instants beyond the plan's end
                beyond = idx > plan.horizon
                decay = np.exp(-model.omega * model.period * (idx[beyond] - plan.horizon))[:, None]
            if len(self._predicted_index) >= 256:
                self._predicted_index.clear()
            index = self._predicted_index[key] = (np.minimum(idx, plan.horizon), beyond, decay)
        at, beyond, decay = index
        out = plan.com[at, 0, :]  # (a new array: fancy indexing)
        if beyond is not None:
            last = plan.com[plan.horizon]
            p_end = last[0] - last[2] / model.omega**2
            out[beyond] = p_end + (last[0] - p_end) * decay
        return out

    def build(
        self, state: RobotState, zones: DangerZones, reference_velocity: np.ndarray
    ) -> tuple[LexProblem, list[int], Support, Any]:
        """The lexicographic problem at this instant, the hierarchy level of each problem level."""
        predicted = self.predicted_com(state, reference_velocity)
        # the built-in blocks of MPC_PS and MPC_TTD: the whole stack in one compiled pass, the
        # same arrays bit for bit (MPCModel.stacked_problem; None where it does not apply)
        stacked = self.model.stacked_problem(state, zones, reference_velocity, predicted, self._levels)
        if stacked is not None:
            arrays, index, support, layout = stacked
            key = tuple(index)  # (a few per hierarchy: which levels have rows)
            names = self._stack_names.get(key)
            if names is None:
                names = self._stack_names[key] = tuple([self.level_names[i] for i in index])
            return LexProblem.trusted_stack(arrays, names), index, support, layout
        blocks, support, layout = self.model.blocks(
            state, zones, reference_velocity, predicted, names=self._block_names,
        )
        # every level's blocks, in order; stacked once and checked once (not level by level: 18
        # levels of a few rows each made the per-level copies and checks 0.6 ms a step); the
        # levels are row slices of the stacked arrays, the same values bit for bit
        index: list[int] = []  # the hierarchy level of each problem level (the levels with rows)
        ends: list[int] = []  # each problem level's last row + 1 in the stack
        As: list[np.ndarray] = []
        lowers: list[np.ndarray] = []
        uppers: list[np.ndarray] = []
        weighted: list[tuple[int, int, str, Block]] = []  # (first row, rows, name, block)
        total = 0
        for i, names in enumerate(self._levels):
            first = total
            for name in names:
                blk = blocks.get(name)
                if blk is not None:
                    A = blk.A
                    m = A.shape[0]
                    if m > 0:
                        As.append(A)
                        lowers.append(blk.lower)
                        uppers.append(blk.upper)
                        if blk.weights is not None:
                            weighted.append((total, m, name, blk))
                        total += m
            if total > first:
                index.append(i)
                ends.append(total)
        if not As:
            return LexProblem.trusted(()), [], support, layout
        A_all = np.concatenate(As, axis=0).astype(np.float64, copy=False)
        lower_all = np.concatenate(lowers).astype(np.float64, copy=False)
        upper_all = np.concatenate(uppers).astype(np.float64, copy=False)
        # weight 1 where a block has none: one array of ones, the weighted blocks copied in
        weights_all = np.ones(A_all.shape[0])
        for start, m, name, b in weighted:
            if np.shape(b.weights) != (m,):
                raise ConfigError(f"block {name!r} has {m} rows but weights of shape "
                                  f"{np.shape(b.weights)}; expected ({m},)")
            weights_all[start:start + m] = b.weights
        # finite A; lower <= upper (False at any NaN); no upper bound -inf, no lower bound +inf
        trusted = bool(
            np.isfinite(A_all).all() and (lower_all <= upper_all).all()
            and lower_all.max() < np.inf and upper_all.min() > -np.inf
        )
        if trusted:
            # the blocks are the model's own arrays: no validating constructor; the levels (row
            # slices of the read-only stack, the same Level bit for bit) are made only if asked
            # for, and the solvers read the stack
            bp = np.array(ends, dtype=np.int64)
            names = tuple([self.level_names[i] for i in index])
            problem = LexProblem.trusted_stack((A_all, lower_all, upper_all, weights_all, bp), names)
        else:  # a non-finite state: the validating constructor names the bad row
            levels: list[Level] = []
            start = 0
            for i, end in zip(index, ends, strict=True):
                rows = slice(start, end)
                start = end
                levels.append(Level(A_all[rows], lower_all[rows], upper_all[rows], weights_all[rows],
                                    self.level_names[i], len(levels)))
            problem = LexProblem.trusted(tuple(levels))
        return problem, index, support, layout

    def _activeset_start(self, support: Support, layout: Any, n: int) -> tuple[np.ndarray | None, dict[str, Any]]:
        """The activeset backend's starting point and options at this instant.

        It starts from the last answer carried forward to this instant (``MPCModel.shift``: the
        CoP plan one interval on, the footsteps by their index), so that its iterations are the
        rows whose status changed; the last answer as it was where it cannot be carried (the
        same number of variables), else from zero. Unless the solver options say otherwise, it
        tries the merged QP first only where the last answer was the merged QP's: a step whose
        collision levels could not all be met is mostly followed by another (87 % of `fine`
        MPC_TTD steps with the paper's errors), and the failed QP cost ~0.45 ms each time."""
        warm = None
        if self._x_prev is not None and self._prev_at is not None:
            warm = self.model.shift(self._x_prev, self._prev_at[0], self._prev_at[1], support, layout)
            if warm is None and self._x_prev.shape == (n,):
                warm = self._x_prev
        options = self.solver_options
        if not self._prev_merged and "merged_first" not in options:
            options = {**options, "merged_first": False}
        return warm, options

    def step(
        self, state: RobotState, zones: DangerZones, reference_velocity: np.ndarray
    ) -> ControlStep:
        """Plan from ``state``; return what to apply over the next interval."""
        vref = np.asarray(reference_velocity, dtype=np.float64)
        if vref.shape != (2,) or not finite_pair(vref):
            raise ConfigError(f"reference_velocity must be a finite (2,) array, got {reference_velocity!r}")
        started = time.perf_counter()
        problem, index, support, layout = self.build(state, zones, vref)
        violations = np.zeros(len(self._levels))
        status = "optimal"
        accepted = False
        solution = None
        retried = False
        try:
            # the activeset backend starts from the last answer carried on (_activeset_start);
            # the other backends are called as they always were
            warm, options = None, self.solver_options
            if self.solver == "activeset":
                warm, options = self._activeset_start(support, layout, problem.n)
                if index and index[0] == 0 and "stop_above" not in options:
                    # an answer whose first level violates a row by more than the tolerance is
                    # not followed (the fallback below), so the lower levels would be solved for
                    # nothing: the solver stops after the first level there (status "stopped")
                    options = {**options, "stop_above": self.tolerance + _STOP_MARGIN}
            solution = solve(problem, backend=self.solver, x0=warm, **options)
            status = solution.status
        except LexError as error:
            status = f"failed: {error}"
            if self.retry_solver is not None and self.retry_solver != self.solver:
                retried = True
                try:
                    solution = solve(problem, backend=self.retry_solver, **self.retry_options)
                    status = solution.status
                except LexError as retry_error:
                    status = f"failed: {error}; {self.retry_solver}: {retry_error}"
            if solution is None:
                violations[:] = np.nan
        if solution is not None:
            self._x_prev = solution.x
            self._prev_at = (support, layout)
            # (an answer that met every level but the last, to rounding, would have been the
            # merged QP's: try that first again)
            norms = solution.violation_norms
            self._prev_merged = bool(solution.extras.get("merged", True)) or bool(
                (norms[:-1] <= _MERGED_AGAIN).all())
            violations[index] = solution.violation_norms
            if status == "stopped":  # the levels below the first were not solved
                violations[index[1:]] = np.nan
            first = solution.violations[0] if index and index[0] == 0 else np.zeros(0)
            worst = float(np.abs(first).max()) if first.size else 0.0
            accepted = status == "optimal" and worst <= self.tolerance
        if accepted:
            assert solution is not None
            self._plan = self.model.decode(solution.x, state, support, layout)
            self._age = 0
            fallback = False
        else:
            fallback = True
            if self._plan is None:
                self._plan = self._standing_plan(state)
                self._age = 0
        plan = self._plan
        cop_velocity, landing, advance = plan.interval(self._age)
        if advance:
            # capture-point feedback onto the followed plan (zero on a fresh plan, whose instant 0
            # is the measured state): open-loop following would amplify any deviation by
            # exp(w T) per interval (~32 in the `paper` preset)
            cop_velocity = cop_velocity + self._servo(state, self._offset(plan.com[self._age]))
        else:
            cop_velocity = self._servo(state, np.zeros(2))
        ttd = self._ttd(state, zones)
        self._age += 1
        return ControlStep(
            cop_velocity=cop_velocity,
            landing=landing,
            advance=advance,
            plan=plan,
            fallback=fallback,
            ttd=ttd,
            violations=violations,
            status=status,
            solve_time=time.perf_counter() - started,
            extras={"iterations": getattr(solution, "iterations", 0), "retried": retried,
                    "rescued": bool(solution is not None and solution.extras.get("rescued", False))},
        )

    # ---------------------------------------------------------------- helpers
    def _standing_plan(self, state: RobotState) -> Plan:
        model = self.model
        gait = Gait(model.discretisation)
        support = Support(g0=state.phase, foot=np.array([int(gait.foot_index(state.phase))]))
        cop = state.com[0] - state.com[2] / model.omega**2
        return Plan(
            t0=state.time,
            period=model.period,
            support=support,
            com=state.com[None].copy(),
            cop=cop[None].copy(),
            footsteps=np.zeros((0, 2)),
            omega=model.omega,
        )

    def _offset(self, com: np.ndarray) -> np.ndarray:
        """Capture-point offset ``d = xi - p = c_dot / w + c_ddot / w^2`` (2,) of a CoM state."""
        w = self.model.omega
        return com[1] / w + com[2] / w**2

    def _servo(self, state: RobotState, target: np.ndarray) -> np.ndarray:
        """CoP velocity (added to the planned one) that makes the capture-point offset ``d`` of
        ``state`` reach that of the plan at the next instant, dead-beat: with ``p_dot = v`` over an
        interval, ``d(T) = g d(0) - (g - 1) v / w`` (``g = exp(w T)``), so a deviation ``d(0) -
        target`` is cancelled by ``v = w g (d(0) - target) / (g - 1)``. With ``target = 0`` (beyond
        the plan's end) it keeps the capture point on the CoP: the robot stands."""
        w, T = self.model.omega, self.model.period
        g = np.exp(w * T)
        return w * g * (self._offset(state.com) - target) / (g - 1.0)

    def remaining_trajectory(self, state: RobotState) -> LIPMTrajectory:
        """The followed plan from now, extended by standing still to a full horizon."""
        model = self.model
        N, T, w = model.horizon, model.period, model.omega
        plan = self._plan
        assert plan is not None
        k0 = min(self._age, plan.horizon)
        H = plan.horizon
        K = max(H - k0, N)  # the intervals: the plan's rest, then standing still to N
        states = np.empty((K, 3, 2))
        velocities = np.zeros((K, 2))
        # the plan's rest: the state now, then the plan's instants k0+1..H-1
        start = H - k0
        if start > 0:
            states[0] = state.com
            states[1:start] = plan.com[k0 + 1:H]
            velocities[:start] = plan.cop_velocities[k0:H]
        last = plan.com[H] if H > k0 else state.com
        p = last[0] - last[2] / w**2
        e = last[0] - last[1] / w - p  # eta - p; the capture point is taken on the CoP
        beta = np.exp(-w * T)
        # standing still at p: c = p + e_m / 2, c_dot = -w e_m / 2, c_ddot = w^2 e_m / 2 with
        # e_m = e beta^m (the first interval of a plan without rest is the state now)
        if start == 0:
            states[0] = state.com
        m0 = 0 if start > 0 else 1
        if K - start > m0:
            key = (m0, K - start)
            decay = self._stand_decay.get(key)
            if decay is None:  # (beta^m, m = m0..: depends on the two counts only)
                decay = self._stand_decay[key] = np.array([beta**m for m in range(m0, K - start)])
                decay.setflags(write=False)
            ek = e[None, :] * decay[:, None]
            tail = states[start + m0:]
            tail[:, 0] = p + ek / 2.0
            tail[:, 1] = -w * ek / 2.0
            tail[:, 2] = w**2 * ek / 2.0
        offsets = self._stand_times.get(K)
        if offsets is None:
            offsets = self._stand_times[K] = T * np.arange(K + 1)
            offsets.setflags(write=False)
        times = state.time + offsets
        return LIPMTrajectory(times=times, states=states, cop_velocities=velocities, omega=w)

    def _ttd(self, state: RobotState, zones: DangerZones) -> float:
        if len(zones) == 0:
            return float("inf")
        return float(time_to_danger(self.remaining_trajectory(state), zones, self.model.robot.radius))
