"""The linear-inverted-pendulum biped: dynamics, gait schedule and plant."""

from ttd_gym.robot.gait import Gait, Support
from ttd_gym.robot.lipm import (
    LIPMTrajectory,
    capture_point,
    cop,
    discretisation,
    propagate,
)
from ttd_gym.robot.plant import Plant, RobotState

__all__ = [
    "Gait",
    "Support",
    "LIPMTrajectory",
    "capture_point",
    "cop",
    "discretisation",
    "propagate",
    "Plant",
    "RobotState",
]
