"""The simulated robot: applies one interval of CoP velocity (and a landing footstep) exactly."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ttd_gym.config import Discretisation, RobotConfig
from ttd_gym.errors import ConfigError, SimulationError
from ttd_gym.robot.gait import DOUBLE_SUPPORT, LEFT, RIGHT, Gait
from ttd_gym.robot.lipm import LIPMTrajectory, capture_point, cop
from ttd_gym.robot.lipm import discretisation as lipm_discretisation
from ttd_gym.validation import finite_pair

__all__ = ["RobotState", "Plant", "LEFT", "RIGHT", "DOUBLE_SUPPORT"]


@dataclass(frozen=True, eq=False)
class RobotState:
    """The robot at a sampling instant.

    ``com`` rows are ``c, c_dot, c_ddot`` [m, m/s, m/s^2], columns ``x, y``; ``feet`` rows are the
    left and right foot centres [m] (a swinging foot keeps the position it left). ``phase`` is the
    gait instant (see :mod:`ttd_gym.robot.gait`).
    """

    time: float  # [s]
    com: np.ndarray  # (3, 2)
    feet: np.ndarray  # (2, 2) left, right
    phase: int  # [-] gait instant

    def __post_init__(self) -> None:
        com = np.array(self.com, dtype=np.float64)
        feet = np.array(self.feet, dtype=np.float64)
        if com.shape != (3, 2) or feet.shape != (2, 2):
            raise ConfigError(
                f"RobotState.com must have shape (3, 2) and feet (2, 2), got {com.shape} and {feet.shape}"
            )
        com.setflags(write=False)
        feet.setflags(write=False)
        object.__setattr__(self, "com", com)
        object.__setattr__(self, "feet", feet)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RobotState):
            return NotImplemented
        return (
            self.time == other.time
            and self.phase == other.phase
            and np.array_equal(self.com, other.com)
            and np.array_equal(self.feet, other.feet)
        )

    @classmethod
    def _owning(cls, time: float, com: np.ndarray, feet: np.ndarray, phase: int) -> RobotState:
        """A state that takes ``com`` (3, 2) and ``feet`` (2, 2), float64 arrays its caller has just
        built and hands over (the plant's step): no copy, no check; they are made read-only."""
        com.setflags(write=False)
        feet.setflags(write=False)
        state = object.__new__(cls)
        object.__setattr__(state, "time", time)
        object.__setattr__(state, "com", com)
        object.__setattr__(state, "feet", feet)
        object.__setattr__(state, "phase", phase)
        return state

    @property
    def position(self) -> np.ndarray:
        """CoM position (2,) [m]."""
        return self.com[0]

    @property
    def velocity(self) -> np.ndarray:
        """CoM velocity (2,) [m/s]."""
        return self.com[1]


class Plant:
    """Integrates the LIPM exactly, one sampling interval at a time, and lands footsteps."""

    def __init__(self, robot: RobotConfig, sampling: Discretisation) -> None:
        self.robot = robot
        self.discretisation = sampling
        self.gait = Gait(sampling)
        self.omega = robot.omega
        self.A, self.B = lipm_discretisation(self.omega, sampling.period)

    def initial_state(self, position: tuple[float, float] = (0.0, 0.0)) -> RobotState:
        """Standing at rest in double support, the CoM above the middle of the feet."""
        x, y = float(position[0]), float(position[1])
        half = self.robot.foot_separation / 2.0
        com = np.zeros((3, 2))
        com[0] = (x, y)
        feet = np.array([[x, y + half], [x, y - half]])
        return RobotState(time=0.0, com=com, feet=feet, phase=0)

    def cop(self, state: RobotState) -> np.ndarray:
        """CoP (2,) of ``state``."""
        return cop(state.com, self.omega)

    def capture_point(self, state: RobotState) -> np.ndarray:
        """Capture point (2,) of ``state``."""
        return capture_point(state.com, self.omega)

    def stance_foot(self, state: RobotState) -> int:
        """:data:`LEFT`, :data:`RIGHT`, or :data:`DOUBLE_SUPPORT` while standing at the start."""
        j = self.gait.foot(state.phase)
        return DOUBLE_SUPPORT if j < 0 else self.gait.side(j)

    def support_centre(self, state: RobotState) -> np.ndarray:
        """Centre (2,) of the current support: the stance foot, or the middle of both feet."""
        side = self.stance_foot(state)
        if side == DOUBLE_SUPPORT:
            return state.feet.mean(axis=0)
        return state.feet[side].copy()

    def step(
        self,
        state: RobotState,
        cop_velocity: np.ndarray,
        landing: np.ndarray | None = None,
        advance: bool = True,
    ) -> tuple[RobotState, LIPMTrajectory]:
        """Apply one interval of constant CoP velocity; return the new state and the interval.

        ``landing`` is where the footstep landing at the start of this interval goes; it is
        required exactly when the gait says the interval is a transfer and ``advance`` is true.
        ``advance=False`` holds the gait (standing still beyond the end of a plan): no footstep
        lands and the gait instant does not move.
        """
        u = np.asarray(cop_velocity, dtype=np.float64)
        if u.shape != (2,) or not finite_pair(u):
            raise ConfigError(f"cop_velocity must be a finite array of shape (2,), got {cop_velocity!r}")
        feet = state.feet.copy()
        transfer = advance and self.gait.is_transfer(state.phase)
        if transfer:
            if landing is None:
                raise ConfigError(
                    f"the interval from gait instant {state.phase} lands a footstep: landing is required"
                )
            landing = np.asarray(landing, dtype=np.float64)
            if landing.shape != (2,) or not finite_pair(landing):
                raise ConfigError(f"landing must be a finite array of shape (2,), got {landing!r}")
            side = self.gait.side(self.gait.foot(state.phase + 1))
            feet[side] = landing
        elif landing is not None:
            raise ConfigError(
                f"the interval from gait instant {state.phase} lands no footstep (advance={advance}): "
                "landing must be None"
            )
        T = self.discretisation.period
        new_com = self.A @ state.com + self.B[:, None] * u  # B u^T (np.outer's products)
        if not np.isfinite(new_com).all():
            raise SimulationError(f"the robot state diverged at t = {state.time + T:.3f} s")
        interval = LIPMTrajectory(
            times=np.array([state.time, state.time + T]),
            states=state.com[None].copy(),
            cop_velocities=u[None].copy(),
            omega=self.omega,
        )
        new_state = RobotState._owning(
            state.time + T, new_com, feet, state.phase + 1 if advance else state.phase
        )
        return new_state, interval

