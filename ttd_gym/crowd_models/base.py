"""What a crowd model is: the people's motion over one sampling interval, piecewise linear.

A crowd model moves the *true* people. Over each sampling interval ``[t_i, t_i + T]`` the world
hands it the robot's applied CoM trajectory (a :class:`~ttd_gym.robot.lipm.LIPMTrajectory`, known
before the people move because the plant applies the whole interval at once) and gets back a
:class:`PeopleMotion`: every person moves along straight pieces, each of constant velocity. Contact
detection (:func:`ttd_gym.geometry.first_contact_motion`) is certified piece by piece, so it is exact
on this motion, and the people's positions are exact at any time.

:class:`ReactiveCrowd` is the common base of the models whose people react to the robot: it owns
the awareness draw, the reaction delay, the perception radius and the internal step (at most
``max_step`` <= 0.1 s, a divisor of the sampling period), and leaves one method to a model, the
velocities of the next internal step.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from ttd_gym.crowd import Crowd
from ttd_gym.errors import ConfigError
from ttd_gym.robot.lipm import LIPMTrajectory
from ttd_gym.validation import check_finite, check_nonnegative, check_positive

__all__ = [
    "CrowdModel",
    "CrowdModelConfig",
    "PeopleMotion",
    "ReactiveConfig",
    "ReactiveCrowd",
    "MAX_INTERNAL_STEP",
]

#: [s] the longest internal step a reactive model may take (both presets).
MAX_INTERNAL_STEP = 0.1
_TIME_SLACK = 1e-9  # [s] rounding allowed when a time is located on the pieces


@dataclass(frozen=True, eq=False)
class PeopleMotion:
    """The people's piecewise-linear motion over ``[times[0], times[-1]]``.

    Piece ``k`` covers ``[times[k], times[k + 1]]``; on it person ``j`` is at
    ``origins[k, j] + velocities[k, j] (t - t_ref[k])``. (The blind crowd is one piece referred to
    ``t = 0``, so that it reproduces the crowd's own arithmetic bit for bit.)
    """

    times: np.ndarray  # [s] (m + 1,) piece boundaries, increasing
    t_ref: np.ndarray  # [s] (m,) reference time of each piece
    origins: np.ndarray  # [m] (m, Z, 2) positions at t_ref
    velocities: np.ndarray  # [m/s] (m, Z, 2) constant on each piece
    radius: float  # [m] R_person

    @property
    def start(self) -> float:
        """Start time [s]."""
        return float(self.times[0])

    @property
    def end(self) -> float:
        """End time [s]."""
        return float(self.times[-1])

    @property
    def pieces(self) -> int:
        """Number of linear pieces."""
        return int(self.t_ref.shape[0])

    def __len__(self) -> int:
        return int(self.origins.shape[1])

    def _piece(self, t: np.ndarray) -> np.ndarray:
        if np.any(t < self.times[0] - _TIME_SLACK) or np.any(t > self.times[-1] + _TIME_SLACK):
            raise ConfigError(
                f"PeopleMotion: times must lie in [{self.start}, {self.end}], got [{np.min(t)}, {np.max(t)}]"
            )
        k = np.searchsorted(self.times, t, side="right") - 1
        return np.clip(k, 0, self.pieces - 1)

    def positions_at(self, t: float | np.ndarray) -> np.ndarray:
        """Centres at absolute time(s) ``t`` [s]: shape ``t.shape + (Z, 2)``."""
        t = np.asarray(t, dtype=np.float64)
        k = self._piece(t)
        return self.origins[k] + self.velocities[k] * (t - self.t_ref[k])[..., None, None]

    def velocities_at(self, t: float | np.ndarray) -> np.ndarray:
        """Velocities at ``t`` (the piece that starts at a boundary wins): ``t.shape + (Z, 2)``."""
        t = np.asarray(t, dtype=np.float64)
        return self.velocities[self._piece(t)]

    def breakpoints(self) -> np.ndarray:
        """Positions (m + 1, Z, 2) at every piece boundary (the ends of each piece)."""
        start = self.origins + self.velocities * (self.times[:-1] - self.t_ref)[:, None, None]
        last = self.origins[-1] + self.velocities[-1] * (self.times[-1] - self.t_ref[-1])
        return np.concatenate([start, last[None]], axis=0)


@dataclass(frozen=True)
class CrowdModelConfig:
    """Base of every crowd model's parameters (a frozen dataclass; ``name`` is the registry name)."""

    name: ClassVar[str] = ""

    def as_dict(self) -> dict[str, Any]:
        """The parameters as a plain dict (JSON values)."""
        return dataclasses.asdict(self)


@runtime_checkable
class CrowdModel(Protocol):
    """What the world needs from a crowd model.

    ``reset`` receives the episode's crowd (the people's positions and *preferred* velocities at
    ``t = 0``); ``advance`` moves them over ``[start, end]`` while the robot follows ``robot``
    (its applied trajectory over that interval) and returns the motion; ``positions``/``velocities``
    are the people's true state at ``time``, the end of the last interval (what perception sees).
    """

    name: str
    config: CrowdModelConfig

    def reset(self, crowd: Crowd, robot_radius: float) -> None:
        """Start an episode with ``crowd`` at ``t = 0``; the robot is a disc of ``robot_radius`` [m]."""

    def advance(self, robot: LIPMTrajectory, start: float, end: float) -> PeopleMotion:
        """Move the people over ``[start, end]`` (one sampling interval) and return their motion."""

    @property
    def time(self) -> float:
        """The time [s] of the people's current state."""

    @property
    def positions(self) -> np.ndarray:
        """True centres (Z, 2) [m] at :attr:`time`."""

    @property
    def velocities(self) -> np.ndarray:
        """True velocities (Z, 2) [m/s] at :attr:`time`."""


@dataclass(frozen=True)
class ReactiveConfig(CrowdModelConfig):
    """Parameters common to the crowd models whose people react to the robot.

    ``awareness`` is the fraction of people who react to the robot at all (drawn per person from
    the crowd itself, see :meth:`ReactiveCrowd.reset`); an aware person starts reacting
    ``reaction_time`` seconds after the robot's centre first comes within ``perception_radius`` of
    its own, and then keeps reacting. ``mutual_avoidance=False`` (default) keeps the paper's people
    who ignore each other, so that the robot is the only difference from the blind crowd (with
    ``awareness=0`` the crowd *is* the blind one, bit for bit). ``max_step`` bounds the internal
    step; the step used is ``T / ceil(T / max_step)``.
    """

    awareness: float = 1.0  # [-] fraction of people aware of the robot, in [0, 1]
    reaction_time: float = 0.5  # [s] delay between seeing the robot and reacting (SPEC §8's tau_h)
    perception_radius: float = 4.0  # [m] centre distance at which a person sees the robot
    mutual_avoidance: bool = False  # people also avoid each other
    max_step: float = MAX_INTERNAL_STEP  # [s] longest internal step, <= 0.1

    def __post_init__(self) -> None:
        a = check_finite(f"{self.name}.awareness", self.awareness)
        if not 0.0 <= a <= 1.0:
            raise ConfigError(f"{self.name}.awareness must be in [0, 1], got {self.awareness!r}")
        check_nonnegative(f"{self.name}.reaction_time", self.reaction_time)
        check_positive(f"{self.name}.perception_radius", self.perception_radius)
        if not isinstance(self.mutual_avoidance, bool):
            raise ConfigError(f"{self.name}.mutual_avoidance must be True or False, got {self.mutual_avoidance!r}")
        step = check_positive(f"{self.name}.max_step", self.max_step)
        if step > MAX_INTERNAL_STEP:
            raise ConfigError(f"{self.name}.max_step must be in (0, {MAX_INTERNAL_STEP}] s, got {self.max_step!r}")


def awareness_uniforms(crowd: Crowd) -> np.ndarray:
    """One uniform in [0, 1) per person, from a generator seeded by the crowd's own arrays.

    Person ``j`` is aware when ``u[j] < awareness``: the draw never touches the environment's
    random stream (perception errors stay those of the blind crowd), both policies of a paired
    comparison meet the same aware people, and the aware set at 0.5 is inside the one at 1.0.
    """
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(crowd.positions, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(crowd.velocities, dtype="<f8").tobytes())
    entropy = int.from_bytes(h.digest()[:16], "little")
    return np.random.default_rng(np.random.SeedSequence(entropy)).random(len(crowd))


class ReactiveCrowd:
    """Base of the reactive models: people on straight segments that change at internal steps.

    Each person ``j`` is on the segment ``origin[j] + velocity[j] (t - t_ref[j])``; a new segment
    starts only when the model changes that person's velocity, so a person who never reacts keeps
    the blind crowd's segment (``crowd.positions[j] + crowd.velocities[j] t``) exactly.
    Subclasses implement :meth:`_new_velocities`.
    """

    name: str = ""
    Config: ClassVar[type[ReactiveConfig]] = ReactiveConfig

    def __init__(self, config: ReactiveConfig) -> None:
        if not isinstance(config, self.Config):
            raise ConfigError(f"crowd model {self.name!r} needs a {self.Config.__name__}, got {config!r}")
        self.config = config
        self._crowd: Crowd | None = None

    # --- state -------------------------------------------------------------------------------
    def reset(self, crowd: Crowd, robot_radius: float) -> None:
        """Start an episode: everyone on their free (blind) segment, awareness drawn from the crowd."""
        if not isinstance(crowd, Crowd):
            raise ConfigError(f"{self.name}.reset: crowd must be a Crowd, got {type(crowd).__name__}")
        self._robot_radius = check_positive(f"{self.name}.reset robot_radius", robot_radius)
        z = len(crowd)
        self._crowd = crowd
        self._preferred = np.array(crowd.velocities, dtype=np.float64)
        self._origin = np.array(crowd.positions, dtype=np.float64)
        self._t_ref = np.zeros(z)
        self._velocity = np.array(crowd.velocities, dtype=np.float64)
        self._aware = awareness_uniforms(crowd) < self.config.awareness
        self._seen_at = np.full(z, math.inf)  # first time the robot came within perception_radius
        self._time = 0.0

    def _require(self) -> Crowd:
        if self._crowd is None:
            raise ConfigError(f"crowd model {self.name!r} used before reset()")
        return self._crowd

    @property
    def time(self) -> float:
        return self._time

    def _positions_at(self, t: float) -> np.ndarray:
        return self._origin + self._velocity * (t - self._t_ref)[:, None]

    @property
    def positions(self) -> np.ndarray:
        self._require()
        return self._positions_at(self._time)

    @property
    def velocities(self) -> np.ndarray:
        self._require()
        return self._velocity.copy()

    @property
    def aware(self) -> np.ndarray:
        """Boolean (Z,): who is aware of the robot in this episode."""
        self._require()
        return self._aware.copy()

    # --- motion ------------------------------------------------------------------------------
    def internal_steps(self, duration: float) -> int:
        """Number of internal steps in an interval of ``duration`` [s]."""
        return max(1, math.ceil(duration / self.config.max_step - 1e-9))

    def advance(self, robot: LIPMTrajectory, start: float, end: float) -> PeopleMotion:
        crowd = self._require()
        z = len(crowd)
        n = self.internal_steps(end - start)
        times = np.linspace(start, end, n + 1)
        times[0], times[-1] = start, end
        t_ref = np.empty((n, z))
        origins = np.empty((n, z, 2))
        velocities = np.empty((n, z, 2))
        robot_states = robot.state(times[:-1])  # (n, 3, 2)
        radius_sq = self.config.perception_radius**2
        for k in range(n):
            s = float(times[k])
            positions = self._positions_at(s)
            c, c_dot = robot_states[k, 0], robot_states[k, 1]
            near = np.sum((positions - c) ** 2, axis=1) <= radius_sq
            self._seen_at = np.where(self._aware & near & np.isinf(self._seen_at), s, self._seen_at)
            reacting = self._seen_at + self.config.reaction_time <= s + 1e-12
            dt = float(times[k + 1] - times[k])
            if np.any(reacting) or self.config.mutual_avoidance:
                new = self._new_velocities(positions, self._velocity, self._preferred, c, c_dot, reacting, dt)
                changed = np.any(new != self._velocity, axis=1)
                if np.any(changed):
                    self._origin = np.where(changed[:, None], positions, self._origin)
                    self._t_ref = np.where(changed, s, self._t_ref)
                    self._velocity = np.where(changed[:, None], new, self._velocity)
            t_ref[k] = self._t_ref
            origins[k] = self._origin
            velocities[k] = self._velocity
        self._time = end
        # merge consecutive internal steps on which nobody changed segment (one piece for a crowd
        # that did not react: the blind crowd's contact search, bit for bit)
        keep = [0] + [k for k in range(1, n) if not (np.array_equal(t_ref[k], t_ref[k - 1])
                                                      and np.array_equal(velocities[k], velocities[k - 1]))]
        bounds = np.append(times[keep], end)
        t_ref, origins, velocities = t_ref[keep], origins[keep], velocities[keep]
        if np.all(t_ref == 0.0):  # nobody has left their free segment: referred to t = 0 as the blind crowd
            return PeopleMotion(bounds, np.zeros(len(keep)), origins, velocities, crowd.radius)
        # per-person reference times -> per-piece origins referred to the piece's start
        starts = bounds[:-1]
        shifted = origins + velocities * (starts[:, None] - t_ref)[..., None]
        return PeopleMotion(bounds, starts.copy(), shifted, velocities, crowd.radius)

    def _new_velocities(
        self,
        positions: np.ndarray,
        velocities: np.ndarray,
        preferred: np.ndarray,
        robot_position: np.ndarray,
        robot_velocity: np.ndarray,
        reacting: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """Velocities (Z, 2) for the next internal step of length ``dt`` [s].

        ``reacting[j]`` says whether person ``j`` reacts to the robot now; a person who does not
        (and, without ``mutual_avoidance``, has nobody else to avoid) must keep ``velocities[j]``
        exactly.
        """
        raise NotImplementedError
