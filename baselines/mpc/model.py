"""The MPC's prediction model and its constraint/objective blocks (paper §II, §V; SPEC §1, §3).

Decision variables, in this order: the CoP at the sampling instants ``p_1 .. p_N`` (x then y; the
CoP ``p_0`` is the robot's current one) and the future footsteps ``s_1 .. s_M`` (x then y). The CoP
is linear between instants, so the CoP velocity of interval ``k`` is ``(p_{k+1} - p_k) / T``.

Well-conditioned for every sampling. The LIPM is split into its unstable and stable modes, the
offsets ``d = xi - p`` (capture point) and ``e = eta - p`` (``eta = c - c_dot / w``), which obey
``d_dot = w d - p_dot`` and ``e_dot = -w e - p_dot``. ``e`` is integrated forward from the current
state (it decays: ``beta = exp(-w T) < 1`` per interval); ``d`` is integrated *backward* from the
stop condition ``d_N = 0`` (capture point on the CoP at ``t_N``, i.e. ``xi_dot = 0``: constraint
(S)), which also decays. The stop constraint itself becomes the consistency equality
``d_0 = sum_j beta^j (1 - beta) / w * p_dot_j`` with the current ``d_0``; no power of the unstable
``exp(w T)`` ever appears, so the ``paper`` preset (``exp(w N T) ~ 1e24``) is as well posed as
``fine``. Then ``c = p + (d + e) / 2``, ``c_dot = w (d - e) / 2`` and ``c_ddot = w^2 (c - p)``. The
predicted CoM is exact whenever (S) holds, which level 1 of both hierarchies imposes.

The linearised collision rows keep ``collision_margin`` (1 cm) beyond the separation distance of
eq. (9): a plan accepted within the solver's and the controller's tolerances (up to 1 mm), or a
fast crossing between two instants (a chord of the separation circle: 3 mm for 0.15 m of relative
motion per interval), would otherwise graze the true person.

Block ``"stop"`` is the paper's (S), ``xi_dot_N = 0`` (0-step capturable: the capture point rests
on the CoP, the CoM still converging to it). Block ``"rest"`` is ``c_dot_N = 0``: with (S) the
robot is then at rest at ``t_N`` (``c = xi = p``), what passive safety's "at rest when a collision
is inevitable" (paper eq. 18) asks of a LIPM; the hierarchy ``passive_safety_rest`` minimises it just below its first level.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any, NamedTuple, TypeVar

import numpy as np

from ttd_gym.config import Discretisation, RobotConfig
from ttd_gym.errors import ConfigError
from ttd_gym.robot.gait import DOUBLE_SUPPORT, Gait, Support
from ttd_gym.robot.plan import Plan
from ttd_gym.robot.plant import RobotState
from ttd_gym.zones import DangerZones

__all__ = ["Block", "CollisionRows", "MPCModel", "Layout", "StepTerms", "block", "block_names",
           "per_instant_blocks"]

_F = TypeVar("_F", bound=Callable[..., Any])

#: Block name -> the function that builds it, ``builder(model, terms)`` (filled by :func:`block`).
_BLOCK_METHODS: dict[str, Callable[..., Any]] = {}
#: The blocks built per horizon instant: ``name`` stands for ``name@1 .. name@N``.
_PER_INSTANT: set[str] = set()


def block(name: str, *, per_instant: bool = False) -> Callable[[_F], _F]:
    """Register the decorated function as the builder of block ``name`` of :class:`MPCModel`.

    The builder is a method of the model: ``builder(model, terms)``, ``terms`` the instant's
    :class:`StepTerms`; the built-in blocks are methods of :class:`MPCModel` decorated with this,
    a new block can be a module-level function decorated the same way (docs/mpc.md). It returns a
    :class:`Block`, or None (no rows at this instant). With ``per_instant`` it returns a dict of
    the blocks ``name@k`` (``k = 1..N``, those with rows), and a hierarchy may name each ``name@k``
    alone or ``name`` for all of them (:mod:`baselines.mpc.hierarchy`). Registering another
    builder under a taken name raises ConfigError (the same function again is accepted).
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ConfigError(f"a block name must be an identifier, got {name!r}")

    def register(builder: _F) -> _F:
        if not callable(builder):
            raise ConfigError(f"block {name!r}: the builder must be a function (model, terms), got {builder!r}")
        old = _BLOCK_METHODS.get(name)
        if old is not None and (old.__module__, old.__qualname__) != (builder.__module__, builder.__qualname__):
            raise ConfigError(f"block {name!r} is already built by {old.__module__}.{old.__qualname__}")
        if old is not None and (name in _PER_INSTANT) != per_instant:
            raise ConfigError(f"block {name!r} is already registered with per_instant={not per_instant}")
        _BLOCK_METHODS[name] = builder
        if per_instant:
            _PER_INSTANT.add(name)
        return builder

    return register


def block_names() -> tuple[str, ...]:
    """Names of the registered blocks, in registration order."""
    return tuple(_BLOCK_METHODS)


def per_instant_blocks() -> frozenset[str]:
    """The registered blocks built once per horizon instant (``name@k``)."""
    return frozenset(_PER_INSTANT)


def _build_kernel() -> Any:
    """The compiled build functions (:mod:`baselines.mpc._build_kernel`), imported on first use:
    importing this module does not import numba."""
    global _KERNEL
    if _KERNEL is None:
        from . import _build_kernel as kernel

        _KERNEL = kernel
    return _KERNEL


_KERNEL: Any = None

#: Unit directions of the regular octagon bounding a relative velocity (curb mode "relative"):
#: ``d_m^T v <= r`` for all m keeps ``||v|| <= r / cos(pi / 8)``.
_OCTAGON = np.stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)], axis=1)


@dataclass(frozen=True)
class Block:
    """Rows ``lower <= A x <= upper`` of one named group, with per-row weights."""

    A: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    weights: np.ndarray | None = None

    @property
    def rows(self) -> int:
        """Number of rows."""
        return int(self.A.shape[0])


_new = object.__new__


def _block(A: np.ndarray, lower: np.ndarray, upper: np.ndarray, weights: np.ndarray | None = None) -> Block:
    """``Block(A, lower, upper, weights)`` without the frozen dataclass's ``__init__`` (its
    per-field ``object.__setattr__``): the same object, a third of the time (the MPC makes ~20
    blocks a step). For the built-in blocks, whose arrays are the model's own."""
    b = _new(Block)
    d = b.__dict__
    d["A"] = A
    d["lower"] = lower
    d["upper"] = upper
    d["weights"] = weights
    return b


class _StackPlan(NamedTuple):
    """Where each block of a hierarchy sits in :meth:`MPCModel.stacked_problem`'s stack for one
    gait pattern and number of perceived people, and what depends on nothing else (read-only)."""

    levels: tuple[tuple[str, ...], ...]  # the hierarchy's levels (block names) it was made for
    layout: Layout
    template_A: np.ndarray  # the stack's rows, those of the pattern or the layout in place
    template_w: np.ndarray  # the stack's weights
    starts: np.ndarray  # first rows of "walking", "stop", "objectives" (-1: absent)
    coll_start: np.ndarray  # (N+J,) the first row of each collision instant (-1: absent)
    bp: np.ndarray  # the problem levels' break points
    index: tuple[int, ...]  # the hierarchy level of each problem level
    mx: np.ndarray  # the CoM's maps at the collision instants (_collision_maps)
    my: np.ndarray
    step_lo: np.ndarray  # the step region's bounds before the known foot's offset
    step_up: np.ndarray
    current: np.ndarray  # (N,) the instants on the known foot


@dataclass
class CollisionRows:
    """The linearised (C) rows of every horizon instant ``1..N`` then settling instant:
    ``A[i] x >= lower[i]`` (``A`` (N+J, P, n), ``lower`` (N+J, P): one row per perceived person);
    ``normal`` (N+J, P, 2) the unit normals from each zone's centre to the predicted CoM
    ``predicted`` (N+1+J, 2)."""

    A: np.ndarray
    lower: np.ndarray
    normal: np.ndarray
    predicted: np.ndarray


@dataclass
class StepTerms:
    """What the blocks of one sampling instant are built from (see :meth:`MPCModel.terms`)."""

    state: RobotState
    zones: DangerZones
    reference_velocity: np.ndarray  # [m/s] (2,)
    predicted_com: np.ndarray  # [m] (N+1(+J), 2) the followed plan, shifted
    support: Support
    layout: Layout
    maps: list[dict[str, tuple[np.ndarray, np.ndarray]]]  # per axis: MPCModel.com_maps
    feet: list[tuple[np.ndarray, np.ndarray]]  # per axis: the support centres' (selection, constant)
    #: the cache entry of this instant's gait pattern (MPCModel.pattern_key): rows that depend on
    #: nothing else, shared across steps, read-only
    pattern: dict[str, Any] = field(default_factory=dict)
    collision: CollisionRows | None = field(default=None)  # filled by MPCModel.collision_rows
    #: both axes' constants at once, (2, .) arrays whose rows are the per-axis arrays above
    #: ("c", "v", "p": the maps' constants; "feet": the support centres' constants); None where
    #: the terms were made without them (the blocks then use the per-axis arrays)
    stacked: dict[str, np.ndarray] | None = field(default=None)


@dataclass(frozen=True)
class Layout:
    """Where each decision variable sits in ``x``."""

    horizon: int  # N
    footsteps: int  # M

    @property
    def n(self) -> int:
        """Number of variables, 2 N + 2 M."""
        return 2 * self.horizon + 2 * self.footsteps

    def cop(self, axis: int) -> slice:
        """Slice of ``p_1 .. p_N`` on ``axis``."""
        return slice(axis * self.horizon, (axis + 1) * self.horizon)

    def step(self, axis: int) -> slice:
        """Slice of ``s_1 .. s_M`` on ``axis``."""
        base = 2 * self.horizon + axis * self.footsteps
        return slice(base, base + self.footsteps)


class MPCModel:
    """Builds the MPC's blocks from the robot's state and decodes a solution into a :class:`Plan`.

    The affine maps from the CoP sequence to the CoM depend only on ``w``, ``T`` and ``N`` and are
    computed once; each step only fills in the current state, supports and zones.
    """

    def __init__(
        self,
        robot: RobotConfig,
        discretisation: Discretisation,
        *,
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
    ) -> None:
        self.robot = robot
        self.curb_margin = curb_margin  # [m] a row counts as unmet for the curb below this clearance
        self.curb_window = curb_window  # [s] only the instants at most this far ahead are curbed
        self.curb_speed = curb_speed  # [m/s] the bound of block "curb"
        self.curb_mode = curb_mode  # what block "curb" bounds: one of controller.CURB_MODES (see block_curb)
        self.collision_margin = collision_margin
        self.rest_speed = rest_speed
        self.reaction_time = reaction_time  # [s] tau_h of passive friendly safety (block "friendly")
        self.braking = braking  # [m/s^2] b_h of passive friendly safety
        self.discretisation = discretisation
        self.gait = Gait(discretisation)
        self.velocity_weight = velocity_weight
        self.cop_weight = cop_weight
        w, T, N = robot.omega, discretisation.period, discretisation.horizon
        self.omega, self.period, self.horizon = w, T, N
        beta = np.exp(-w * T)
        gain = (1.0 - beta) / w
        # p_dot = Dif @ P / T with P = [p_0, ..., p_N]
        dif = (np.eye(N + 1, k=1) - np.eye(N + 1))[:N] / T  # (N, N+1)
        k = np.arange(N + 1)[:, None]
        j = np.arange(N)[None, :]
        gd = np.where(j >= k, gain * beta ** np.maximum(j - k, 0), 0.0)  # (N+1, N): d = gd @ p_dot
        ge = np.where(j < k, -gain * beta ** np.maximum(k - 1 - j, 0), 0.0)  # e = beta^k e0 + ge @ p_dot
        d_map = gd @ dif  # (N+1, N+1) over P
        e_map = ge @ dif
        self.e_decay = beta ** np.arange(N + 1)  # coefficient of e_0
        eye = np.eye(N + 1)
        # c = Mc P + 0.5 e_decay e0 ; c_dot = Mv P - 0.5 w e_decay e0
        self.Mc = eye + 0.5 * (d_map + e_map)
        self.Mv = 0.5 * w * (d_map - e_map)
        self.stop_row = d_map[0]  # d_0 = stop_row @ P  when (S) holds
        self._eye = eye  # the map of p onto P
        # com_maps' matrices per (layout.n, axis)
        self._map_matrices: dict[tuple[int, int], dict[str, np.ndarray]] = {}
        self._layouts: dict[int, Layout] = {}  # layout() per footstep count
        self._const_coefs: tuple[np.ndarray, ...] | None = None  # _com_maps_both's coefficients
        self._stack_consts: tuple[np.ndarray, np.ndarray] | None = None  # _stack_constants()
        self._halves: tuple[np.ndarray, np.ndarray] | None = None  # _half_sizes()
        self._stop_rows: dict[int, np.ndarray] = {}  # block "stop"'s rows per layout.n
        self._pattern_of: dict[int, tuple[Support, dict[str, Any]]] = {}  # _pattern per Support
        self._wanted: dict[tuple[str, ...], tuple[str, ...]] = {}  # blocks(): builders per names
        # collision_rows' CoM maps (x, y) at instants 1..N and the settling tail, per layout.n
        self._tail_maps: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        # the rows that depend only on the gait pattern of the horizon (which instants stand on
        # which footstep, relative to the current one), never on the state: built once per
        # pattern (a bounded set: the initial double support, then a period of two steps) and
        # shared, read-only; see pattern_key
        self._pattern_rows: dict[tuple, dict[str, Any]] = {}
        # the last instant's com_maps (state, layout.n, per axis), for decode()
        self._last_maps: tuple[RobotState, int, list[dict[str, tuple[np.ndarray, np.ndarray]]]] | None = None
        # The settling tail after t_N: with (S) and the CoP held at p_N the CoM obeys
        # c(t_N + tau) = p_N + (c_N - p_N) exp(-w tau). Its speed w |c_N - p_N| exp(-w tau) is at most
        # max_speed exp(-w tau) with max_speed = w * (CoM box half-diagonal + CoP box half-diagonal)
        # bounding |c_N - p_N|; the tail lasts until that bound is below ``rest_speed``.
        half = np.hypot(*robot.com_half_size) + np.hypot(*robot.cop_half_size)
        max_speed = w * half
        settle = max(np.log(max_speed / rest_speed) / w, 0.0) if rest_speed > 0 else 0.0
        self.settle_steps = int(np.ceil(settle / T - 1e-9))
        self.settle_decay = np.exp(-w * T * np.arange(1, self.settle_steps + 1))  # (J,)
        # the collision instants ahead of now: t + T k (k = 1..N), then t_N + T j (j = 1..J)
        self._ahead = T * np.arange(1, N + 1)
        self._collision_names = tuple(f"collision@{k}" for k in range(1, N + 1))
        self._tail_ahead = T * np.arange(1, self.settle_steps + 1)

    # ------------------------------------------------------------------ helpers
    def support(self, state: RobotState) -> Support:
        """Supports of the horizon's instants from the robot's gait instant."""
        return self.gait.support(state.phase, self.horizon)

    def _known_foot(self, state: RobotState, support: Support) -> np.ndarray:
        j = max(support.first, 0)
        return state.feet[self.gait.side(j)]

    def pattern_key(self, support: Support) -> tuple:
        """What the state-independent rows of an instant depend on: each instant's footstep
        relative to the current one (the standing double support as ``None``), whether instant 0
        is in the standing double support, and the side of the current footstep."""
        base = max(support.first, 0)
        return (support.first < 0, base % 2,
                tuple(None if j == DOUBLE_SUPPORT else j - base for j in support.foot.tolist()))

    def _pattern(self, support: Support) -> dict[str, Any]:
        """The cache entry of this instant's gait pattern (filled lazily by the blocks)."""
        # (per Support object first: the gait hands out the same one for the same instants)
        seen = self._pattern_of.get(id(support))
        if seen is not None and seen[0] is support:
            return seen[1]
        key = self.pattern_key(support)
        entry = self._pattern_rows.get(key)
        if entry is None:
            entry = self._pattern_rows[key] = {}
        if len(self._pattern_of) >= 1024:
            self._pattern_of.clear()
        self._pattern_of[id(support)] = (support, entry)
        return entry

    def _foot_terms(
        self, state: RobotState, support: Support, layout: Layout, axis: int, entry: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray]:
        """For instants 1..N: (selection (N, n) of the support centre's variable part, constant).

        The selection depends only on the gait pattern: built once per pattern (kept in ``entry``,
        the pattern's cache entry), read-only."""
        N = self.horizon
        cached = entry.get(("feet", axis))
        if cached is None:
            cached = self._foot_cache(support, layout, axis, entry)
        sel, standing, current = cached
        const = np.zeros(N)
        if standing.any():  # the middle of both feet (what state.feet[:, axis].mean() computes)
            const[standing] = np.add.reduce(state.feet[:, axis]) / 2
        const[current] = self._known_foot(state, support)[axis]
        return sel, const

    def _feet_both(self, state: RobotState, support: Support, layout: Layout,
                   entry: dict[str, Any]) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
        """``[_foot_terms(..., 0, entry), _foot_terms(..., 1, entry)]`` and both constants as one
        (2, N) array (its rows: the same values bit for bit)."""
        N = self.horizon
        sels = []
        for a in (0, 1):  # (the standing and current-foot masks are the same for both axes)
            sel, standing, current = entry.get(("feet", a)) or self._foot_cache(support, layout, a, entry)
            sels.append(sel)
        any_standing = entry.get("feet standing")
        if any_standing is None:
            any_standing = entry["feet standing"] = bool(standing.any())
        const = np.zeros((2, N))
        if any_standing:
            const[:, standing] = (np.add.reduce(state.feet, axis=0) / 2)[:, None]
        const[:, current] = self._known_foot(state, support)[:, None]
        return [(sels[0], const[0]), (sels[1], const[1])], const

    def _foot_cache(self, support: Support, layout: Layout, axis: int,
                    entry: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`_foot_terms`' pattern part: (selection, standing instants, current-foot
        instants), read-only, kept in ``entry``."""
        N = self.horizon
        base = max(support.first, 0)
        sel = np.zeros((N, layout.n))
        foot = support.foot[1:]
        for k in np.nonzero((foot != DOUBLE_SUPPORT) & (foot != base))[0]:
            sel[k, layout.step(axis).start + (int(foot[k]) - base - 1)] = 1.0
        sel.setflags(write=False)
        standing, current = foot == DOUBLE_SUPPORT, foot == base
        standing.setflags(write=False)
        current.setflags(write=False)
        cached = entry[("feet", axis)] = (sel, standing, current)
        return cached

    def layout(self, support: Support) -> Layout:
        """The variable layout for these supports (one shared, immutable object per footstep
        count)."""
        footsteps = int(support.future.size)
        layout = self._layouts.get(footsteps)
        if layout is None:
            layout = self._layouts[footsteps] = Layout(horizon=self.horizon, footsteps=footsteps)
        return layout

    def com_maps(self, state: RobotState, layout: Layout, axis: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Affine maps (matrix (N+1, n), constant (N+1,)) of c, c_dot and p at instants 0..N.

        The matrices depend only on the layout and the axis: they are built once per
        ``(layout.n, axis)`` and shared, read-only; the constants are the state's."""
        N = self.horizon
        p0 = state.com[0, axis] - state.com[2, axis] / self.omega**2
        eta0 = state.com[0, axis] - state.com[1, axis] / self.omega
        e0 = eta0 - p0
        mats = self._map_mats(layout, axis)
        out = {}
        for name, M, ecoef in (
            ("c", self.Mc, 0.5 * self.e_decay * e0),
            ("v", self.Mv, -0.5 * self.omega * self.e_decay * e0),
            ("p", self._eye, np.zeros(N + 1)),
        ):
            out[name] = (mats[name], M[:, 0] * p0 + ecoef)
        return out

    def _map_mats(self, layout: Layout, axis: int) -> dict[str, np.ndarray]:
        """:meth:`com_maps`' matrices of ``(layout.n, axis)``, built once, read-only."""
        mats = self._map_matrices.get((layout.n, axis))
        if mats is None:
            N = self.horizon
            mats = {}
            for name, M in (("c", self.Mc), ("v", self.Mv), ("p", self._eye)):
                mat = np.zeros((N + 1, layout.n))
                mat[:, layout.cop(axis)] = M[:, 1:]
                mat.setflags(write=False)
                mats[name] = mat
            self._map_matrices[(layout.n, axis)] = mats
        return mats

    def _const_coefficients(self) -> tuple[np.ndarray, ...]:
        """The CoM maps' coefficients of ``p_0`` (c, v, p) and of ``e_0`` (c, v) as (1, N+1)
        rows, and a zero (N+1,) array (computed once)."""
        cache = self._const_coefs
        if cache is None:
            N = self.horizon
            cache = self._const_coefs = (
                self.Mc[:, 0][None, :], self.Mv[:, 0][None, :], self._eye[:, 0][None, :],
                (0.5 * self.e_decay)[None, :], (-0.5 * self.omega * self.e_decay)[None, :],
                np.zeros(N + 1))
        return cache

    def _com_maps_both(self, state: RobotState, layout: Layout) -> tuple[
            list[dict[str, tuple[np.ndarray, np.ndarray]]], dict[str, np.ndarray]]:
        """``[com_maps(state, layout, 0), com_maps(state, layout, 1)]`` with both axes' constants
        computed at once, and those constants, one (2, N+1) array per map (the per-axis
        constants are its rows: the same operations on each entry, the same bits)."""
        com = state.com
        p0 = com[0] - com[2] / self.omega**2  # (2,)
        eta0 = com[0] - com[1] / self.omega
        e0 = (eta0 - p0)[:, None]
        p0c = p0[:, None]
        consts = {}
        mc0, mv0, mp0, ec, ev, zeros = self._const_coefficients()
        consts["c"] = mc0 * p0c + ec * e0
        consts["v"] = mv0 * p0c + ev * e0
        consts["p"] = mp0 * p0c + zeros
        out = []
        for a in (0, 1):
            mats = self._map_mats(layout, a)
            out.append({name: (mats[name], consts[name][a]) for name in ("c", "v", "p")})
        return out, consts

    # ------------------------------------------------------------------ blocks
    def block_names(self) -> tuple[str, ...]:
        """Names of the block methods of this model (``"collision"`` stands for ``collision@k``)."""
        return tuple(_BLOCK_METHODS)

    def terms(
        self,
        state: RobotState,
        zones: DangerZones,
        reference_velocity: np.ndarray,
        predicted_com: np.ndarray,
    ) -> StepTerms:
        """The terms every block of this instant is built from (supports, layout, affine maps)."""
        support = self.support(state)
        layout = self.layout(support)
        entry = self._pattern(support)
        maps, consts = self._com_maps_both(state, layout)
        # decode() of this instant's answer reuses them (the state is immutable)
        self._last_maps = (state, layout.n, maps)
        feet, feet_const = self._feet_both(state, support, layout, entry)
        stacked = {**consts, "feet": feet_const}
        return StepTerms(
            state=state,
            zones=zones,
            reference_velocity=np.asarray(reference_velocity, dtype=np.float64),
            predicted_com=np.asarray(predicted_com),
            support=support,
            layout=layout,
            maps=maps,
            feet=feet,
            pattern=entry,
            stacked=stacked,
        )

    def blocks(
        self,
        state: RobotState,
        zones: DangerZones,
        reference_velocity: np.ndarray,
        predicted_com: np.ndarray,
        *,
        names: Iterable[str] | None = None,
    ) -> tuple[dict[str, Block], Support, Layout]:
        """The blocks ``names`` of the MPC at this instant (all of :meth:`block_names` if None).

        Each name is built by its block method (registered with :func:`block`; the built-in ones
        are the methods ``block_<name>``):
        ``"walking"`` (W: CoP in support, CoM in its box, step region), ``"stop"`` (S),
        ``"rest"`` (``c_dot_N = 0``), ``"collision"`` (blocks ``"collision@k"`` for ``k = 1..N``:
        C at instant k, one row per perceived person), ``"settle"`` (C at the instants
        ``t_N + j T``, ``j = 1..J``, of the settling tail: the CoM still moving towards ``p_N``
        after (S), until its speed is below ``rest_speed``), ``"friendly"`` (C at ``t_N`` and the
        settling tail with each zone grown by its person's reaction and braking distance, passive
        friendly safety), ``"curb"`` (blocks ``"curb@k"``: the CoM's speed towards a person
        bounded at the instants where the followed plan violates that person's collision row) and
        ``"objectives"`` (O_s and O_r, weighted). ``predicted_com`` (N+1+J, 2), or (N+1, 2) with
        the last row repeated for the tail, gives the normals of the linearised collision
        constraints (the previous plan shifted by one interval). A block without rows (e.g. the
        collision blocks with nobody perceived) is absent from the result.
        """
        terms = self.terms(state, zones, reference_velocity, predicted_com)
        # "collision@3" is built by the builder of "collision"
        if names is None:
            wanted = self.block_names()
        else:
            names = names if isinstance(names, tuple) else tuple(names)
            wanted = self._wanted.get(names)
            if wanted is None:
                wanted = tuple(dict.fromkeys(n.split("@", 1)[0] for n in names))
                if len(self._wanted) < 64:
                    self._wanted[names] = wanted
        blocks: dict[str, Block] = {}
        for name in wanted:
            if name not in _BLOCK_METHODS:
                raise ConfigError(f"MPCModel has no block {name!r} (known: {', '.join(self.block_names())})")
            built = _BLOCK_METHODS[name](self, terms)
            if isinstance(built, Block):
                blocks[name] = built
            elif built is not None:
                blocks.update(built)
        return blocks, terms.support, terms.layout

    def stacked_problem(
        self,
        state: RobotState,
        zones: DangerZones,
        reference_velocity: np.ndarray,
        predicted_com: np.ndarray,
        levels: tuple[tuple[str, ...], ...],
    ) -> tuple[tuple[np.ndarray, ...], list[int], Support, Layout] | None:
        """The problem of the hierarchy ``levels`` (block names per level) at this instant,
        stacked as the controller stacks :meth:`blocks` (rows in level order, then block order;
        the levels without rows left out), in one compiled pass (``_build_kernel.assemble``): the
        same arrays bit for bit. Returns ``((A, lower, upper, weights, break_points), index,
        support, layout)``, ``index`` the hierarchy level of each problem level; or None where
        this path does not apply, and the caller builds the blocks: a block other than the
        built-in "walking", "stop", "collision@k", "settle" and "objectives", a model whose
        building methods were replaced, the standing double support in the horizon (the walking
        block's hull), a gait pattern not yet seen by :meth:`blocks` (whose cache entry this path
        reads), a ``predicted_com`` without its tail, or a row that is not finite or a bound pair
        that is inconsistent (the validating path then names it)."""
        if not _stock(self):
            return None
        N, J = self.horizon, self.settle_steps
        pred = predicted_com
        vref = reference_velocity
        if (type(pred) is not np.ndarray or pred.shape != (N + 1 + J, 2) or pred.dtype != np.float64
                or type(vref) is not np.ndarray or vref.shape != (2,)):
            return None
        support = self.support(state)
        entry = self._pattern(support)
        P = len(zones)
        key = (id(levels), P)
        plans = entry.get("stacked plans")
        plan = plans.get(key) if plans is not None else None
        if plan is None or plan.levels is not levels:
            plan = self._stack_plan(support, entry, levels, P)
            if plan is None:
                return None
            if plans is None:
                plans = entry["stacked plans"] = {}
            if len(plans) >= 64:
                plans.clear()
            plans[key] = plan
        coefs, halves = self._stack_constants()
        A, lower, upper, consts, ok = _build_kernel().assemble(
            float(state.time), self._ahead, self._tail_ahead, float(zones.time), zones.centres,
            zones.velocities, zones.radii, zones.growth, float(self.robot.radius),
            float(self.collision_margin), pred, state.com, self._known_foot(state, support),
            plan.current, plan.mx, plan.my, self.settle_decay, coefs, float(self.omega),
            float(self.omega**2), float(self.stop_row[0]), halves, plan.step_lo, plan.step_up,
            float(vref[0]), float(vref[1]), plan.template_A, plan.starts, plan.coll_start)
        if not ok:
            return None
        # decode() of this instant's answer reuses the maps (what terms() leaves there)
        layout = plan.layout
        maps = []
        for a in (0, 1):
            mats = self._map_mats(layout, a)
            maps.append({"c": (mats["c"], consts[0, a]), "v": (mats["v"], consts[1, a]),
                         "p": (mats["p"], consts[2, a])})
        self._last_maps = (state, layout.n, maps)
        # (the weights depend only on the plan: its read-only array is every step's)
        return (A, lower, upper, plan.template_w, plan.bp), list(plan.index), support, layout

    def _stack_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`stacked_problem`'s constants: the CoM maps' coefficients of ``p_0`` and ``e_0``
        (the rows of :meth:`_com_maps_both`'s cache) and the CoP and CoM box half sizes."""
        out = self._stack_consts
        if out is None:
            mc0, mv0, mp0, ec, ev, zeros = self._const_coefficients()
            coefs = np.stack([mc0[0], mv0[0], mp0[0], ec[0], ev[0], zeros])
            hc, hm = self._half_sizes()
            halves = np.concatenate([hc[:, 0], hm[:, 0]])
            coefs.setflags(write=False)
            halves.setflags(write=False)
            out = self._stack_consts = (coefs, halves)
        return out

    def _stack_plan(self, support: Support, entry: dict[str, Any], levels: tuple[tuple[str, ...], ...],
                    P: int) -> _StackPlan | None:
        """Where each block of ``levels`` sits in :meth:`stacked_problem`'s stack for this gait
        pattern and ``P`` perceived people, and the rows that depend on nothing else (None where
        that path does not apply)."""
        walking = entry.get("walking")
        objectives = entry.get("objectives")
        feet = entry.get(("feet", 0))
        standing = entry.get("walking standing")
        steps = entry.get("step bounds", False)
        if walking is None or objectives is None or feet is None or standing is None or steps is False:
            return None  # the pattern's cache entry is not filled yet (blocks() fills it)
        if standing[1] or entry.get("feet standing", True):
            return None
        layout = self.layout(support)
        n, N, J = layout.n, self.horizon, self.settle_steps
        stop_A = self._stop_rows.get(n)
        if stop_A is None:
            return None
        starts = np.full(3, -1, np.int64)
        coll_start = np.full(N + J, -1, np.int64)
        index: list[int] = []
        ends: list[int] = []
        total = 0
        for i, names in enumerate(levels):
            first = total
            for name in names:
                base, _, at = name.partition("@")
                if name == "walking":
                    starts[0] = total
                    total += walking.shape[0]
                elif name == "stop":
                    starts[1] = total
                    total += 2
                elif name == "objectives":
                    starts[2] = total
                    total += objectives[0].shape[0]
                elif base == "collision" and at:
                    k = int(at)
                    if not 1 <= k <= N:
                        return None
                    if P:
                        coll_start[k - 1] = total
                        total += P
                elif name == "settle":
                    if P and J:
                        coll_start[N:] = total + P * np.arange(J)
                        total += J * P
                else:
                    return None
            if total > first:
                index.append(i)
                ends.append(total)
        if not ends:
            return None
        template_A = np.zeros((total, n))
        template_w = np.ones(total)
        for start, block_rows in ((starts[0], walking), (starts[1], stop_A), (starts[2], objectives[0])):
            if start >= 0:
                template_A[start:start + block_rows.shape[0]] = block_rows
        if starts[2] >= 0:
            template_w[starts[2]:starts[2] + objectives[1].size] = objectives[1]
        mx, my = self._collision_maps(layout) if P else (_EMPTY_2D, _EMPTY_2D)
        step_lo, step_up = steps if steps is not None else (_EMPTY, _EMPTY)
        current = feet[2]
        bp = np.array(ends, dtype=np.int64)
        for arr in (template_A, template_w, starts, coll_start, bp):
            arr.setflags(write=False)
        return _StackPlan(levels, layout, template_A, template_w, starts, coll_start, bp, tuple(index),
                          mx, my, step_lo, step_up, current)

    @block("walking")
    def block_walking(self, terms: StepTerms) -> Block:
        """(W): CoP in the support region (2), CoM in its box (3), step region (4).

        Without the standing double support in the horizon the rows depend only on the gait
        pattern: built once per pattern (read-only, :meth:`_walking_rows`), only the bounds each
        step."""
        robot = self.robot
        state, support, maps, feet = terms.state, terms.support, terms.maps, terms.feet
        hcop = robot.cop_half_size
        hcom = robot.com_half_size
        cached_ds = terms.pattern.get("walking standing")
        if cached_ds is None:  # (the pattern's: once per pattern)
            ds = support.foot[1:] == DOUBLE_SUPPORT
            ds.setflags(write=False)
            cached_ds = terms.pattern["walking standing"] = (ds, bool(ds.any()))
        ds, standing = cached_ds
        # (2) in the standing double support: the convex hull of both feet's CoP boxes
        hull = _hull_of_boxes(state.feet, hcop) if standing else None
        if hull is not None:
            A = self._walking_rows(terms, ds, hull[0])
        else:
            A = terms.pattern.get("walking")
            if A is None:
                A = self._walking_rows(terms, ds, None)
                A.setflags(write=False)
                terms.pattern["walking"] = A

        stacked = terms.stacked
        if stacked is not None and not standing:
            # both axes at once: (2) and (3) per axis, then (4), in the order of the loop below
            # (the same operations on each entry, the same bits)
            F = stacked["feet"]
            DP = F - stacked["p"][:, 1:]
            DC = F - stacked["c"][:, 1:]
            hc, hm = self._half_sizes()
            lower = np.concatenate((DP - hc, DC - hm), axis=1).ravel()
            upper = np.concatenate((DP + hc, DC + hm), axis=1).ravel()
            steps = self._step_bounds(terms)
            if steps is None:
                return _block(A, lower, upper)
            step_lo, step_up, off = steps
            off[:2] = self._known_foot(state, support)  # the first future footstep's offset
            return _block(A, np.concatenate((lower, step_lo + off)), np.concatenate((upper, step_up + off)))
        walk_l, walk_u = [], []
        for a in (0, 1):
            pc = maps[a]["p"][1]
            cc = maps[a]["c"][1]
            fc = feet[a][1]
            dp = fc - pc[1:]
            dc = fc - cc[1:]
            # (2) CoP in the support foot's box (single-foot instants)
            if standing:
                walk_l.append((dp - hcop[a])[~ds])
                walk_u.append((dp + hcop[a])[~ds])
            else:  # every instant on one foot: no mask
                walk_l.append(dp - hcop[a])
                walk_u.append(dp + hcop[a])
            # (3) CoM in the box around the support centre
            walk_l.append(dc - hcom[a])
            walk_u.append(dc + hcom[a])
        if hull is not None:
            normals, offsets = hull
            for k in np.nonzero(ds)[0] + 1:
                const = np.zeros(len(offsets))
                for a in (0, 1):
                    const += normals[:, a] * maps[a]["p"][1][k]
                walk_l.append(np.full(len(offsets), -np.inf))
                walk_u.append(offsets - const)
        # (4) step region, footstep by footstep
        future = support.future
        if future.size:
            base = max(support.first, 0)
            known = self._known_foot(state, support)
            step_l, step_u = [], []
            for j in future.tolist():
                for a, bounds in ((0, robot.step_x), (1, self._lateral_step(j))):
                    offset = known[a] if j - 1 == base else 0.0
                    step_l.append(bounds[0] + offset)
                    step_u.append(bounds[1] + offset)
            walk_l.append(np.array(step_l, dtype=np.float64))
            walk_u.append(np.array(step_u, dtype=np.float64))
        return _block(A, np.concatenate(walk_l), np.concatenate(walk_u))

    def _step_bounds(self, terms: StepTerms) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(4)'s bounds before the offsets, per future footstep and axis (from the pattern's
        cache entry), and a zero offset array to fill: None without a future footstep. Only the
        first future footstep is relative to a known foot (the others to the one before)."""
        entry = terms.pattern
        cached = entry.get("step bounds", False)
        if cached is False:
            future = terms.support.future
            cached = None
            if future.size:
                lo, up = [], []
                for j in future.tolist():
                    for bounds in (self.robot.step_x, self._lateral_step(j)):
                        lo.append(bounds[0])
                        up.append(bounds[1])
                lo_a = np.array(lo, dtype=np.float64)
                up_a = np.array(up, dtype=np.float64)
                lo_a.setflags(write=False)
                up_a.setflags(write=False)
                cached = (lo_a, up_a)
            entry["step bounds"] = cached
        if cached is None:
            return None
        return cached[0], cached[1], np.zeros(cached[0].size)

    def _half_sizes(self) -> tuple[np.ndarray, np.ndarray]:
        """The CoP and CoM box half sizes as (2, 1) columns (for both axes at once)."""
        out = self._halves
        if out is None:
            out = self._halves = (np.array(self.robot.cop_half_size, dtype=np.float64)[:, None],
                                  np.array(self.robot.com_half_size, dtype=np.float64)[:, None])
        return out

    def _lateral_step(self, j: int) -> tuple[float, float]:
        """The lateral step region of footstep ``j`` relative to the previous one (mirrored for
        the left foot)."""
        y = self.robot.step_y
        return y if self.gait.side(j) == 0 else (-y[1], -y[0])

    def _walking_rows(self, terms: StepTerms, ds: np.ndarray, normals: np.ndarray | None) -> np.ndarray:
        """The rows of block ``"walking"`` in the order of its bounds: per axis (2) at the
        single-foot instants and (3); (2) at the standing double-support instants ``ds`` (the
        hull's ``normals``, None without such instants); (4) per future footstep and axis."""
        support, layout, maps, feet = terms.support, terms.layout, terms.maps, terms.feet
        n = layout.n
        rows_A = []
        for a in (0, 1):
            pm = maps[a]["p"][0]
            cm = maps[a]["c"][0]
            fs = feet[a][0]
            rows_A.append((pm[1:] - fs)[~ds])
            rows_A.append(cm[1:] - fs)
        if normals is not None:
            for k in np.nonzero(ds)[0] + 1:
                rows = np.zeros((len(normals), n))
                for a in (0, 1):
                    rows += normals[:, a : a + 1] * maps[a]["p"][0][k]
                rows_A.append(rows)
        base = max(support.first, 0)
        for m, j in enumerate(support.future.tolist()):
            for a in (0, 1):
                row = np.zeros(n)
                row[layout.step(a).start + m] = 1.0
                if j - 1 != base:
                    row[layout.step(a).start + m - 1] = -1.0
                rows_A.append(row[None])
        return np.vstack(rows_A)

    @block("stop")
    def block_stop(self, terms: StepTerms) -> Block:
        """(S): ``xi_dot_N = 0``, as ``d_0 = stop_row @ P`` on both axes."""
        state, layout = terms.state, terms.layout
        stop_A = self._stop_rows.get(layout.n)
        if stop_A is None:  # the rows depend on the layout only: once per layout, read-only
            stop_A = np.zeros((2, layout.n))
            for a in (0, 1):
                stop_A[a, layout.cop(a)] = self.stop_row[1:]
            stop_A.setflags(write=False)
            self._stop_rows[layout.n] = stop_A
        # both axes at once (the same operations on each entry as axis by axis)
        com = state.com
        p0 = com[0] - com[2] / self.omega**2
        xi0 = com[0] + com[1] / self.omega
        stop_b = (xi0 - p0) - self.stop_row[0] * p0
        return _block(stop_A, stop_b, stop_b.copy())

    @block("rest")
    def block_rest(self, terms: StepTerms) -> Block:
        """``c_dot_N = 0``: with (S) the robot is then at rest at ``t_N`` (``c = xi = p``)."""
        N = self.horizon
        rest_A = np.zeros((2, terms.layout.n))
        rest_b = np.zeros(2)
        for a in (0, 1):
            vm, vc = terms.maps[a]["v"]
            rest_A[a] = vm[N]
            rest_b[a] = -vc[N]
        return Block(rest_A, rest_b, rest_b.copy())

    def collision_rows(self, terms: StepTerms) -> CollisionRows | None:
        """The linearised collision rows (C) of every instant ``1..N`` and of the settling tail
        (None with nobody perceived); computed once per instant and shared by the blocks."""
        if terms.collision is not None:
            return terms.collision
        zones = terms.zones
        P = len(zones)
        if not P:
            return None
        robot, state, maps = self.robot, terms.state, terms.maps
        N = self.horizon
        J = self.settle_steps
        pred = np.asarray(terms.predicted_com, dtype=np.float64)
        if pred.ndim != 2 or pred.shape[1] != 2 or pred.shape[0] < 1:
            raise ConfigError(f"predicted_com must be an array (N+1+J, 2) = ({N + 1 + J}, 2) or (N+1, 2) "
                              f"= ({N + 1}, 2) of CoM positions, got shape {pred.shape}")
        if pred.shape[0] < N + 1 + J:  # no tail given: the last predicted position
            pred = np.vstack([pred, np.repeat(pred[-1:], N + 1 + J - pred.shape[0], axis=0)])
        ccx, ccy = maps[0]["c"][1], maps[1]["c"][1]
        pcx, pcy = maps[0]["p"][1], maps[1]["p"][1]
        # the CoM's affine map (x rows, y rows) at each instant (_collision_maps) and its
        # constants (x, y); in the tail c(t_N + j T) = f c_N + (1 - f) p_N with f = exp(-w j T)
        F = self.settle_decay
        mx, my = self._collision_maps(terms.layout)
        # every instant and person in one compiled pass (_build_kernel.collision_rows): the
        # zones at each instant (DangerZones.at), the unit normal from the centre to the
        # predicted CoM (to the CoM now where they coincide, else -x), the row
        # n^T c >= sigma + n^T z and its CoM map; (N+J, P, 2), (N+J, P, n), (N+J, P)
        normal, A3, L2 = _build_kernel().collision_rows(
            float(state.time), self._ahead, self._tail_ahead, float(zones.time), zones.centres,
            zones.velocities, zones.radii, zones.growth, float(robot.radius),
            float(self.collision_margin), pred, state.com[0], mx, my, ccx, ccy, float(pcx[N]),
            float(pcy[N]), F)
        terms.collision = CollisionRows(A=A3, lower=L2, normal=normal, predicted=pred)
        return terms.collision

    def _collision_maps(self, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
        """The CoM's map (x rows, y rows) at the collision instants ``1..N`` then the settling
        tail, where ``c(t_N + j T) = f c_N + (1 - f) p_N`` with ``f = exp(-w j T)``; they depend
        only on the layout: built once per ``layout.n``, read-only."""
        tail = self._tail_maps.get(layout.n)
        if tail is None:
            N, F = self.horizon, self.settle_decay
            mats_x, mats_y = self._map_mats(layout, 0), self._map_mats(layout, 1)
            cmx, pmx, cmy, pmy = mats_x["c"], mats_x["p"], mats_y["c"], mats_y["p"]
            mx = np.concatenate([cmx[1 : N + 1], F[:, None] * cmx[N] + (1.0 - F)[:, None] * pmx[N]])
            my = np.concatenate([cmy[1 : N + 1], F[:, None] * cmy[N] + (1.0 - F)[:, None] * pmy[N]])
            mx.setflags(write=False)
            my.setflags(write=False)
            tail = self._tail_maps[layout.n] = (mx, my)
        return tail

    @block("collision", per_instant=True)
    def block_collision(self, terms: StepTerms) -> dict[str, Block]:
        """(C) at each instant: blocks ``"collision@k"``, ``k = 1..N``, one row per person."""
        rows = self.collision_rows(terms)
        if rows is None:
            return {}
        upper = np.full(len(terms.zones), np.inf)  # shared by the blocks: read-only
        upper.setflags(write=False)
        A, lower = rows.A, rows.lower
        return {name: _block(A[k], lower[k], upper) for k, name in enumerate(self._collision_names)}

    @block("settle")
    def block_settle(self, terms: StepTerms) -> Block | None:
        """(C) at the settling tail's instants ``t_N + j T``, ``j = 1..J``."""
        rows = self.collision_rows(terms)
        N, J = self.horizon, self.settle_steps
        if rows is None or not J:
            return None
        P = len(terms.zones)
        # (the tail's instants one after the other: what np.vstack / np.concatenate of the
        # instants give, as views)
        return _block(rows.A[N:].reshape(J * P, -1), rows.lower[N:].reshape(J * P), np.full(J * P, np.inf))

    @block("friendly")
    def block_friendly(self, terms: StepTerms) -> Block | None:
        """Passive friendly safety (SPEC 8): (C) at the rest instants (``t_N`` and the settling
        tail) with each zone grown by the distance ``d_b = s tau_h + s^2 / (2 b_h)`` its person,
        at the highest speed ``s = |v_hat| + |z~dot|`` the zone allows, needs to react and stop."""
        rows = self.collision_rows(terms)
        if rows is None:
            return None
        N, J, zones = self.horizon, self.settle_steps, terms.zones
        speed = np.linalg.norm(zones.velocities, axis=1) + zones.growth
        grow = speed * self.reaction_time + speed**2 / (2.0 * self.braking)
        return Block(np.vstack(rows.A[N - 1 :]), np.concatenate(rows.lower[N - 1 :]) + np.tile(grow, J + 1),
                     np.full((J + 1) * len(zones), np.inf))

    @block("curb", per_instant=True)
    def block_curb(self, terms: StepTerms) -> dict[str, Block]:
        """The curb on fast collisions (MPC_TTD_CURB): at each instant ``k = 1..N``, for each
        person whose collision row (C) the followed plan (shifted: ``predicted_com``) violates
        there (or meets by less than ``curb_margin``), the CoM's velocity component towards that
        person bounded,
        ``-n_k^T c_dot_k <= curb_speed`` (``n_k`` the row's unit normal, from the zone's centre to
        the predicted CoM). Blocks ``"curb@k"`` only for the instants with such a person: where the
        followed plan meets every row there is no curb at all."""
        rows = self.collision_rows(terms)
        if rows is None:
            return {}
        N, maps = self.horizon, terms.maps
        vmx, vcx = maps[0]["v"]
        vmy, vcy = maps[1]["v"]
        out: dict[str, Block] = {}
        for k in range(1, N + 1):
            if k * self.period > self.curb_window + 1e-9:
                break
            normal = rows.normal[k - 1]  # (P, 2)
            # the row on positions is n^T c_k >= lower + n^T (constant part of c_k), i.e.
            # n^T (c_k - z_k) >= sigma_k; the followed plan puts c_k at predicted[k]
            const = normal[:, 0] * maps[0]["c"][1][k] + normal[:, 1] * maps[1]["c"][1][k]
            unmet = normal @ rows.predicted[k] < rows.lower[k - 1] + const + self.curb_margin
            if not np.any(unmet):
                continue
            if self.curb_mode == "relative":
                # d_m^T (c_dot_k - v_p) <= curb_speed for the 8 directions d_m of an octagon and every
                # such person p (v_p the zone's estimated velocity); per direction only the tightest
                # person's bound (the same set, and no duplicated rows)
                vel = terms.zones.velocities[unmet]  # (q, 2)
                D = _OCTAGON
                A = D[:, :1] * vmx[k] + D[:, 1:] * vmy[k]  # d^T c_dot_k, affine part
                upper = self.curb_speed + np.min(vel @ D.T, axis=0) - D @ np.array([vcx[k], vcy[k]])
                out[f"curb@{k}"] = Block(A, np.full(len(D), -np.inf), upper)
                continue
            if self.curb_mode == "lateral":  # |c_dot_y,k| <= curb_speed (across the walking axis x)
                out[f"curb@{k}"] = Block(vmy[k][None, :], np.array([-self.curb_speed - vcy[k]]),
                                         np.array([self.curb_speed - vcy[k]]))
                continue
            if self.curb_mode == "speed":
                A = np.vstack([vmx[k], vmy[k]])
                const = np.array([vcx[k], vcy[k]])
                out[f"curb@{k}"] = Block(A, -self.curb_speed - const, self.curb_speed - const)
                continue
            ni = normal[unmet]
            A = ni[:, :1] * vmx[k] + ni[:, 1:] * vmy[k]  # n^T c_dot_k, affine part
            lower = -self.curb_speed - ni[:, 0] * vcx[k] - ni[:, 1] * vcy[k]
            if self.curb_mode == "closing":  # -n^T (c_dot_k - z_hat_dot) <= curb_speed
                lower = lower + np.einsum("pa,pa->p", ni, terms.zones.velocities[unmet])
            out[f"curb@{k}"] = Block(A, lower, np.full(int(unmet.sum()), np.inf))
        return out

    @block("objectives")
    def block_objectives(self, terms: StepTerms) -> Block:
        """(O_s) velocity tracking and (O_r) CoP centring at every instant 1..N, weighted.

        The rows and weights depend only on the gait pattern: built once per pattern, read-only."""
        N, maps, feet = self.horizon, terms.maps, terms.feet
        entry = terms.pattern
        cached = entry.get("objectives")
        vref = terms.reference_velocity
        stacked = terms.stacked
        if stacked is not None and vref.shape == (2,):
            # both axes at once, in the order of the loops below (the same operations on each
            # entry)
            b = np.concatenate(((vref[:, None] - stacked["v"][:, 1:]).ravel(),
                                (stacked["feet"] - stacked["p"][:, 1:]).ravel()))
        else:
            obj_b = []
            for a in (0, 1):
                vc = maps[a]["v"][1]
                obj_b.append(vref[a] - vc[1:])
            for a in (0, 1):
                pc = maps[a]["p"][1]
                fc = feet[a][1]
                obj_b.append(fc - pc[1:])
            b = np.concatenate(obj_b)
        if cached is None:
            obj_A = [maps[a]["v"][0][1:] for a in (0, 1)]
            obj_A += [maps[a]["p"][0][1:] - feet[a][0] for a in (0, 1)]
            weights = np.concatenate([np.full(2 * N, np.sqrt(self.velocity_weight)),
                                      np.full(2 * N, np.sqrt(self.cop_weight))])
            A = np.vstack(obj_A)
            A.setflags(write=False)
            weights.setflags(write=False)
            cached = entry["objectives"] = (A, weights)
        A, weights = cached
        return _block(A, b, b.copy(), weights)

    # ------------------------------------------------------------------ decoding
    def shift(self, x: np.ndarray, support: Support, layout: Layout, new_support: Support,
              new_layout: Layout) -> np.ndarray | None:
        """The answer ``x`` of an earlier instant (``support``, ``layout``) carried to the instant
        of ``new_support`` and ``new_layout``: a solver's starting point, not a plan.

        Each future footstep keeps its value under its absolute index (a footstep beyond the old
        horizon continues the old plan's last stride; with none planned before, the new ones start
        where the old CoP sequence ends). The CoP sequence moves forward by the instants that
        passed; an instant new to the horizon has its CoP on its footstep where that is one the
        old horizon did not reach, else the old last CoP. (Repeating the last CoP on a new
        footstep starts outside that instant's support: on `paper`, a footstep each instant,
        every carried answer did, 0.3-0.5 m out, and level 0 took ~18 iterations to bring it
        back.) None when the instants do not follow (an earlier instant, or a horizon or more
        apart)."""
        d = int(new_support.g0) - int(support.g0)
        N = self.horizon
        if d < 0 or d >= N or x.shape != (layout.n,):
            return None
        if (type(x) is np.ndarray and x.dtype == np.float64 and x.flags.c_contiguous
                and not x.flags.writeable):  # (a solution's x: the compiled copy of the code below)
            old_future = support.future
            return _build_kernel().shift(
                x, N, int(old_future.size), int(new_support.future.size),
                int(old_future[0]) if old_future.size else 0, new_support.future, new_support.foot,
                int(support.foot[-1]), d)
        out = np.empty(new_layout.n)
        old_future = support.future
        new_future = new_support.future
        for a in (0, 1):
            old = x[layout.step(a)]
            new = out[new_layout.step(a)]
            if old.size == 0:  # no footstep planned before: where the old CoP plan ends
                new[:] = x[layout.cop(a)][-1]
                continue
            last = old[-1]
            stride = old[-1] - old[-2] if old.size >= 2 else 0.0
            for j, index in enumerate(new_future):
                k = int(index) - int(old_future[0])
                if k < old.size:
                    new[j] = old[max(k, 0)]
                else:
                    new[j] = last + stride * (k - old.size + 1)
        # the new instants k = N-d+1..N: the footstep index of the ones on a footstep the old
        # horizon did not reach (into the new footsteps), -1 for the others
        old_last = int(support.foot[-1])
        on_new = []
        for k in range(N - d + 1, N + 1):
            j = int(new_support.foot[k])
            fresh = new_future.size > 0 and j != old_last and j >= int(new_future[0])
            on_new.append(j - int(new_future[0]) if fresh else -1)
        for a in (0, 1):
            old = x[layout.cop(a)]
            new = out[new_layout.cop(a)]
            steps = out[new_layout.step(a)]
            new[:N - d] = old[d:]
            for t, j in enumerate(on_new):
                new[N - d + t] = steps[j] if j >= 0 else old[-1]
        return out

    def decode(self, x: np.ndarray, state: RobotState, support: Support, layout: Layout) -> Plan:
        """The plan given by the solution ``x``."""
        N = self.horizon
        com = np.zeros((N + 1, 3, 2))
        cop = np.zeros((N + 1, 2))
        last = self._last_maps
        reuse = last is not None and last[0] is state and last[1] == layout.n
        # (np.dot is the same BLAS product as `@` on these arrays, with less dispatch; each sum is
        # written into its column of com / cop directly: the same additions, no temporary)
        for a in (0, 1):
            maps = last[2][a] if reuse else self.com_maps(state, layout, a)
            for row, name in ((0, "c"), (1, "v")):
                mat, const = maps[name]
                np.add(np.dot(mat, x), const, out=com[:, row, a])
            mat, const = maps["p"]
            np.add(np.dot(mat, x), const, out=cop[:, a])
        com[:, 2, :] = self.omega**2 * (com[:, 0, :] - cop)
        # instant 0 is the measured state exactly
        com[0] = state.com
        # the footsteps' x then y coordinates are consecutive in x (Layout.step): as (M, 2) columns
        footsteps = x[layout.step(0).start:layout.step(1).stop].reshape(2, -1).T.copy()
        return Plan(
            t0=state.time,
            period=self.period,
            support=support,
            com=com,
            cop=cop,
            footsteps=footsteps,
            omega=self.omega,
        )


#: What :meth:`MPCModel.stacked_problem` computes in one pass instead of calling: the methods it
#: stands for and the built-in blocks' builders. Where a subclass or a patch replaced any of them,
#: the controller builds the blocks.
_STOCK_METHODS = {name: MPCModel.__dict__[name] for name in (
    "blocks", "terms", "support", "layout", "collision_rows", "_com_maps_both", "_feet_both",
    "_collision_maps", "_known_foot", "_map_mats", "_pattern", "block_walking", "block_stop",
    "block_collision", "block_settle", "block_objectives")}
_STOCK_BLOCKS = {name: _BLOCK_METHODS[name] for name in ("walking", "stop", "collision", "settle", "objectives")}
_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)
_EMPTY_2D = np.zeros((0, 0))
_EMPTY_2D.setflags(write=False)


def _stock(model: MPCModel) -> bool:
    """Whether ``model`` builds its blocks with :class:`MPCModel`'s own methods and builders."""
    cls = type(model)
    own = model.__dict__
    for name, fn in _STOCK_METHODS.items():
        if getattr(cls, name) is not fn or name in own:
            return False
    for name, fn in _STOCK_BLOCKS.items():
        if _BLOCK_METHODS.get(name) is not fn:
            return False
    return True


def _hull_of_boxes(feet: np.ndarray, half: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Half-planes ``normals @ p <= offsets`` of the convex hull of two axis-aligned boxes."""
    hx, hy = half
    corners = np.array([[sx * hx, sy * hy] for sx in (-1, 1) for sy in (-1, 1)])
    points = np.vstack([foot + corners for foot in feet])
    hull = _convex_hull(points)
    normals, offsets = [], []
    for i in range(len(hull)):
        p, q = hull[i], hull[(i + 1) % len(hull)]
        edge = q - p
        normal = np.array([edge[1], -edge[0]])  # outward for a counter-clockwise hull
        normal /= np.linalg.norm(normal)
        normals.append(normal)
        offsets.append(normal @ p)
    return np.array(normals), np.array(offsets)


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain), collinear points dropped."""
    pts = sorted(map(tuple, np.round(points, 12)))
    pts = list(dict.fromkeys(pts))

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])
