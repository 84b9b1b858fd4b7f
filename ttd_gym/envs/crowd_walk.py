"""``ttd_gym/CrowdWalk-v0``: a LIPM biped walking through a crowd under a walking MPC.

The environment wraps a :class:`~ttd_gym.world.World` (robot plant, crowd model, perception,
contacts: the one simulation loop), configured by a frozen :class:`~ttd_gym.envs.EnvConfig`, and
delegates locomotion to a :class:`~ttd_gym.control.WalkingController` (MPC_PS or MPC_TTD from
``baselines``). The agent only adjusts the MPC's reference velocity; the zero action is exactly the
plain MPC baseline of the paper.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from ttd_gym.config import CrowdConfig, Discretisation, RobotConfig
from ttd_gym.control import ControlStep, WalkingController, controller_names, make_controller
from ttd_gym.crowd import Crowd
from ttd_gym.envs.env_config import MAX_OBSERVED_ZONES, REWARD_WEIGHTS, EnvConfig
from ttd_gym.envs.observation import (
    OBSERVATION_FIELDS,
    VIOLATION_CAP,
    ZONE_FIELDS,
    Snapshot,
    ZoneSlots,
    build_observation,
    observation_bounds,
)
from ttd_gym.errors import ConfigError, SimulationError
from ttd_gym.geometry import contacts_motion
from ttd_gym.robot.gait import DOUBLE_SUPPORT, LEFT
from ttd_gym.robot.plan import Plan
from ttd_gym.robot.plant import RobotState
from ttd_gym.validation import check_choice, finite_pair, unknown_key_error
from ttd_gym.world import PeopleBurden, World, WorldStep
from ttd_gym.zones import DangerZones

__all__ = ["CrowdWalkEnv", "OBSERVATION_FIELDS", "ZONE_FIELDS", "REWARD_WEIGHTS", "EnvConfig", "MAX_OBSERVED_ZONES"]

_RENDER_MODES = ("rgb_array", "human")
_SUPPORT_NAMES = {LEFT: "left", DOUBLE_SUPPORT: "double"}
_NO_SLOTS = ZoneSlots(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0))  # no zone observed
for _array in (_NO_SLOTS.rel, _NO_SLOTS.velocities, _NO_SLOTS.radii, _NO_SLOTS.growth):
    _array.setflags(write=False)
del _array


class _Constants(NamedTuple):
    """What :meth:`CrowdWalkEnv._constants` derives from one ``EnvConfig``."""

    config: EnvConfig
    weights: dict[str, float]
    progress_scale: float
    horizon_time: float
    max_steps: int


class CrowdWalkEnv(gym.Env[np.ndarray, np.ndarray]):
    """A biped robot (LIPM, HRP-2) walking through a blind crowd, driven by a walking MPC.

    ## Description

    Implements the simulated protocol of Ciocca, Wieber and Fraichard, "Time to Danger, an
    Alternative to Passive Safety for the Locomotion of a Biped Robot in a Crowd" (IROS 2023).
    The robot starts at rest at the origin and walks along +x through a crowd of ``crowd_size``
    people who walk towards it at constant velocity and never react (a *blind crowd*; reactive
    people with ``crowd_model="orca"`` or ``"social_force"``). People are
    perceived only inside the field of view (a disc of ``fov_radius`` around the CoM), with
    position/velocity errors, as *danger zones* that grow with time. Every sampling period ``T``
    (0.1 s for the ``fine`` preset, 1 s for ``paper``) a walking controller (MPC_TTD by default,
    or MPC_PS) plans ``N`` intervals ahead from the perceived zones and the plant applies the first
    interval exactly; collisions are checked in continuous time against the *true* people.

    The agent's action only adjusts the controller's reference velocity, so any policy inherits the
    MPC's balance guarantees. With the zero action the environment reproduces the plain MPC
    baseline exactly.

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: the reference velocity handed to the controller is
    ``v_ref = reference_velocity + max_adjustment * clip(action, -1, 1)`` [m/s]. Out-of-range
    actions are clipped (the action penalty uses the clipped action); NaN or infinite actions raise
    :class:`~ttd_gym.errors.ConfigError`.

    ## Observation Space

    ``Box(low, high, (16 + 7 K,), float32)`` with ``K = observed_zones``. Positions are in the world
    frame (x forward), relative to the CoM or to the support centre. Values outside the bounds are
    clipped (the bounds are generous; see ``docs/env.md``).

    | index | field | unit / range |
    |---|---|---|
    | 0-1 | CoM velocity (x, y) | m/s, clipped to ±3 |
    | 2-3 | CoM minus the support centre (stance foot, or middle of both feet) | m, ±2 |
    | 4-5 | capture point minus the support centre | m, ±3 |
    | 6-7 | reference velocity applied over the last interval (``reference_velocity`` at reset) | m/s, nominal ± max(``max_adjustment``, 0.01) |
    | 8 | support: +1 left foot, -1 right foot, 0 standing double support | [-1, 1] |
    | 9 | time / ``max_time`` | [0, 1] |
    | 10 | TTD of the plan followed over the last interval, ``min(TTD, N T) / (N T)`` (1 at reset) | [0, 1] |
    | 11 | 1 if that TTD is +inf (also at reset, before any plan) | {0, 1} |
    | 12 | 1 if the controller fell back on its previous plan | {0, 1} |
    | 13 | first level's optimal violation, ``min(log1p(v), 20)`` (NaN = not solved -> 20) | [0, 20] |
    | 14 | the same for the sum of the levels between the first and the last (MPC_TTD's collision levels; 0 for MPC_PS, whose collision rows are in level 1) | [0, 20] |
    | 15 | the same for the last level (the objectives) | [0, 20] |
    | 16 + 7 k + 0-1 | zone k: estimated centre minus CoM | m, ±(``fov_radius`` + ``position_error``) |
    | 16 + 7 k + 2-3 | zone k: estimated velocity | m/s, ±3 |
    | 16 + 7 k + 4 | zone k: current radius | m, [0, R_person + ``position_error``] |
    | 16 + 7 k + 5 | zone k: radius growth rate | m/s, [0, max(``velocity_error``, 0.01)] |
    | 16 + 7 k + 6 | zone k: 1 if present, 0 for an empty slot (all fields 0) | {0, 1} |

    The K slots hold the zones perceived at the current instant, nearest centre first (ties by
    person index); beyond K zones the farthest are left out.

    ## Rewards

    The reward is the sum of named terms, each exposed in ``info["rewards"]``; weights are the
    ``reward_weights`` argument (defaults in :data:`REWARD_WEIGHTS`):

    * ``progress`` = ``w_progress * Δx / (max(|reference_velocity|, 0.1) * T)``: forward progress of
      the CoM over the step, 1 per step when walking at the nominal reference speed along +x;
    * ``collision`` = ``-w_collision`` if the robot touched a person during the step, else 0;
    * ``ttd`` = ``w_ttd * min(TTD, N T) / (N T)`` for the plan followed over the step;
    * ``action`` = ``-w_action * mean(clip(action, -1, 1) ** 2)``.

    ``info["cost"]`` is 1.0 on a step with a collision, else 0.0 (Safety-Gymnasium's convention).

    ## Starting State

    The robot stands at rest at the origin in double support, its CoM between its feet. The crowd is
    drawn by :func:`~ttd_gym.crowd.generate_crowd` from ``self.np_random`` (people uniform over a
    10 x 8 m area 4 to 14 m ahead, outside the field of view, walking at -0.5 m/s along x), unless
    ``reset(options={"crowd": crowd})`` supplies one. Perception errors are drawn from the same
    generator at every instant, for every person, so the stream is the same whatever the policy.

    ## Episode End

    * Termination: at the first collision (``‖c(t) − z(t)‖ < R_robot + R_person`` at any time of
      the step, true positions), unless ``continue_after_collision=True``.
    * Truncation: after ``ceil(max_time / T)`` steps (200 for ``fine``, 20 for ``paper`` with the
      default 20 s). The registry sets no ``max_episode_steps``: the environment truncates itself.

    ## Arguments

    * ``controller``: ``"mpc_ttd"`` (default), ``"mpc_ps"`` or a
      :class:`~ttd_gym.control.WalkingController` object (owned by this environment from then on).
    * ``preset``: ``"fine"`` (default, T = 0.1 s), ``"paper"`` (T = 1 s) or a
      :class:`~ttd_gym.config.Discretisation`.
    * ``crowd_size``: number of people Z (default: ``crowd_config.size``, 16).
    * ``position_error`` [m], ``velocity_error`` [m/s]: perception error magnitudes (default 0).
    * ``error_model``: ``"fixed"`` (exact magnitudes, the paper) or ``"disc"`` (uniform in the disc).
    * ``max_adjustment`` [m/s]: scale of the action (default 0.3).
    * ``reference_velocity`` [m/s]: the nominal reference (default (0.5, 0.0)).
    * ``max_time`` [s]: episode length (default 20).
    * ``observed_zones``: number K of zone slots (default 8).
    * ``continue_after_collision``: keep going after a collision (default False).
    * ``reward_weights``: dict overriding some of ``progress``, ``collision``, ``ttd``, ``action``.
    * ``robot``: a :class:`~ttd_gym.config.RobotConfig` (default HRP-2).
    * ``crowd_config``: a :class:`~ttd_gym.config.CrowdConfig` (default: the paper's scenario).
    * ``fov_radius`` [m]: field of view radius (default 4).
    * ``render_mode``: None, ``"rgb_array"`` or ``"human"``.
    * ``crowd_model``: how the true people move: ``"blind"`` (default, the paper's crowd),
      ``"orca"`` or ``"social_force"`` (people who react to the robot; see
      :mod:`ttd_gym.crowd_models` and ``docs/world.md``). The robot's perception is unchanged: it
      still models every person as moving at constant velocity.
    * ``crowd_params``: dict of the crowd model's parameters (e.g. ``{"awareness": 0.5}``);
      unknown names raise with the known ones.
    * ``controller_options``: keyword arguments of the named controller's factory, e.g.
      ``{"solver": "sequential"}`` for the MPC's solver backend (default ``"activeset"``;
      ``"sequential"`` and ``"daqp"`` reproduce the results made while they were the default;
      see ``docs/solver.md``).

    Every invalid argument raises :class:`~ttd_gym.errors.ConfigError` naming it.

    ## Info

    ``time, com, com_velocity, cop, support_foot, reference_velocity, ttd, collision, fallback,
    solver_status, solver_retried, violations, clearance, rewards, cost, collision_count``;
    on a step with a collision also ``collision_time, relative_velocity, robot_speed,
    normal_speed, person``; with ``continue_after_collision=True`` also ``contacts_begun`` (contacts
    that began in the step: a person not touching the robot whose disc it enters, certified),
    ``contact_time`` [s] (time in the step during which the robot touches anyone, sampled every
    10 ms) and ``max_closing_speed`` [m/s] (the largest closing speed of the contacts begun, 0 if
    none), from :func:`ttd_gym.geometry.contacts_motion`. Wall-clock measurements are not simulated content and are not in
    ``info`` (so two seeded runs compare equal): the controller's solve time of the last step is
    ``env.unwrapped.last_timing["solve_time"]`` [s].

    ## Version History

    * v0: initial version; ``crowd_model``/``crowd_params`` added (the default, ``"blind"``, keeps
      every episode bit for bit); ``info["solve_time"]`` moved to ``last_timing``;
      ``controller_options`` added, and the MPC's default solver became ``"sequential"`` (exact;
      ``controller_options={"solver": "daqp"}`` gives the earlier episodes), then ``"activeset"``
      (2026-12-17: the same first QP, then a compiled active-set method; ``{"solver":
      "sequential"}`` gives the episodes of 2026-12-16).
    """

    metadata: dict[str, Any] = {"render_modes": list(_RENDER_MODES), "render_fps": 10}

    def __init__(
        self,
        controller: str | WalkingController = "mpc_ttd",
        preset: str | Discretisation = "fine",
        crowd_size: int | None = None,
        position_error: float = 0.0,
        velocity_error: float = 0.0,
        error_model: str = "fixed",
        max_adjustment: float = 0.3,
        reference_velocity: tuple[float, float] = (0.5, 0.0),
        max_time: float = 20.0,
        observed_zones: int = 8,
        continue_after_collision: bool = False,
        reward_weights: Mapping[str, float] | None = None,
        robot: RobotConfig | None = None,
        crowd_config: CrowdConfig | None = None,
        fov_radius: float = 4.0,
        render_mode: str | None = None,
        crowd_model: str = "blind",
        crowd_params: Mapping[str, Any] | None = None,
        controller_options: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if controller_options is not None and not isinstance(controller_options, Mapping):
            raise ConfigError(f"controller_options must be a mapping of keyword arguments of the "
                              f"controller's factory, got {controller_options!r}")
        if isinstance(controller, str):
            check_choice("controller", controller, controller_names())
            try:
                self.controller: WalkingController = make_controller(controller, **dict(controller_options or {}))
            except TypeError as error:  # an argument the factory does not take
                raise ConfigError(f"controller_options {dict(controller_options or {})!r} do not fit the "
                                  f"controller {controller!r}: {error}") from None
        elif controller_options:
            raise ConfigError("controller_options only apply to a controller given by name; configure "
                              f"a controller object itself (got options {dict(controller_options)!r})")
        elif isinstance(controller, WalkingController):
            self.controller = controller
        else:
            raise ConfigError(
                f"controller must be one of {controller_names()} or a WalkingController object, "
                f"got {controller!r}"
            )
        self.config: EnvConfig = EnvConfig.from_arguments(
            preset=preset, crowd_size=crowd_size, position_error=position_error, velocity_error=velocity_error,
            error_model=error_model, max_adjustment=max_adjustment, reference_velocity=reference_velocity,
            max_time=max_time, observed_zones=observed_zones, continue_after_collision=continue_after_collision,
            reward_weights=reward_weights, robot=robot, crowd_config=crowd_config, fov_radius=fov_radius,
            crowd_model=crowd_model, crowd_params=crowd_params,
        )
        if render_mode is not None and (not isinstance(render_mode, str) or render_mode not in _RENDER_MODES):
            raise ConfigError(
                f"render_mode must be one of {[None, *_RENDER_MODES]}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.world = World(self.config.world)
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.period}
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        low, high = observation_bounds(self.config)
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self._low = self.observation_space.low.astype(np.float64)
        self._high = self.observation_space.high.astype(np.float64)
        self._reference = np.array(self.config.reference_velocity)
        self._reference.setflags(write=False)

        # --- episode state (set by reset) ---
        self._configured = False
        self._started = False
        self._last: ControlStep | None = None
        self._v_ref = self._reference.copy()
        self._steps = 0
        self._done = False
        self._collision_count = 0
        self._touching: np.ndarray | None = None  # continue_after_collision: who touches the robot now
        self._contacts: tuple[int, float, float] = (0, 0.0, 0.0)  # (begun, time [s], worst closing [m/s])
        self._renderer: Any = None
        self._derived: _Constants | None = None  # _constants()'s cache
        self._cop_trail: list[np.ndarray] = []
        self._footsteps: list[np.ndarray] = []
        #: Wall-clock timings of the last step (not simulated content, so not in ``info``).
        self.last_timing: dict[str, float] = {"solve_time": 0.0}

    # ---------------------------------------------------------------------------------------------
    # The configuration, as attributes (read-only views of ``self.config``)
    # ---------------------------------------------------------------------------------------------
    discretisation = property(lambda self: self.config.discretisation, doc="The sampling (Discretisation).")
    robot = property(lambda self: self.config.robot, doc="The robot (RobotConfig).")
    crowd_config = property(lambda self: self.config.crowd, doc="The crowd scenario generator (CrowdConfig).")
    perception = property(lambda self: self.config.perception, doc="Field of view and errors (PerceptionConfig).")
    max_adjustment = property(lambda self: self.config.max_adjustment, doc="Scale of the action [m/s].")
    reference_velocity = property(lambda self: self._reference, doc="Nominal reference velocity [m/s] (read-only).")
    max_time = property(lambda self: self.config.max_time, doc="Episode length [s].")
    observed_zones = property(lambda self: self.config.observed_zones, doc="Zone slots K.")
    continue_after_collision = property(lambda self: self.config.continue_after_collision)
    reward_weights = property(lambda self: self.config.weights, doc="Reward weights (a copy).")
    period = property(lambda self: self.config.period, doc="Sampling period T [s].")
    horizon_time = property(lambda self: self.config.horizon_time, doc="MPC horizon N T [s].")
    max_steps = property(lambda self: self.config.max_steps, doc="Steps before truncation.")
    plant = property(lambda self: self.world.plant, doc="The robot plant (the world's).")
    crowd_model = property(lambda self: self.config.crowd_model.name, doc="Name of the crowd model.")

    # ---------------------------------------------------------------------------------------------
    # Gymnasium API
    # ---------------------------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode; ``options={"crowd": Crowd}`` replaces the drawn crowd."""
        super().reset(seed=seed)
        crowd: Crowd | None = None
        if options is not None:
            if not isinstance(options, Mapping):
                raise ConfigError(f"options must be a dict or None, got {options!r}")
            for key in options:
                if key != "crowd":
                    raise unknown_key_error("reset option", key, ("crowd",))
            if "crowd" in options:
                crowd = options["crowd"]
                if not isinstance(crowd, Crowd):
                    raise ConfigError(f"options['crowd'] must be a ttd_gym.crowd.Crowd, got {crowd!r}")
        if not self._configured:
            self.controller.configure(self.robot, self.discretisation)
            self._configured = True
        self.controller.reset()
        self.world.reset(self.np_random, crowd)
        self._started = True
        self._last = None
        self._v_ref = self._reference.copy()
        self._steps = 0
        self._done = False
        self._collision_count = 0
        self._touching = None
        self._contacts = (0, 0.0, 0.0)
        self.last_timing = {"solve_time": 0.0}
        state = self.world.state
        if self.render_mode is not None:
            self._cop_trail = [self.plant.cop(state)]
            self._footsteps = [foot.copy() for foot in state.feet]
        info = self._info(
            contact=None,
            clearance_value=self.world.point_clearance(),
            rewards={name: 0.0 for name in REWARD_WEIGHTS},
        )
        if self.render_mode == "human":
            self.render()
        return self._observation(), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Advance one sampling period with the reference velocity adjusted by ``action``."""
        self._require_reset()
        if self._done:
            raise SimulationError("CrowdWalkEnv.step() called after the episode ended; call reset()")
        a = _action_array(action)
        if a.shape != (2,):
            raise ConfigError(f"action must have shape (2,), got shape {a.shape}")
        if not finite_pair(a):
            raise ConfigError(f"action must be finite, got {a.tolist()!r}")
        # (np.clip's values: with the bounds +-1 and a finite action, max-then-min selects the
        # same entries, in half the time)
        clipped = np.minimum(np.maximum(a, -1.0), 1.0)
        v_ref = self._reference + self.config.max_adjustment * clipped

        state = self.world.state
        result: WorldStep = self.world.step(self.controller, v_ref)
        cs, contact = result.control, result.contact
        new_state = self.world.state
        self._last, self._v_ref = cs, v_ref
        self.last_timing = {"solve_time": float(cs.solve_time)}
        self._steps += 1
        if contact is not None:
            self._collision_count += 1
        if self.continue_after_collision:
            span = contacts_motion(result.interval, result.people, self.robot.radius, self._touching)
            self._touching = span.touching
            speeds = [e.normal_speed for e in span.events]
            self._contacts = (len(span.events), span.contact_time, max(speeds) if speeds else 0.0)
        if self.render_mode is not None:
            self._cop_trail.append(self.plant.cop(new_state))
            if cs.landing is not None:
                self._footsteps.append(np.asarray(cs.landing, dtype=np.float64).copy())

        rewards = self._rewards(state, new_state, cs, clipped, contact is not None)
        terminated = contact is not None and not self.continue_after_collision
        truncated = (not terminated) and self._steps >= self._constants().max_steps
        self._done = terminated or truncated
        info = self._info(contact=contact, clearance_value=result.clearance, rewards=rewards)
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(sum(rewards.values())), terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """An RGB frame (``rgb_array``), or draw it in a window (``human``; None returned)."""
        if self.render_mode is None:
            gym.logger.warn(
                "CrowdWalkEnv.render() called without a render_mode; pass render_mode='rgb_array' "
                "or 'human' to the constructor"
            )
            return None
        if not self._started:
            raise SimulationError("CrowdWalkEnv.render() called before reset()")
        from ttd_gym.rendering import CrowdRenderer, Scene

        if self._renderer is None:
            self._renderer = CrowdRenderer()
        frame = self._renderer.draw(self._scene(Scene))
        if self.render_mode == "human":
            self._renderer.show(frame, fps=self.metadata["render_fps"])
            return None
        return frame

    def close(self) -> None:
        """Release the renderer (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # matplotlib figures and windows do not travel
        return state

    # ---------------------------------------------------------------------------------------------
    # Read-only views of the episode (for evaluation code and tests)
    # ---------------------------------------------------------------------------------------------
    @property
    def robot_state(self) -> RobotState | None:
        """The robot's state now (None before the first reset)."""
        return self.world.state

    @property
    def crowd(self) -> Crowd | None:
        """The episode's crowd at t = 0 (None before the first reset); with a reactive crowd
        model the people's true state now is :meth:`people_positions` / :meth:`people_velocities`."""
        return self.world.crowd

    def people_positions(self) -> np.ndarray:
        """The true people's centres (Z, 2) [m] now."""
        return self.world.people_positions()

    def people_velocities(self) -> np.ndarray:
        """The true people's velocities (Z, 2) [m/s] now."""
        return self.world.people_velocities()

    def people_burden(self) -> PeopleBurden:
        """The burden the robot put on the people so far (zero for the blind crowd)."""
        return self.world.burden()

    @property
    def zones(self) -> DangerZones | None:
        """The danger zones perceived now."""
        return self.world.zones

    @property
    def last_control(self) -> ControlStep | None:
        """The controller's decision of the last step (None right after reset)."""
        return self._last

    # ---------------------------------------------------------------------------------------------
    # Internals
    # ---------------------------------------------------------------------------------------------
    def _require_reset(self) -> tuple[RobotState, Crowd, DangerZones]:
        state, crowd, zones = self.world.state, self.world.crowd, self.world.zones
        if not self._started or state is None or crowd is None or zones is None:
            raise SimulationError("CrowdWalkEnv used before reset(); call reset() first")
        return state, crowd, zones

    def _constants(self) -> _Constants:
        """The configuration's derived values used at every step, computed once per ``config``."""
        constants = self._derived
        if constants is None or constants.config is not self.config:
            config = self.config
            constants = self._derived = _Constants(
                config, config.weights, config.progress_scale, config.horizon_time, config.max_steps
            )
        return constants

    def _observation(self) -> np.ndarray:
        state, _, zones = self._require_reset()
        plant = self.world.plant
        centre = plant.support_centre(state)
        side = plant.stance_foot(state)
        support = 0.0 if side == DOUBLE_SUPPORT else (1.0 if side == LEFT else -1.0)
        cs = self._last
        if cs is None:
            ttd_scaled, ttd_inf, fallback, viol = 1.0, 1.0, 0.0, (0.0, 0.0, 0.0)
        else:
            horizon_time = self._constants().horizon_time
            ttd_inf = 1.0 if math.isinf(cs.ttd) else 0.0
            ttd_scaled = min(max(cs.ttd, 0.0), horizon_time) / horizon_time
            fallback = 1.0 if cs.fallback else 0.0
            viol = _violation_summary(cs.violations)
        snapshot = Snapshot(
            velocity=state.velocity,
            com_rel_support=state.position - centre,
            capture_rel_support=plant.capture_point(state) - centre,
            reference_velocity=self._v_ref,
            support=support,
            time_fraction=min(state.time / self.config.max_time, 1.0),
            ttd_scaled=ttd_scaled,
            ttd_infinite=ttd_inf,
            fallback=fallback,
            violations=viol,
        )
        k = self.config.observed_zones
        if len(zones) and k:
            rel = zones.centres - state.position
            order = np.lexsort((zones.ids, np.hypot(rel[:, 0], rel[:, 1])))[:k]
            slots = ZoneSlots(
                rel=rel[order],
                velocities=zones.velocities[order],
                radii=(zones.radii + zones.growth * (state.time - zones.time))[order],
                growth=zones.growth[order],
            )
        else:
            slots = _NO_SLOTS
        obs = build_observation(snapshot, slots, k)
        return obs.clip(self._low, self._high, out=obs).astype(np.float32)

    def _rewards(
        self, before: RobotState, after: RobotState, cs: ControlStep, action: np.ndarray, collided: bool
    ) -> dict[str, float]:
        constants = self._constants()
        w, horizon_time = constants.weights, constants.horizon_time
        ttd_scaled = min(max(cs.ttd, 0.0), horizon_time) / horizon_time
        return {
            "progress": w["progress"] * float(after.position[0] - before.position[0]) / constants.progress_scale,
            "collision": -w["collision"] if collided else 0.0,
            "ttd": w["ttd"] * ttd_scaled,
            "action": -w["action"] * float(np.add.reduce(action * action) / action.size),  # mean(action ** 2)
        }

    def _info(self, contact: Any, clearance_value: float, rewards: dict[str, float]) -> dict[str, Any]:
        state, _, _ = self._require_reset()
        cs = self._last
        side = self.plant.stance_foot(state)
        info: dict[str, Any] = {
            "time": float(state.time),
            "com": state.position.copy(),
            "com_velocity": state.velocity.copy(),
            "cop": self.plant.cop(state),
            "support_foot": _SUPPORT_NAMES.get(side, "right"),
            "reference_velocity": self._v_ref.copy(),
            "ttd": float(cs.ttd) if cs is not None else math.inf,
            "collision": contact is not None,
            "fallback": bool(cs.fallback) if cs is not None else False,
            "solver_status": str(cs.status) if cs is not None else "not_run",
            "solver_retried": bool(cs.extras.get("retried", False)) if cs is not None else False,
            "violations": (
                np.array(cs.violations, dtype=np.float64)
                if cs is not None
                else np.full(len(self.controller.level_names), np.nan)
            ),
            "clearance": float(clearance_value),
            "rewards": dict(rewards),
            "cost": 1.0 if contact is not None else 0.0,
            "collision_count": self._collision_count,
        }
        if self.continue_after_collision:
            begun, contact_time, closing = self._contacts
            info["contacts_begun"] = int(begun)
            info["contact_time"] = float(contact_time)
            info["max_closing_speed"] = float(closing)
        if contact is not None:
            info["collision_time"] = float(contact.time)
            info["relative_velocity"] = _plain(contact.relative_velocity)
            info["robot_speed"] = _plain(contact.robot_speed)
            info["normal_speed"] = _plain(contact.normal_speed)
            info["person"] = int(contact.person)
        return info

    def _scene(self, scene_type: Any) -> Any:
        state, crowd, zones = self._require_reset()
        plan_path = None
        if self._last is not None:
            plan_path = _plan_path(self._last.plan, state.time)
        centres, radii = zones.at(state.time)
        return scene_type(
            time=float(state.time),
            com=state.position.copy(),
            feet=state.feet.copy(),
            stance=int(self.plant.stance_foot(state)),
            robot_radius=self.robot.radius,
            fov_radius=self.perception.fov_radius,
            cop_trail=np.array(self._cop_trail).reshape(-1, 2),
            footsteps=np.array(self._footsteps).reshape(-1, 2),
            sole_size=self.robot.sole_size,
            people=self.world.people_positions().reshape(-1, 2),
            people_velocities=self.world.people_velocities().copy(),
            person_radius=crowd.radius,
            zone_centres=centres.reshape(-1, 2),
            zone_radii=radii.reshape(-1),
            zone_velocities=zones.velocities.copy(),
            plan_path=plan_path,
            reference_velocity=self._v_ref.copy(),
            ttd=self._last.ttd if self._last is not None else math.inf,
            collision_count=self._collision_count,
            controller=str(getattr(self.controller, "name", type(self.controller).__name__)),
        )


def _action_array(action: Any) -> np.ndarray:
    """``action`` as a float64 array; ConfigError for strings, mappings, complex or object values."""
    raw = np.asarray(action) if not isinstance(action, (str, bytes, Mapping)) else None
    if raw is None or raw.dtype.kind not in "biuf":
        raise ConfigError(f"action must be 2 real numbers (array of shape (2,)), got {action!r}")
    return raw.astype(np.float64)


def _scale_violation(x: float) -> float:
    """``min(log1p(max(x, 0)), cap)``; NaN -> cap."""
    if math.isnan(x):
        return VIOLATION_CAP
    return min(math.log1p(max(x, 0.0)), VIOLATION_CAP)


def _violation_summary(violations: np.ndarray) -> tuple[float, float, float]:
    """(first level, sum of the middle levels, last level), log1p-scaled, capped; NaN -> cap."""
    v = np.asarray(violations, dtype=np.float64).reshape(-1)
    if v.size == 0:
        return (0.0, 0.0, 0.0)
    middle = float(np.add.reduce(v[1:-1])) if v.size > 2 else 0.0  # np.sum's reduction
    first, last = float(v[0]), float(v[-1])
    return (_scale_violation(first), _scale_violation(middle), _scale_violation(last) if v.size > 1 else 0.0)


def _plan_path(plan: Plan, now: float, samples: int = 60) -> np.ndarray:
    """The plan's CoM path (S, 2) from ``now`` to its end (its last CoM once it is exhausted)."""
    if plan.horizon == 0 or plan.times[-1] <= now:
        return plan.com[-1:, 0, :].copy()
    trajectory = plan.trajectory()
    return trajectory.position(np.linspace(max(trajectory.start, now), trajectory.end, samples))


def _plain(value: Any) -> float | np.ndarray:
    """A contact quantity as a float (scalar) or a copied float array (vector)."""
    array = np.asarray(value, dtype=np.float64)
    return float(array) if array.ndim == 0 else array.copy()
