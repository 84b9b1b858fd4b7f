"""Continuous-time geometry between the robot disc and moving balls: Time to Danger and contacts.

The robot is the disc of radius ``robot_radius`` centred on the CoM ``c(t)`` of a
:class:`~ttd_gym.robot.lipm.LIPMTrajectory`. A *moving ball* ``j`` has centre
``centre_j + velocity_j (t - t_ref)`` and radius ``radius_j + growth_j (t - t_ref)``: a danger zone
(paper eq. 10, ``growth = |z~dot|``) or a true person (``growth = 0``). They intersect when
``f_j(t) = ||c(t) - centre_j(t)|| - robot_radius - radius_j(t) < 0``.

Certified first-entry search (used by :func:`time_to_danger`, :func:`first_danger` and
:func:`first_contact`). Every ``f_j`` is Lipschitz on a piece ``[a, b]`` of one LIPM interval with
constant ``L_j = S + |velocity_j| + growth_j``, where ``S`` bounds the CoM speed on the piece
(closed form: ``|c_dot(a)| + |c_dot(a) - p_dot| (cosh(w dt) - 1) + |c_ddot(a)| sinh(w dt) / w``, the
smaller of this bound taken forwards from ``a`` and backwards from ``b``). Hence
``min f_j >= (f_j(a) + f_j(b) - L_j (b - a)) / 2`` on the piece: a piece where this is ``>= 0`` for
every ball is certified free. Other pieces are split (8 ways, only the uncertain balls kept) and
scanned in time order until they are shorter than ``tol`` (default 1e-6 s). The answer is the end
``t_hit`` of the first such piece whose end is strictly inside a ball. Guarantees:

* ``f_j(t_hit) < 0`` for the reported ball: a reported entry is real, so ``t_hit`` is never earlier
  than the true first entry time ``t_e``;
* before ``t_hit - tol`` no ball is penetrated deeper than ``L tol / 2`` (micrometres), so for any
  entry deeper than that ``t_hit <= t_e + tol`` (plus the time to reach that depth);
* a contact anywhere inside an interval (between sampling instants) is found: nothing is sampled
  at a fixed step.

:func:`clearance` / :func:`clearance_motion` (the metric) give the minimum surface distance in
continuous time, exact to ``tol`` (default 1e-9 m): 10 ms samples (plus every LIPM interval and
people piece boundary) cut the window into brackets; per bracket and person, a lower bound on the
squared distance ``g`` from its end values and a bound on ``g''`` (closed form, as for the speed
bound above) discards the pairs that cannot go below the best value found less ``tol`` (after a
vectorised Lipschitz screen, pair by pair in plain floats); a remaining pair whose ``g''`` is
certified positive has its minimum at an end or at the root of ``g'`` (safeguarded Newton); one
whose curvature is undecided is split 8 ways and examined again. The value is attained (a distance
at some instant) and never above the sampled minimum (``tol=None``).

Both are compiled by numba where NumPy's per-call overhead dominated: the first-entry search
(:mod:`ttd_gym._entry_kernel`) and the clearance's sampling and screen
(:mod:`ttd_gym._clearance_kernel`), each the NumPy arithmetic operation for operation, so the
answers are bit-identical to the NumPy versions kept as references (``_Balls.search_numpy``,
``_min_distance_numpy``; the tests compare them). :func:`warm_up` compiles them (or loads numba's
cache).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from ttd_gym.crowd import Crowd
from ttd_gym.crowd_models.base import PeopleMotion
from ttd_gym.errors import ConfigError
from ttd_gym.robot.lipm import LIPMTrajectory
from ttd_gym.validation import check_finite, check_nonnegative, check_positive
from ttd_gym.zones import DangerZones

__all__ = [
    "Contact",
    "ContactSpan",
    "contacts_motion",
    "time_to_danger",
    "first_danger",
    "first_contact",
    "first_contact_motion",
    "clearance_motion",
    "contact_and_clearance_motion",
    "first_entry",
    "clearance",
    "DEFAULT_TOL",
    "DEFAULT_CLEARANCE_TOL",
    "warm_up",
]

DEFAULT_TOL = 1e-6  # [s] length below which an uncertain piece is no longer split
_SPLIT = 8  # pieces per subdivision
_BOUNDARY_SLACK = 1e-12  # [s] rounding allowed on the ends of a search window


@dataclass(frozen=True)
class Contact:
    """The first contact between the robot disc and a true person.

    ``distance`` is the centre-to-centre distance at ``time`` (just under
    ``robot_radius + person radius``); ``normal_speed`` is the closing speed along the line of
    centres, ``-d/dt ||c - z||``, clipped at 0 (a contact that already exists at the start of the
    window and is receding has no impact speed).
    """

    time: float  # [s] absolute time of the first contact
    person: int  # [-] index of the person in the crowd
    relative_velocity: float  # [m/s] ||c_dot - z_dot||
    robot_speed: float  # [m/s] ||c_dot||
    normal_speed: float  # [m/s] closing speed along the line of centres, >= 0
    distance: float  # [m] ||c - z|| at the contact


def _norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norms over the last axis (of length 2)."""
    return np.hypot(x[..., 0], x[..., 1])


def _propagate_many(states: np.ndarray, u: np.ndarray, tau: np.ndarray, omega: float) -> np.ndarray:
    """States (n, 3, 2) after ``tau`` (n,) from ``states`` (n, 3, 2) with CoP velocities ``u`` (n, 2).

    One start state (3, 2) and CoP velocity (2,) for every ``tau`` also work (broadcast: the same
    arithmetic element by element).
    """
    t = tau[:, None]
    wt = omega * t
    ch = np.cosh(wt)
    sh = np.sinh(wt)
    c, v, a = states[..., 0, :], states[..., 1, :], states[..., 2, :]
    out = np.empty((tau.shape[0], 3, 2))
    out[:, 0] = c + v * sh / omega + a * (ch - 1.0) / omega**2 + u * (t - sh / omega)
    out[:, 1] = v * ch + a * sh / omega + u * (1.0 - ch)
    out[:, 2] = (v - u) * omega * sh + a * ch
    return out


def _speed_norms(states: np.ndarray, u: np.ndarray, out: np.ndarray) -> None:
    """``(|c_dot|, |c_dot - p_dot|, |c_ddot|)`` of ``states`` (n, 3, 2) into ``out`` (3, n).

    The ingredients of :func:`_speed_bound`, which depend on the end state only (not on the piece).
    """
    v, a = states[:, 1], states[:, 2]
    np.hypot(v[:, 0], v[:, 1], out=out[0])
    lag = v - u
    np.hypot(lag[:, 0], lag[:, 1], out=out[1])
    np.hypot(a[:, 0], a[:, 1], out=out[2])


def _speed_bound(norms_a: np.ndarray, norms_b: np.ndarray, dt: np.ndarray, omega: float) -> np.ndarray:
    """Upper bounds (n,) on the CoM speed over pieces of length ``dt`` (n,) whose end states have the
    :func:`_speed_norms` ``norms_a``, ``norms_b`` (3, n).

    ``c_dot(a + s) - c_dot(a) = (c_dot(a) - p_dot)(cosh(w s) - 1) + c_ddot(a) sinh(w s) / w``, both
    factors increasing in ``s``; the same holds backwards from ``b``.
    """
    wdt = omega * dt
    chm1 = np.cosh(wdt) - 1.0
    shw = np.sinh(wdt) / omega
    return np.minimum(norms_a[0] + norms_a[1] * chm1 + norms_a[2] * shw,
                      norms_b[0] + norms_b[1] * chm1 + norms_b[2] * shw)


_SPLIT_STEPS = np.arange(_SPLIT + 1, dtype=np.float64)


def _split_points(a: float, b: float) -> np.ndarray:
    """``np.linspace(a, b, _SPLIT + 1)``, with its arithmetic (``a + i (b - a) / _SPLIT``, ``b`` last)."""
    step = (b - a) / _SPLIT
    if step == 0.0:  # linspace's own handling of a subnormal step
        return np.linspace(a, b, _SPLIT + 1)
    points = _SPLIT_STEPS * step
    points += a
    points[-1] = b
    return points


_KERNELS: list = []  # the compiled modules (_entry_kernel, _clearance_kernel), imported on first use


def _kernels() -> list:
    """``[_entry_kernel, _clearance_kernel]``, imported (numba with them) on the first call."""
    if not _KERNELS:
        from ttd_gym import _clearance_kernel, _entry_kernel

        _KERNELS[:] = [_entry_kernel, _clearance_kernel]
    return _KERNELS


class _KernelTrajectory:
    """A trajectory's arrays as the compiled kernels take them (read-only C-contiguous float64,
    :func:`ttd_gym._entry_kernel.frozen`), made once for every search and screen of one trajectory."""

    __slots__ = ("trajectory", "states", "u", "times", "omega", "omega2", "start", "end")

    def __init__(self, trajectory: LIPMTrajectory) -> None:
        frozen = _kernels()[0].frozen
        self.trajectory = trajectory
        self.states = frozen(trajectory.states)
        self.u = frozen(trajectory.cop_velocities)
        self.times = frozen(trajectory.times)
        self.omega = float(trajectory.omega)
        self.omega2 = self.omega**2
        self.start = trajectory.start
        self.end = trajectory.end


def _entry_search(
    track: _KernelTrajectory,
    centres: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    growth: np.ndarray,
    t_ref: float,
    robot_radius: float,
    tol: float,
    t_start: float,
    t_end: float,
) -> tuple[float, int] | None:
    """:meth:`_Balls.search` on a :class:`_KernelTrajectory` (the balls' arrays float64, P >= 1)."""
    kernel = _kernels()[0]
    c = kernel.frozen
    found, t, j = kernel.search(
        track.states, track.u, track.times, track.omega, track.omega2, c(centres), c(velocities), c(radii),
        c(growth), float(t_ref), float(robot_radius), float(tol), float(t_start), float(t_end), _SPLIT,
    )
    return (float(t), int(j)) if found else None


_CONSTANT_ARRAYS: dict[tuple[int, float, float], np.ndarray] = {}  # _filled's cache


def _filled(size: int, value: float) -> np.ndarray:
    """A read-only ``np.full(size, value)`` (a person's radius, a growth of 0), shared by the
    searches that ask for the same one."""
    value = float(value)  # (True, 1 and 1.0 are one key: one float64 array for them)
    key = (size, value, math.copysign(1.0, value))  # 0.0 and -0.0 apart
    array = _CONSTANT_ARRAYS.get(key)
    if array is None:
        if len(_CONSTANT_ARRAYS) >= 256:
            _CONSTANT_ARRAYS.clear()
        array = np.full(size, value)
        array.setflags(write=False)
        _CONSTANT_ARRAYS[key] = array
    return array


class _Balls:
    """Moving balls and the certified first-entry search against one trajectory."""

    def __init__(
        self,
        trajectory: LIPMTrajectory,
        centres: np.ndarray,
        velocities: np.ndarray,
        radii: np.ndarray,
        growth: np.ndarray,
        t_ref: float,
        robot_radius: float,
        tol: float,
    ) -> None:
        track = self._track = _KernelTrajectory(trajectory)
        # (the NumPy search reads the compiled search's arrays: the same float64 values)
        self.omega = track.omega
        self.states, self.u, self.times = track.states, track.u, track.times
        self.centres = centres
        self.velocities = velocities
        self.radii = radii
        self.growth = growth
        self.t_ref = t_ref
        self.robot_radius = robot_radius
        self.tol = tol

    @property
    def rate(self) -> np.ndarray:
        """The ball part (P,) of the Lipschitz constant, ``|velocity_j| + growth_j`` (the NumPy
        search's; the compiled search computes its own)."""
        return _norm(self.velocities) + self.growth

    def gaps(self, positions: np.ndarray, t: np.ndarray, people: np.ndarray | None) -> np.ndarray:
        """``f_j`` (n, A) at times ``t`` (n,) for the CoM ``positions`` (n, 2) and balls ``people``
        (indices; None: every ball)."""
        dt = (t - self.t_ref)[:, None]
        if people is None:
            centres, velocities, radii, growth = self.centres, self.velocities, self.radii, self.growth
        else:
            centres, velocities = self.centres[people], self.velocities[people]
            radii, growth = self.radii[people], self.growth[people]
        centres = centres[None] + velocities[None] * dt[..., None]
        radii = radii[None] + growth[None] * dt
        return _norm(positions[:, None, :] - centres) - self.robot_radius - radii

    def search(self, t_start: float, t_end: float) -> tuple[float, int] | None:
        """First ``(t, j)`` in ``[t_start, t_end]`` with ``f_j(t) < 0``, or None.

        Compiled (:mod:`ttd_gym._entry_kernel`): the arithmetic of :meth:`search_numpy`, bit for
        bit."""
        if self.centres.shape[0] == 0:
            return None
        return _entry_search(self._track, self.centres, self.velocities, self.radii, self.growth,
                             self.t_ref, self.robot_radius, self.tol, t_start, t_end)

    def search_numpy(self, t_start: float, t_end: float) -> tuple[float, int] | None:
        """:meth:`search` in NumPy (the reference the compiled search is checked against)."""
        if self.centres.shape[0] == 0:
            return None
        times = self.times
        last = len(self.states) - 1
        k0 = min(max(bisect.bisect_right(times, t_start) - 1, 0), last)
        k1 = min(max(bisect.bisect_left(times, t_end) - 1, k0), last)
        ks = np.arange(k0, k1 + 1)
        ta = np.maximum(times[k0 : k1 + 1], t_start)
        tb = np.minimum(times[k0 + 1 : k1 + 2], t_end)
        keep = tb > ta
        if not np.any(keep):  # a zero-length window
            ks, ta, tb = ks[:1], np.array([t_start]), np.array([t_start])
        elif not np.all(keep):
            ks, ta, tb = ks[keep], ta[keep], tb[keep]
        m = ks.size
        u = self.u[ks]
        u_both = np.concatenate([u, u])
        both = _propagate_many(
            np.concatenate([self.states[ks], self.states[ks]]),
            u_both,
            np.concatenate([ta - times[ks], tb - times[ks]]),
            self.omega,
        )
        f = self.gaps(both[:, 0], np.concatenate([ta, tb]), None)
        fa, fb = f[:m], f[m:]
        if np.any(fa[0] < 0.0):
            return float(ta[0]), int(np.argmin(fa[0]))
        norms = np.empty((3, 2 * m))
        _speed_norms(both, u_both, norms)
        return self._scan(ta, tb, norms[:, :m], norms[:, m:], fa, fb, ks.tolist(), np.arange(self.centres.shape[0]))

    def _scan(
        self,
        ta: np.ndarray,
        tb: np.ndarray,
        norms_a: np.ndarray,
        norms_b: np.ndarray,
        fa: np.ndarray,
        fb: np.ndarray,
        ks: list[int],
        people: np.ndarray,
    ) -> tuple[float, int] | None:
        """Scan pieces in time order; refine the uncertain ones (see the module docstring).

        Piece ``i`` is ``[ta[i], tb[i]]`` on LIPM interval ``ks[i]``; ``norms_a``/``norms_b`` (3, n)
        are the :func:`_speed_norms` of its end states, ``fa``/``fb`` (n, A) the gaps of the balls
        ``people`` (A,) at its ends.
        """
        dt = tb - ta
        speed = _speed_bound(norms_a, norms_b, dt, self.omega)
        lipschitz = speed[:, None] + self.rate[people][None, :]
        lower = 0.5 * (fa + fb - lipschitz * dt[:, None])
        uncertain = lower < 0.0
        for i in np.nonzero(np.any(uncertain, axis=1))[0].tolist():
            mask = uncertain[i]
            sub = people[mask]
            if dt[i] <= self.tol:
                inside = fb[i][mask]
                if np.any(inside < 0.0):
                    return float(tb[i]), int(sub[np.argmin(inside)])
                continue  # an unresolved graze shallower than L tol / 2
            k = ks[i]
            points = _split_points(ta[i], tb[i])
            inner_t = points[1:-1]
            inner = _propagate_many(self.states[k], self.u[k], inner_t - self.times[k], self.omega)
            norms = np.empty((3, _SPLIT + 1))
            norms[:, 0], norms[:, -1] = norms_a[:, i], norms_b[:, i]
            _speed_norms(inner, self.u[k], norms[:, 1:-1])
            f = np.empty((_SPLIT + 1, sub.size))
            f[0], f[-1] = fa[i][mask], fb[i][mask]
            f[1:-1] = self.gaps(inner[:, 0], inner_t, sub)
            hit = self._scan(points[:-1], points[1:], norms[:, :-1], norms[:, 1:], f[:-1], f[1:], [k] * _SPLIT, sub)
            if hit is not None:
                return hit
        return None


def warm_up() -> float:
    """Compile (or load from numba's cache) the compiled parts of this module, the first-entry
    search and the clearance screen; returns the seconds it took. On a fresh installation the first
    call compiles them (seconds); a parent process that calls it before starting workers saves each
    worker the compile."""
    from ttd_gym import _clearance_kernel, _entry_kernel

    return _entry_kernel.warm_up() + _clearance_kernel.warm_up()


def _check_trajectory(name: str, trajectory: object) -> LIPMTrajectory:
    if not isinstance(trajectory, LIPMTrajectory):
        raise ConfigError(f"{name}: trajectory must be a LIPMTrajectory, got {type(trajectory).__name__}")
    return trajectory


def _window(name: str, trajectory: LIPMTrajectory, t_start: float | None, t_end: float | None) -> tuple[float, float]:
    a = trajectory.start if t_start is None else check_finite(f"{name} t_start", t_start)
    b = trajectory.end if t_end is None else check_finite(f"{name} t_end", t_end)
    if a < trajectory.start - _BOUNDARY_SLACK or b > trajectory.end + _BOUNDARY_SLACK or b < a:
        raise ConfigError(
            f"{name}: the window [t_start, t_end] = [{a}, {b}] must be ordered and lie inside the "
            f"trajectory [{trajectory.start}, {trajectory.end}]"
        )
    return max(a, trajectory.start), min(b, trajectory.end)


def first_entry(
    trajectory: LIPMTrajectory,
    centres: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    growth: np.ndarray,
    t_ref: float,
    robot_radius: float,
    t_start: float | None = None,
    t_end: float | None = None,
    tol: float = DEFAULT_TOL,
) -> tuple[float, int] | None:
    """First absolute time in ``[t_start, t_end]`` at which the robot disc enters a moving ball.

    Balls: centre ``centres[j] + velocities[j] (t - t_ref)``, radius ``radii[j] + growth[j] (t - t_ref)``
    (arrays (P, 2), (P, 2), (P,), (P,)). Returns ``(time, j)`` or None; certified as described in the
    module docstring. The window defaults to the whole trajectory.
    """
    trajectory = _check_trajectory("first_entry", trajectory)
    robot_radius = check_nonnegative("first_entry robot_radius", robot_radius)
    tol = check_positive("first_entry tol", tol)
    a, b = _window("first_entry", trajectory, t_start, t_end)
    balls = _Balls(
        trajectory,
        np.asarray(centres, dtype=np.float64).reshape(-1, 2),
        np.asarray(velocities, dtype=np.float64).reshape(-1, 2),
        np.asarray(radii, dtype=np.float64).reshape(-1),
        np.asarray(growth, dtype=np.float64).reshape(-1),
        float(t_ref),
        robot_radius,
        tol,
    )
    return balls.search(a, b)


def first_danger(
    trajectory: LIPMTrajectory, zones: DangerZones, robot_radius: float, tol: float = DEFAULT_TOL
) -> tuple[float, int | None]:
    """Time to Danger and the zone entered: ``(ttd, person id)``, or ``(inf, None)`` if never.

    ``ttd`` is in seconds after ``zones.time`` (0 when the robot disc already intersects a zone at
    ``zones.time``); the search runs from ``zones.time`` to the end of the trajectory, which must
    cover ``zones.time`` (a plan made at ``t_i`` evaluated against zones perceived at ``t_j >= t_i``
    is allowed). The person id is ``zones.ids`` of the zone entered.
    """
    trajectory = _check_trajectory("time_to_danger", trajectory)
    if not isinstance(zones, DangerZones):
        raise ConfigError(f"time_to_danger: zones must be DangerZones, got {type(zones).__name__}")
    t0, t1 = trajectory.start, trajectory.end
    if zones.time < t0 - _BOUNDARY_SLACK or zones.time > t1 + _BOUNDARY_SLACK:
        raise ConfigError(
            f"time_to_danger: zones.time = {zones.time} must lie inside the trajectory [{t0}, {t1}]"
        )
    robot_radius = check_nonnegative("time_to_danger robot_radius", robot_radius)
    tol = check_positive("time_to_danger tol", tol)
    if len(zones) == 0:
        return math.inf, None
    # the zones' arrays are validated float64 (P, 2), (P,) by DangerZones, the window by the check above
    start = float(min(max(zones.time, t0), t1))
    hit = _entry_search(_KernelTrajectory(trajectory), zones.centres, zones.velocities, zones.radii, zones.growth,
                        float(zones.time), robot_radius, tol, start, t1)
    if hit is None:
        return math.inf, None
    return max(hit[0] - zones.time, 0.0), int(zones.ids[hit[1]])


def time_to_danger(
    trajectory: LIPMTrajectory, zones: DangerZones, robot_radius: float, tol: float = DEFAULT_TOL
) -> float:
    """Time to Danger (Definition 1) [s after ``zones.time``]: 0 if inside at once, inf if never.

    See :func:`first_danger` for the conventions and the module docstring for the guarantees.
    """
    return first_danger(trajectory, zones, robot_radius, tol)[0]


def first_contact(
    trajectory: LIPMTrajectory,
    crowd: Crowd,
    robot_radius: float,
    t_start: float | None = None,
    t_end: float | None = None,
    tol: float = DEFAULT_TOL,
) -> Contact | None:
    """The first contact ``||c(t) - z(t)|| < robot_radius + R_person`` with a true person, or None.

    Searched in continuous time over ``[t_start, t_end]`` (default: the whole trajectory) with the
    certified search of the module docstring.
    """
    if not isinstance(crowd, Crowd):
        raise ConfigError(f"first_contact: crowd must be a Crowd, got {type(crowd).__name__}")
    trajectory = _check_trajectory("first_entry", trajectory)
    robot_radius = check_nonnegative("first_contact robot_radius", robot_radius)
    tol = check_positive("first_contact tol", tol)
    a, b = _window("first_entry", trajectory, t_start, t_end)
    return _first_contact_pieces(
        _KernelTrajectory(trajectory), [(a, b, 0.0, crowd.positions, crowd.velocities)], crowd.radius,
        robot_radius, tol,
    )


def first_contact_motion(
    trajectory: LIPMTrajectory,
    motion: PeopleMotion,
    robot_radius: float,
    tol: float = DEFAULT_TOL,
) -> Contact | None:
    """The first contact with people moving along ``motion`` (piecewise linear), or None.

    Each linear piece of the people's motion is searched in turn over its own time span with the
    certified search (so the answer is exact on piecewise-linear motion, with the guarantees of the
    module docstring); the window is the motion's span, which must lie inside the trajectory.
    """
    if not isinstance(motion, PeopleMotion):
        raise ConfigError(f"first_contact_motion: motion must be a PeopleMotion, got {type(motion).__name__}")
    trajectory = _check_trajectory("first_contact_motion", trajectory)
    robot_radius = check_nonnegative("first_contact_motion robot_radius", robot_radius)
    tol = check_positive("first_contact_motion tol", tol)
    _window("first_contact_motion", trajectory, motion.start, motion.end)
    return _first_contact_on(_KernelTrajectory(trajectory), motion, robot_radius, tol)


def _first_contact_on(track: _KernelTrajectory, motion: PeopleMotion, robot_radius: float, tol: float) -> Contact | None:
    """:func:`first_contact_motion` once its arguments and window are checked."""
    pieces = [
        (float(motion.times[k]), float(motion.times[k + 1]), float(motion.t_ref[k]), motion.origins[k], motion.velocities[k])
        for k in range(motion.pieces)
    ]
    return _first_contact_pieces(track, pieces, motion.radius, robot_radius, tol)


def _first_contact_pieces(
    track: _KernelTrajectory,
    pieces: list[tuple[float, float, float, np.ndarray, np.ndarray]],
    person_radius: float,
    robot_radius: float,
    tol: float,
) -> Contact | None:
    """First contact over consecutive pieces ``(start, end, t_ref, origins, velocities)``, each inside
    the trajectory; ``robot_radius`` and ``tol`` already validated."""
    for start, end, t_ref, origins, velocities in pieces:
        centres = np.asarray(origins, dtype=np.float64).reshape(-1, 2)
        z = origins.shape[0]
        if centres.shape[0] == 0:
            continue
        hit = _entry_search(
            track, centres, np.asarray(velocities, dtype=np.float64).reshape(-1, 2), _filled(z, person_radius),
            _filled(z, 0.0), float(t_ref), robot_radius, tol, float(max(start, track.start)),
            float(min(end, track.end)),
        )
        if hit is None:
            continue
        time, person = hit
        state = track.trajectory.state(np.array(time))
        c, c_dot = state[0], state[1]
        z_pos = origins[person] + velocities[person] * (time - t_ref)
        rel_v = c_dot - velocities[person]
        d = c - z_pos
        distance = float(np.linalg.norm(d))
        closing = -float(d @ rel_v) / distance if distance > 0.0 else float(np.linalg.norm(rel_v))
        return Contact(
            time=float(time),
            person=int(person),
            relative_velocity=float(np.linalg.norm(rel_v)),
            robot_speed=float(np.linalg.norm(c_dot)),
            normal_speed=max(closing, 0.0),
            distance=distance,
        )
    return None


# --- clearance: the exact minimum surface distance ------------------------------------------------

DEFAULT_CLEARANCE_TOL = 1e-9  # [m] the exact clearance is at most this above the true minimum
_CLEARANCE_SPLIT = 8  # sub-brackets per split of a bracket whose curvature is undecided
_MIN_BRACKET = 1e-9  # [s] an undecided bracket shorter than this is no longer split
_NEWTON_ITERATIONS = 60  # safeguarded Newton steps at most (each converges or halves the bracket)
_NEWTON_TIME_TOL = 1e-12  # [s] a Newton step this short ends the root search


@dataclass(frozen=True)
class _LinearPieces:
    """People on linear pieces: on ``[times[m], times[m + 1]]`` person ``j`` is at
    ``origins[m, j] + velocities[m, j] (t - t_ref[m])`` (a :class:`PeopleMotion`, or a crowd as one
    piece referred to ``t = 0``, which is the crowd's own arithmetic)."""

    times: np.ndarray  # (m + 1,)
    t_ref: np.ndarray  # (m,)
    origins: np.ndarray  # (m, Z, 2)
    velocities: np.ndarray  # (m, Z, 2)

    def piece(self, t: np.ndarray) -> np.ndarray:
        """Piece index of each time (the piece that starts at a boundary wins)."""
        return np.minimum(np.maximum(np.searchsorted(self.times, t, side="right") - 1, 0), self.t_ref.size - 1)

    def positions_at(self, t: np.ndarray) -> np.ndarray:
        """Centres ``t.shape + (Z, 2)`` (the arithmetic of :meth:`PeopleMotion.positions_at`)."""
        k = self.piece(t)
        return self.origins[k] + self.velocities[k] * (t - self.t_ref[k])[..., None, None]


class _PairGap:
    """``g(t) = ||d(t)||^2``, ``d = c - z_j``, for one person on one LIPM interval and one people
    piece, in plain floats (the refinement handles a few pairs: a NumPy operation on one element
    costs as much as a whole evaluation in floats), with the closed forms of :func:`_propagate_many`."""

    __slots__ = ("w", "w2", "start", "c", "u", "o", "v", "ref")

    def __init__(self, trajectory: LIPMTrajectory, people: _LinearPieces, k: int, p: int, j: int) -> None:
        self.w = float(trajectory.omega)
        self.w2 = self.w**2
        self.start = float(trajectory.times[k])
        self.c = np.asarray(trajectory.states[k], dtype=np.float64).reshape(-1).tolist()  # cx cy vx vy ax ay
        self.u = np.asarray(trajectory.cop_velocities[k], dtype=np.float64).tolist()
        self.o = people.origins[p, j].tolist()
        self.v = people.velocities[p, j].tolist()
        self.ref = float(people.t_ref[p])

    def at(self, t: float) -> tuple[float, ...]:
        """``(g, dx, dy, wx, wy, c_dot x, c_dot y, c_ddot x, c_ddot y)`` at ``t`` (``w = d_dot``)."""
        w = self.w
        cx, cy, vx, vy, ax, ay = self.c
        ux, uy = self.u
        ox, oy = self.o
        px, py = self.v
        tau = t - self.start
        wt = w * tau
        ch, sh = math.cosh(wt), math.sinh(wt)
        f1 = sh / w
        f2, f3 = (ch - 1.0) / self.w2, tau - f1
        s = t - self.ref
        dx = cx + vx * f1 + ax * f2 + ux * f3 - (ox + px * s)
        dy = cy + vy * f1 + ay * f2 + uy * f3 - (oy + py * s)
        one_ch = 1.0 - ch
        cvx, cvy = vx * ch + ax * f1 + ux * one_ch, vy * ch + ay * f1 + uy * one_ch
        cax, cay = (vx - ux) * w * sh + ax * ch, (vy - uy) * w * sh + ay * ch
        return dx * dx + dy * dy, dx, dy, cvx - px, cvy - py, cvx, cvy, cax, cay

    def bounds(self, dt: float, ea: tuple[float, ...], g_b: float) -> tuple[float, float, float]:
        """``(lower bound on g, lower bound on g'', upper bound on g'')`` over ``[a, a + dt]`` from
        ``ea = at(a)`` and ``g_b = g(a + dt)``.

        ``g'' = 2 (||w||^2 + d . c_ddot)``; from ``a``, ``c_dot(a+s) - c_dot(a) = (c_dot(a) -
        p_dot)(cosh ws - 1) + c_ddot(a) sinh(ws) / w`` and ``c_ddot(a+s) - c_ddot(a) = (c_dot(a) -
        p_dot) w sinh(ws) + c_ddot(a)(cosh ws - 1)``, both bounded in norm by their value at
        ``s = dt`` (the person's velocity is constant), and ``||d(t) - d(a)|| <= V dt``. With
        ``g'' <= M``: ``g >= chord - M s (dt - s) / 2``, minimised over ``s`` in closed form.
        """
        g_a, dx, dy, wx, wy, cvx, cvy, cax, cay = ea
        w = self.w
        ch1, sh = math.cosh(w * dt) - 1.0, math.sinh(w * dt)
        lag = math.hypot(cvx - self.u[0], cvy - self.u[1])  # ||c_dot(a) - p_dot||
        acc = math.hypot(cax, cay)  # ||c_ddot(a)||
        dv = lag * ch1 + acc * sh / w  # >= ||w(t) - w(a)||
        da = lag * w * sh + acc * ch1  # >= ||c_ddot(t) - c_ddot(a)||
        speed = math.hypot(wx, wy)
        v_hi, v_lo = speed + dv, max(speed - dv, 0.0)
        q = dx * cax + dy * cay  # d(a) . c_ddot(a)
        # |d . c_ddot - d(a) . c_ddot(a)| <= ||d - d(a)|| ||c_ddot|| + ||d(a)|| ||c_ddot - c_ddot(a)||
        var = v_hi * dt * (acc + da) + math.sqrt(g_a) * da
        m_lo, m_hi = 2.0 * (v_lo * v_lo + q - var), 2.0 * (v_hi * v_hi + q + var)
        if m_hi <= 0.0 or dt <= 0.0:
            return min(g_a, g_b), m_lo, m_hi
        s = min(max(0.5 * dt - (g_b - g_a) / (m_hi * dt), 0.0), dt)
        return g_a + (g_b - g_a) * (s / dt) - 0.5 * m_hi * s * (dt - s), m_lo, m_hi

    def split(self, a: float, b: float) -> list[tuple[float, tuple[float, ...]]]:
        """``(t, at(t))`` at the ``_CLEARANCE_SPLIT - 1`` inner cuts of ``[a, b]``."""
        step = (b - a) / _CLEARANCE_SPLIT
        return [(a + i * step, self.at(a + i * step)) for i in range(1, _CLEARANCE_SPLIT)]

    def newton(self, a: float, b: float, t: float) -> float:
        """Smallest ``g`` met by safeguarded Newton on ``g'`` from ``t`` in a convex bracket
        ``[a, b]`` with ``g'(a) < 0 < g'(b)`` (bisection whenever a step leaves the bracket)."""
        resolution = max(_NEWTON_TIME_TOL, 4.0 * math.ulp(max(abs(a), abs(b))))
        best = math.inf
        for _ in range(_NEWTON_ITERATIONS):
            g, dx, dy, wx, wy, _, _, cax, cay = self.at(t)
            best = min(best, g)
            slope = dx * wx + dy * wy  # g' / 2
            curve = wx * wx + wy * wy + dx * cax + dy * cay  # g'' / 2
            if slope < 0.0:
                a = t
            elif slope > 0.0:
                b = t
            else:
                break
            step = t - slope / curve if curve > 0.0 else math.nan
            if (curve > 0.0 and abs(step - t) <= resolution) or b - a <= resolution:
                break
            t = step if a < step < b else 0.5 * (a + b)
        return best


def _refine(gap: _PairGap, a: float, b: float, best: float, tol: float) -> float:
    """The smallest distance on ``[a, b]`` for one pair, given the best so far (see
    :func:`_min_distance`)."""
    stack = [(a, gap.at(a), b, gap.at(b))]
    while stack:
        a, ea, b, eb = stack.pop()
        best = min(best, math.sqrt(min(ea[0], eb[0])))
        target = max(best - tol, 0.0)
        lower, m_lo, m_hi = gap.bounds(b - a, ea, eb[0])
        if m_hi <= 0.0 or lower >= target * target:
            continue  # concave (minimum at an end) or nothing below best - tol
        slope_a, slope_b = ea[1] * ea[3] + ea[2] * ea[4], eb[1] * eb[3] + eb[2] * eb[4]
        if m_lo > 0.0:  # convex: the minimum is at an end or at the root of g'
            if slope_a < 0.0 < slope_b:
                guess = a + (b - a) * (slope_a / (slope_a - slope_b))  # secant on g'
                best = min(best, math.sqrt(gap.newton(a, b, min(max(guess, a), b))))
            continue
        if b - a <= _MIN_BRACKET:
            continue
        cuts = [(a, ea)] + gap.split(a, b) + [(b, eb)]
        stack.extend((ta, fa, tb, fb) for (ta, fa), (tb, fb) in zip(cuts[:-1], cuts[1:], strict=True))
    return best


def _min_distance(
    trajectory: LIPMTrajectory,
    people: _LinearPieces,
    t: np.ndarray,
    tol: float | None,
    track: _KernelTrajectory | None = None,
) -> float:
    """The minimum centre-to-centre distance [m] between the CoM and the people.

    ``t`` (sorted, both ends of the window, every interior people boundary): with ``tol=None`` the
    minimum over these samples; otherwise over the whole window ``[t[0], t[-1]]`` to ``tol`` [m],
    never above the sampled value. The samples (and every interior LIPM interval boundary) cut the
    window into brackets on which the CoM and each person move smoothly. A Lipschitz screen over
    every (bracket, person) keeps the pairs that could come below ``best - tol`` (``best``: the
    smallest distance attained so far, at first the sampled minimum); each is refined by
    :func:`_refine` with ``g = ||c - z_j||^2``: discarded when :meth:`_PairGap.bounds`'s lower
    bound is ``>= (best - tol)^2`` or when ``g''`` is certified ``<= 0`` (concave: the minimum is
    at an end, already attained); certified ``g'' > 0`` (convex) puts the minimum at an end or at
    the root of ``g'``, found by safeguarded Newton; otherwise the bracket is split and its pieces
    are examined again (down to ``_MIN_BRACKET``, where the bound leaves at most
    ``M _MIN_BRACKET^2 / 8`` unresolved).

    The samples, the brackets' end values and the screen are compiled
    (:mod:`ttd_gym._clearance_kernel`, the arithmetic of :func:`_min_distance_numpy` bit for bit);
    the refinement of the screened pairs runs in Python floats. ``track``: the trajectory's
    :class:`_KernelTrajectory` when the caller has made it already.
    """
    kernel = _kernels()[1]
    f = kernel.frozen
    if track is None:
        track = _KernelTrajectory(trajectory)
    best, stop, ta, tb, k, p, pairs_i, pairs_j, pairs_screen = kernel.screen(
        track.states, track.u, track.times, track.omega, track.omega2, f(people.times), f(people.t_ref),
        f(people.origins), f(people.velocities), f(t), -1.0 if tol is None else float(tol),
    )
    if stop:
        return float(best)
    best = float(best)
    ta, tb, k, p = ta.tolist(), tb.tolist(), k.tolist(), p.tolist()
    for value, bracket, person in zip(pairs_screen.tolist(), pairs_i.tolist(), pairs_j.tolist(), strict=True):
        if value >= best - tol:
            continue
        gap = _PairGap(trajectory, people, k[bracket], p[bracket], person)
        best = _refine(gap, ta[bracket], tb[bracket], best, tol)
    return best


def _min_distance_numpy(trajectory: LIPMTrajectory, people: _LinearPieces, t: np.ndarray, tol: float | None) -> float:
    """:func:`_min_distance` in NumPy (the reference its compiled screen is checked against)."""
    c_states = trajectory.state(t)
    diff = people.positions_at(t) - c_states[:, None, 0, :]
    distance = np.linalg.norm(diff, axis=2)
    sampled = float(np.min(distance))
    if tol is None or not t[-1] > t[0]:
        return sampled
    inner = trajectory.times[1:-1]
    inner = inner[(inner > t[0]) & (inner < t[-1])]
    if inner.size and not np.all(np.isin(inner, t)):  # cut at the LIPM boundaries too
        t = np.union1d(t, inner)
        c_states = trajectory.state(t)
        distance = np.linalg.norm(people.positions_at(t) - c_states[:, None, 0, :], axis=2)
    ta, tb = t[:-1], t[1:]
    mid = 0.5 * (ta + tb)  # strictly inside the window, so inside both the trajectory and the motion
    k = np.searchsorted(trajectory.times, mid, side="right") - 1
    p = np.searchsorted(people.times, mid, side="right") - 1
    # a sample belongs to the interval and piece that start there: at a boundary, the end of the
    # bracket before it is evaluated again with that bracket's own (a trajectory or a motion need
    # not be continuous there)
    distance_b = distance[1:]
    ends = np.nonzero((k[1:] != k[:-1]) | (p[1:] != p[:-1]))[0]  # brackets that end at a boundary
    last_k = min(bisect.bisect_right(trajectory.times, float(tb[-1])) - 1, len(trajectory.states) - 1)
    last_p = min(bisect.bisect_right(people.times, float(tb[-1])) - 1, people.t_ref.size - 1)
    if last_k != k[-1] or last_p != p[-1]:  # the window ends where the next interval or piece starts
        ends = np.append(ends, ta.size - 1)
    if ends.size:
        ke, pe, te = k[ends], p[ends], tb[ends]
        own = _propagate_many(np.asarray(trajectory.states)[ke], np.asarray(trajectory.cop_velocities)[ke],
                              te - trajectory.times[ke], float(trajectory.omega))[:, 0]
        z_own = people.origins[pe] + people.velocities[pe] * (te - people.t_ref[pe])[:, None, None]
        distance_b = distance_b.copy()
        distance_b[ends] = np.minimum(distance_b[ends], _norm(z_own - own[:, None, :]))  # both attained (limits)
    best = min(sampled, float(np.min(distance_b)))
    target = max(best - tol, 0.0)
    # the Lipschitz screen: ||d|| changes at most (CoM speed bound + person's speed) per second
    omega = float(trajectory.omega)
    dt = tb - ta
    lag = _norm(c_states[:-1, 1] - trajectory.cop_velocities[k])
    com_speed = _norm(c_states[:-1, 1]) + lag * (np.cosh(omega * dt) - 1.0) + _norm(
        c_states[:-1, 2]) * np.sinh(omega * dt) / omega
    people_speed = np.max(_norm(people.velocities), axis=1)  # (m,) fastest person on each piece
    screen = 0.5 * (distance[:-1] + distance_b - ((com_speed + people_speed[p]) * dt)[:, None])
    i, j = np.nonzero(screen < target)
    if i.size == 0:
        return best
    order = np.argsort(screen[i, j], kind="stable")  # the most promising first: best drops soonest
    for n in order.tolist():
        bracket, person = int(i[n]), int(j[n])
        if screen[bracket, person] >= best - tol:
            continue
        gap = _PairGap(trajectory, people, int(k[bracket]), int(p[bracket]), person)
        best = _refine(gap, float(ta[bracket]), float(tb[bracket]), best, tol)
    return best


def _clearance_common(
    name: str, trajectory: object, robot_radius: float, dt: float, tol: float | None
) -> tuple[LIPMTrajectory, float, float, float | None]:
    trajectory = _check_trajectory(name, trajectory)
    robot_radius = check_nonnegative(f"{name} robot_radius", robot_radius)
    dt = check_positive(f"{name} dt", dt)
    if tol is not None:
        tol = check_positive(f"{name} tol", tol)
    return trajectory, robot_radius, dt, tol


_SAMPLE_STEPS: dict[int, np.ndarray] = {}  # _sample_times's np.arange(count + 1), read-only


def _sample_times(a: float, b: float, dt: float) -> np.ndarray:
    """``np.linspace(a, b, count + 1)`` with the smallest ``count >= 1`` whose step is ``<= dt``
    (to 1e-9 of a step), with linspace's arithmetic (``a + i (b - a) / count``, ``b`` last)."""
    count = max(1, math.ceil((b - a) / dt - 1e-9))
    step = (b - a) / count
    steps = _SAMPLE_STEPS.get(count)
    if steps is None:
        if step == 0.0 or count > 4096 or len(_SAMPLE_STEPS) >= 64:  # linspace's own subnormal step; rare counts
            return np.linspace(a, b, count + 1)
        steps = _SAMPLE_STEPS[count] = np.arange(count + 1, dtype=np.float64)
        steps.setflags(write=False)
    elif step == 0.0:
        return np.linspace(a, b, count + 1)
    points = steps * step
    points += a
    points[-1] = b
    return points


def clearance(
    trajectory: LIPMTrajectory,
    crowd: Crowd,
    robot_radius: float,
    t_start: float,
    t_end: float,
    dt: float = 0.01,
    tol: float | None = DEFAULT_CLEARANCE_TOL,
) -> float:
    """Smallest surface-to-surface distance [m] between the robot disc and any true person.

    ``||c(t) - z(t)|| - robot_radius - R_person`` minimised over ``[t_start, t_end]`` in continuous
    time, exact to ``tol`` [m] (default 1e-9): the value is attained at some instant (or is its limit
    at an interval boundary, for a trajectory whose intervals do not chain continuously), so it is
    not below the true minimum beyond float rounding, and it is at most ``tol`` above it. The search starts
    from uniform samples at a step ``<= dt`` [s] (both ends included) and refines every bracket
    between samples that could hold a smaller value (see :func:`_min_distance`); the result is never
    above the sampled minimum. ``tol=None`` returns that sampled minimum (the metric before it was
    made exact, which can overestimate the true minimum by up to ``(max relative speed) dt / 2``).
    Negative when the discs overlap; ``inf`` for an empty crowd.
    """
    trajectory, robot_radius, dt, tol = _clearance_common("clearance", trajectory, robot_radius, dt, tol)
    if not isinstance(crowd, Crowd):
        raise ConfigError(f"clearance: crowd must be a Crowd, got {type(crowd).__name__}")
    a, b = _window("clearance", trajectory, t_start, t_end)
    if len(crowd) == 0:
        return math.inf
    pieces = _LinearPieces(np.array([a, b]), np.zeros(1), crowd.positions[None], crowd.velocities[None])
    distance = _min_distance(trajectory, pieces, _sample_times(a, b, dt), tol)
    return float(distance - robot_radius - crowd.radius)


def clearance_motion(
    trajectory: LIPMTrajectory,
    motion: PeopleMotion,
    robot_radius: float,
    dt: float = 0.01,
    tol: float | None = DEFAULT_CLEARANCE_TOL,
) -> float:
    """:func:`clearance` against people moving along ``motion``, over the motion's span.

    Exact to ``tol`` [m] on the piecewise-linear motion (every boundary of the people's pieces is a
    cut of the search, so that on each bracket both the CoM and the people move smoothly). The
    samples it starts from, and its value with ``tol=None``: the uniform samples (step ``<= dt``,
    both ends) plus every piece boundary, with the people's positions exact at every sample; with a
    single piece (the blind crowd) the samples and the arithmetic are those of :func:`clearance`.
    """
    trajectory, robot_radius, dt, tol = _clearance_common("clearance_motion", trajectory, robot_radius, dt, tol)
    if not isinstance(motion, PeopleMotion):
        raise ConfigError(f"clearance_motion: motion must be a PeopleMotion, got {type(motion).__name__}")
    a, b = _window("clearance_motion", trajectory, motion.start, motion.end)
    return _clearance_on(_KernelTrajectory(trajectory), motion, a, b, robot_radius, dt, tol)


def _clearance_on(
    track: _KernelTrajectory, motion: PeopleMotion, a: float, b: float, robot_radius: float, dt: float,
    tol: float | None,
) -> float:
    """:func:`clearance_motion` over its window ``[a, b]`` once its arguments are checked."""
    if len(motion) == 0:
        return math.inf
    t = _sample_times(a, b, dt)
    if motion.pieces > 1:
        t = np.union1d(t, motion.times[1:-1])
    pieces = _LinearPieces(motion.times, motion.t_ref, motion.origins, motion.velocities)
    distance = _min_distance(track.trajectory, pieces, t, tol, track)
    return float(distance - robot_radius - motion.radius)


def contact_and_clearance_motion(
    trajectory: LIPMTrajectory, motion: PeopleMotion, robot_radius: float
) -> tuple[Contact | None, float]:
    """``(first_contact_motion(...), clearance_motion(...))`` of ``trajectory`` against ``motion``
    at the default tolerances and sample step (what the world computes at every step), with the
    arguments checked once and the trajectory's arrays made ready for the compiled kernels once."""
    if not isinstance(motion, PeopleMotion):
        raise ConfigError(f"first_contact_motion: motion must be a PeopleMotion, got {type(motion).__name__}")
    trajectory = _check_trajectory("first_contact_motion", trajectory)
    robot_radius = check_nonnegative("first_contact_motion robot_radius", robot_radius)
    a, b = _window("first_contact_motion", trajectory, motion.start, motion.end)
    track = _KernelTrajectory(trajectory)
    contact = _first_contact_on(track, motion, robot_radius, DEFAULT_TOL)
    return contact, _clearance_on(track, motion, a, b, robot_radius, 0.01, DEFAULT_CLEARANCE_TOL)


@dataclass(frozen=True)
class ContactSpan:
    """Every contact of one window (the continue-after-contact bookkeeping, see :func:`contacts_motion`).

    ``events`` are the contacts that *begin* in the window (a person not touching the robot at
    the window's start, or at the start of a piece of the people's motion, whose disc the robot's
    enters), each certified like :func:`first_contact_motion`; ``contact_time`` is the time in the
    window during which the robot touches anyone, sampled; ``touching`` (Z,) who touches the robot
    at the window's end.
    """

    events: tuple[Contact, ...]
    contact_time: float  # [s]
    touching: np.ndarray  # (Z,) bool


def contacts_motion(
    trajectory: LIPMTrajectory,
    motion: PeopleMotion,
    robot_radius: float,
    touching: np.ndarray | None = None,
    dt: float = 0.01,
    tol: float = DEFAULT_TOL,
) -> ContactSpan:
    """The contacts between the robot disc and people moving along ``motion``, over its span.

    ``touching`` (Z,) marks the people already in contact at the window's start (the previous
    window's :attr:`ContactSpan.touching`; None: those overlapping the robot at the start). A new
    contact is an entry of a person not touching: per piece of the motion, the certified search
    (:func:`first_entry`) is run again from each entry found, the people found so far excluded. A
    person who leaves contact and re-enters it inside one piece (0.1 s in ``fine``) is counted
    once. ``contact_time`` sums the sub-intervals of a uniform grid of step ``<= dt`` over the
    window whose midpoint has an overlap (error below ``dt`` per contact and its end).
    """
    if not isinstance(motion, PeopleMotion):
        raise ConfigError(f"contacts_motion: motion must be a PeopleMotion, got {type(motion).__name__}")
    trajectory = _check_trajectory("contacts_motion", trajectory)
    track = _KernelTrajectory(trajectory)  # the kernels' arrays, once for every search below
    robot_radius = check_nonnegative("contacts_motion robot_radius", robot_radius)
    dt = check_positive("contacts_motion dt", dt)
    a, b = _window("contacts_motion", trajectory, motion.start, motion.end)
    z = len(motion)
    reach = robot_radius + motion.radius

    def overlapping(t: float) -> np.ndarray:
        gap = np.linalg.norm(motion.positions_at(np.array([t]))[0] - trajectory.position(np.array([t]))[0], axis=1)
        return gap < reach

    if touching is None:
        active = overlapping(a) if z else np.zeros(0, dtype=bool)
    else:
        active = np.asarray(touching, dtype=bool).copy()
        if active.shape != (z,):
            raise ConfigError(f"contacts_motion: touching must have shape ({z},), got {active.shape}")
    events: list[Contact] = []
    for k in range(motion.pieces):
        start, end = max(float(motion.times[k]), a), min(float(motion.times[k + 1]), b)
        if end < start:
            continue
        if k > 0:  # who touches at the piece boundary (a person's motion may change there)
            active = active & overlapping(start) if z else active
        origins, velocities, t_ref = motion.origins[k], motion.velocities[k], float(motion.t_ref[k])
        t0 = start
        while z and not np.all(active):
            free = np.nonzero(~active)[0]
            hit = first_entry(
                trajectory, origins[free], velocities[free], np.full(free.size, motion.radius),
                np.zeros(free.size), t_ref, robot_radius, t0, end, tol,
            )
            if hit is None:
                break
            time, j = hit
            person = int(free[j])
            found = _first_contact_pieces(
                track,
                [(time, end, t_ref, origins[person : person + 1], velocities[person : person + 1])],
                motion.radius, robot_radius, tol,
            )
            if found is None:  # the entry found in the subset, measured on the person alone
                found = Contact(time=float(time), person=person, relative_velocity=math.nan,
                                robot_speed=math.nan, normal_speed=math.nan, distance=math.nan)
            events.append(Contact(time=found.time, person=person, relative_velocity=found.relative_velocity,
                                  robot_speed=found.robot_speed, normal_speed=found.normal_speed,
                                  distance=found.distance))
            active[person] = True
            t0 = float(time)
    count = max(1, math.ceil((b - a) / dt - 1e-9))
    grid = np.linspace(a, b, count + 1)
    mid = 0.5 * (grid[:-1] + grid[1:])
    if z:
        gaps = np.linalg.norm(motion.positions_at(mid) - trajectory.position(mid)[:, None, :], axis=2)
        busy = np.any(gaps < reach, axis=1)
        contact_time = float(np.sum(np.diff(grid)[busy]))
        touching_end = overlapping(b)
        for event in events:  # an entry found at the very end (within the search tolerance)
            if event.time >= b - tol:
                touching_end[event.person] = True
    else:
        contact_time = 0.0
        touching_end = np.zeros(0, dtype=bool)
    return ContactSpan(events=tuple(events), contact_time=contact_time, touching=touching_end)
