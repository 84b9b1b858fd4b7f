"""The simulated world: plant, crowd model, perception and contacts, one sampling interval at a time.

:class:`World` is the one simulation loop of the project (the environment, the evaluation harness
through it, the tests and the benchmarks drive it). One :meth:`World.step`:

1. the controller plans from the robot's state and the danger zones perceived at ``t_i``;
2. the plant applies the first interval exactly (the robot's CoM trajectory over ``[t_i, t_i + T]``);
3. the crowd model moves the true people over the same interval, seeing the robot's motion (a
   reactive model reacts to it at internal steps <= 0.1 s; their motion is piecewise linear);
4. the first contact and the clearance are found against the true people, in continuous time;
5. the robot perceives the people at ``t_i + T`` (field of view, errors: danger zones).

The perception errors come from the generator handed to :meth:`World.reset` (the environment's
``np_random``), in the same order for every crowd model, so the blind crowd's episodes are those of
the code before crowd models existed, bit for bit. The people's burden (deviation from their free
motion and delay, :class:`PeopleBurden`) is accumulated at every piece boundary, where it is exact
(the distance between two linear motions is convex on a piece, its maximum is at an end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ttd_gym.config import PRESETS, CrowdConfig, Discretisation, PerceptionConfig, RobotConfig
from ttd_gym.control import ControlStep, WalkingController
from ttd_gym.crowd import Crowd, check_generator, generate_crowd
from ttd_gym.crowd_models import (
    CrowdModel,
    CrowdModelConfig,
    PeopleMotion,
    crowd_model_config,
    make_crowd_model,
)
from ttd_gym.crowd_models.blind import BlindConfig, BlindCrowd
from ttd_gym.errors import ConfigError, SimulationError
from ttd_gym.geometry import Contact, contact_and_clearance_motion
from ttd_gym.perception import perceive_people
from ttd_gym.robot.lipm import LIPMTrajectory
from ttd_gym.robot.plant import Plant, RobotState
from ttd_gym.zones import DangerZones

__all__ = ["PeopleBurden", "World", "WorldConfig", "WorldStep"]

#: [m] deviation above which a person counts as affected (people who never reacted sit at rounding
#: level, ~1e-15 m, once pieces are referred to their own start)
_AFFECTED = 1e-9


@dataclass(frozen=True)
class WorldConfig:
    """Everything that defines the simulated world (robot, sampling, crowd, perception, crowd model)."""

    robot: RobotConfig = field(default_factory=RobotConfig)
    discretisation: Discretisation = field(default_factory=lambda: PRESETS["fine"])
    crowd: CrowdConfig = field(default_factory=CrowdConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    crowd_model: CrowdModelConfig = field(default_factory=BlindConfig)  # its class's ``name`` is the model

    def __post_init__(self) -> None:
        for name, kind in (("robot", RobotConfig), ("discretisation", Discretisation), ("crowd", CrowdConfig),
                           ("perception", PerceptionConfig), ("crowd_model", CrowdModelConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ConfigError(f"WorldConfig.{name} must be a {kind.__name__}, got {getattr(self, name)!r}")
        crowd_model_config(self.crowd_model.name, self.crowd_model)  # a registered model's own config

    @property
    def crowd_model_name(self) -> str:
        """The registry name of the crowd model."""
        return self.crowd_model.name


@dataclass(frozen=True, eq=False)
class WorldStep:
    """What happened over one sampling interval."""

    control: ControlStep  # the controller's decision at the start of the interval
    interval: LIPMTrajectory  # the robot's applied motion over the interval
    people: PeopleMotion  # the true people's motion over the interval
    contact: Contact | None  # the first contact in the interval, if any
    clearance: float  # [m] minimum surface distance over the interval (exact to 1e-9 m)


@dataclass(frozen=True)
class PeopleBurden:
    """The burden the robot put on the people so far, against their free (blind) motion.

    ``deviation`` of a person at time t: ``||z(t) - (z_0 + v0 t)||``; ``delay``: the free progress
    along the preferred direction minus the actual progress, divided by the preferred speed. All
    zero for the blind crowd.
    """

    mean_max_deviation: float  # [m] mean over people of each person's largest deviation
    max_deviation: float  # [m] the largest deviation of anyone
    mean_delay: float  # [s] mean over people of their delay now
    max_delay: float  # [s] the largest delay of anyone now
    affected: int  # [-] people who deviated more than 1e-9 m from their free motion at some instant


class World:
    """One simulated world; see the module docstring."""

    def __init__(self, config: WorldConfig | None = None) -> None:
        self.config = WorldConfig() if config is None else config
        if not isinstance(self.config, WorldConfig):
            raise ConfigError(f"World needs a WorldConfig, got {config!r}")
        self.plant = Plant(self.config.robot, self.config.discretisation)
        self.crowd_model: CrowdModel = make_crowd_model(self.config.crowd_model_name, self.config.crowd_model)
        self._rng: np.random.Generator | None = None
        self._state: RobotState | None = None
        self._crowd: Crowd | None = None
        self._zones: DangerZones | None = None

    # --- episode ---------------------------------------------------------------------------------
    def reset(self, rng: np.random.Generator, crowd: Crowd | None = None) -> DangerZones:
        """Start an episode: draw the crowd from ``rng`` (unless given), stand the robot at the
        origin, perceive; returns the zones perceived at ``t = 0``."""
        rng = check_generator("World.reset rng", rng)
        if crowd is None:
            crowd = generate_crowd(
                self.config.crowd, rng, fov_radius=self.config.perception.fov_radius, robot_position=(0.0, 0.0)
            )
        elif not isinstance(crowd, Crowd):
            raise ConfigError(f"World.reset crowd must be a ttd_gym.crowd.Crowd, got {crowd!r}")
        self._rng = rng
        self._crowd = crowd
        self.crowd_model.reset(crowd, self.config.robot.radius)
        self._state = self.plant.initial_state((0.0, 0.0))
        z = len(crowd)
        self._max_deviation = np.zeros(z)
        self._zones = self._perceive()
        return self._zones

    def step(self, controller: WalkingController, reference_velocity: np.ndarray) -> WorldStep:
        """Plan with ``controller`` towards ``reference_velocity`` [m/s] and simulate one interval."""
        state, zones = self._require()
        cs = controller.step(state, zones, reference_velocity)
        if math.isnan(cs.ttd):
            raise SimulationError(f"controller {getattr(controller, 'name', controller)!r} returned a NaN Time to Danger")
        new_state, interval = self.plant.step(state, cs.cop_velocity, cs.landing, cs.advance)
        people = self.crowd_model.advance(interval, interval.start, interval.end)
        contact, clear = contact_and_clearance_motion(interval, people, self.config.robot.radius)
        self._state = new_state
        self._track_burden(people)
        self._zones = self._perceive()
        return WorldStep(cs, interval, people, contact, clear)

    def _perceive(self) -> DangerZones:
        assert self._state is not None and self._crowd is not None and self._rng is not None
        return perceive_people(
            self.crowd_model.positions, self.crowd_model.velocities, self._crowd.radius, self._state.time,
            self._state.position, self.config.perception, self._rng,
        )

    def _require(self) -> tuple[RobotState, DangerZones]:
        if self._state is None or self._zones is None:
            raise SimulationError("World used before reset(); call reset() first")
        return self._state, self._zones

    # --- views ---------------------------------------------------------------------------------
    @property
    def state(self) -> RobotState | None:
        """The robot's state now (None before the first reset)."""
        return self._state

    @property
    def crowd(self) -> Crowd | None:
        """The episode's crowd at ``t = 0`` (positions and preferred velocities)."""
        return self._crowd

    @property
    def zones(self) -> DangerZones | None:
        """The danger zones perceived now."""
        return self._zones

    def people_positions(self) -> np.ndarray:
        """The true people's centres (Z, 2) now."""
        self._require()
        return self.crowd_model.positions

    def people_velocities(self) -> np.ndarray:
        """The true people's velocities (Z, 2) now."""
        self._require()
        return self.crowd_model.velocities

    def point_clearance(self) -> float:
        """Surface distance [m] from the robot disc now to the nearest true person (inf if nobody)."""
        state, _ = self._require()
        assert self._crowd is not None
        if len(self._crowd) == 0:
            return math.inf
        gaps = np.linalg.norm(self.crowd_model.positions - state.position, axis=1)
        return float(np.min(gaps) - self.config.robot.radius - self._crowd.radius)

    # --- the people's burden -------------------------------------------------------------------
    def _free_positions(self, t: np.ndarray) -> np.ndarray:
        assert self._crowd is not None
        return self._crowd.positions + self._crowd.velocities * t[..., None, None]

    def _track_burden(self, people: PeopleMotion) -> None:
        if len(people) == 0 or type(self.crowd_model) is BlindCrowd:
            # the blind crowd's motion is its free motion with the same arithmetic (one piece
            # referred to t = 0, the crowd's own arrays): every deviation is exactly 0
            return
        offset = people.breakpoints() - self._free_positions(people.times)
        deviation = np.sqrt(np.add.reduce(offset * offset, axis=2))  # np.linalg.norm(offset, axis=2)
        self._max_deviation = np.maximum(self._max_deviation, np.maximum.reduce(deviation, axis=0))

    def burden(self) -> PeopleBurden:
        """The people's burden up to now (see :class:`PeopleBurden`)."""
        state, _ = self._require()
        assert self._crowd is not None
        z = len(self._crowd)
        if z == 0:
            return PeopleBurden(0.0, 0.0, 0.0, 0.0, 0)
        preferred = self._crowd.velocities
        speed = np.hypot(preferred[:, 0], preferred[:, 1])
        lag = self._free_positions(np.asarray(state.time)) - self.crowd_model.positions
        with np.errstate(invalid="ignore", divide="ignore"):
            delay = np.where(speed > 0.0, np.sum(lag * preferred, axis=1) / np.where(speed > 0, speed, 1.0) ** 2, 0.0)
        return PeopleBurden(
            mean_max_deviation=float(np.mean(self._max_deviation)),
            max_deviation=float(np.max(self._max_deviation)),
            mean_delay=float(np.mean(delay)),
            max_delay=float(np.max(delay)),
            affected=int(np.count_nonzero(self._max_deviation > _AFFECTED)),
        )
