"""``orca``: people avoid the robot with Optimal Reciprocal Collision Avoidance (van den Berg et al. 2011).

Each reacting person keeps their paper velocity as *preferred* velocity and, at every internal
step, takes the velocity closest to it that satisfies the ORCA half-planes of its neighbours. The
robot is an ORCA neighbour whose velocity is its CoM velocity at the start of the internal step; it
never runs ORCA itself; people keep ``safety_margin`` (5 cm) more than the two radii from it (ORCA
drives an agent onto the boundary of its velocity obstacle, a grazing motion). ``responsibility`` is the share of the avoidance a person takes towards the
robot: plain ORCA assumes the other side takes the rest (0.5), but the robot does not, so the
default is 1.0 (the person takes all of it). Between people (``mutual_avoidance=True``) the plain
reciprocal 0.5 applies.

Backends. ``"numpy"`` (default) is a float64 port of RVO2's ``Agent::computeNewVelocity`` (agent
lines, ``linearProgram1-3``; no static obstacles) that makes ``responsibility`` and awareness
possible. ``"pyrvo"`` runs the `pyrvo` wheel (RVO2 in C++, float32): it hard-codes the 0.5 share
and makes every agent avoid every other, so it requires ``responsibility=0.5``,
``mutual_avoidance=True``, ``awareness=1`` and ``reaction_time=0``; it is the reference the
numpy port is tested against (``pip install 'ttd-gym[reactive]'``).
"""

from __future__ import annotations

import importlib.util
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ttd_gym.crowd_models.base import ReactiveConfig, ReactiveCrowd
from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_choice, check_finite, check_int, check_nonnegative, check_positive

__all__ = ["OrcaConfig", "OrcaCrowd", "orca_velocity"]

_EPSILON = 1e-5  # RVO_EPSILON


@dataclass(frozen=True)
class OrcaConfig(ReactiveConfig):
    """ORCA parameters (besides :class:`~ttd_gym.crowd_models.base.ReactiveConfig`'s)."""

    name: ClassVar[str] = "orca"

    time_horizon: float = 3.0  # [s] ORCA's tau: collisions within it are avoided
    responsibility: float = 1.0  # [-] a person's share of avoiding the robot, in (0, 1]
    max_speed_factor: float = 1.3  # [-] speed cap as a multiple of the preferred speed (>= 1)
    max_neighbors: int = 10  # [-] nearest neighbours considered (robot included)
    safety_margin: float = 0.05  # [m] added to the robot's radius in a person's ORCA lines
    backend: str = "numpy"  # "numpy" (float64 port) or "pyrvo" (RVO2 wheel, plain ORCA only)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("orca.time_horizon", self.time_horizon)
        r = check_finite("orca.responsibility", self.responsibility)
        if not 0.0 < r <= 1.0:
            raise ConfigError(f"orca.responsibility must be in (0, 1], got {self.responsibility!r}")
        f = check_finite("orca.max_speed_factor", self.max_speed_factor)
        if f < 1.0:
            raise ConfigError(f"orca.max_speed_factor must be >= 1, got {self.max_speed_factor!r}")
        check_int("orca.max_neighbors", self.max_neighbors, minimum=1)
        check_nonnegative("orca.safety_margin", self.safety_margin)
        check_choice("orca.backend", self.backend, ("numpy", "pyrvo"))
        if self.backend == "pyrvo":
            plain = {"responsibility": 0.5, "mutual_avoidance": True, "awareness": 1.0, "reaction_time": 0.0}
            wrong = {k: getattr(self, k) for k, v in plain.items() if getattr(self, k) != v}
            if wrong:
                raise ConfigError(
                    f"orca.backend='pyrvo' is plain ORCA and needs {plain}; got {wrong} "
                    "(use backend='numpy' for other values)"
                )
            if importlib.util.find_spec("pyrvo") is None:
                raise ConfigError(
                    "crowd model 'orca' with backend='pyrvo' needs the pyrvo package: "
                    "pip install 'ttd-gym[reactive]' (or use backend='numpy')"
                )


def _det(a: np.ndarray, b: np.ndarray) -> float:
    return float(a[0] * b[1] - a[1] * b[0])


def _lp1(points: list, dirs: list, n: int, radius: float, opt: np.ndarray, direction_opt: bool) -> np.ndarray | None:
    p, d = points[n], dirs[n]
    dot = float(p @ d)
    disc = dot * dot + radius * radius - float(p @ p)
    if disc < 0.0:
        return None
    root = math.sqrt(disc)
    t_left, t_right = -dot - root, -dot + root
    for i in range(n):
        denominator = _det(d, dirs[i])
        numerator = _det(dirs[i], p - points[i])
        if abs(denominator) <= _EPSILON:
            if numerator < 0.0:
                return None
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_right = min(t_right, t)
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return None
    if direction_opt:
        return p + (t_right if float(opt @ d) > 0.0 else t_left) * d
    t = float(d @ (opt - p))
    return p + min(max(t, t_left), t_right) * d


def _lp2(points: list, dirs: list, radius: float, opt: np.ndarray, direction_opt: bool) -> tuple[int, np.ndarray]:
    if direction_opt:
        result = opt * radius
    elif float(opt @ opt) > radius * radius:
        result = opt / math.hypot(opt[0], opt[1]) * radius
    else:
        result = opt
    for i in range(len(points)):
        if _det(dirs[i], points[i] - result) > 0.0:
            new = _lp1(points, dirs, i, radius, opt, direction_opt)
            if new is None:
                return i, result
            result = new
    return len(points), result


def _lp3(points: list, dirs: list, begin: int, radius: float, result: np.ndarray) -> np.ndarray:
    distance = 0.0
    for i in range(begin, len(points)):
        if _det(dirs[i], points[i] - result) > distance:
            proj_p, proj_d = [], []
            for j in range(i):
                determinant = _det(dirs[i], dirs[j])
                if abs(determinant) <= _EPSILON:
                    if float(dirs[i] @ dirs[j]) > 0.0:
                        continue
                    point = 0.5 * (points[i] + points[j])
                else:
                    point = points[i] + (_det(dirs[j], points[i] - points[j]) / determinant) * dirs[i]
                diff = dirs[j] - dirs[i]
                proj_p.append(point)
                proj_d.append(diff / math.hypot(diff[0], diff[1]))
            fail, candidate = _lp2(proj_p, proj_d, radius, np.array([-dirs[i][1], dirs[i][0]]), True)
            if fail >= len(proj_p):
                result = candidate
            distance = _det(dirs[i], points[i] - result)
    return result


def _line(rel_position: np.ndarray, rel_velocity: np.ndarray, combined_radius: float,
          inv_horizon: float, inv_step: float) -> tuple[np.ndarray, np.ndarray]:
    """ORCA's (direction, u) for one neighbour (RVO2's agent-line construction)."""
    dist_sq = float(rel_position @ rel_position)
    r_sq = combined_radius * combined_radius
    if dist_sq > r_sq:
        w = rel_velocity - inv_horizon * rel_position
        w_len_sq = float(w @ w)
        dot1 = float(w @ rel_position)
        if dot1 < 0.0 and dot1 * dot1 > r_sq * w_len_sq:
            w_len = math.sqrt(w_len_sq)
            unit_w = w / w_len
            direction = np.array([unit_w[1], -unit_w[0]])
            u = (combined_radius * inv_horizon - w_len) * unit_w
        else:
            leg = math.sqrt(dist_sq - r_sq)
            x, y = rel_position
            if _det(rel_position, w) > 0.0:
                direction = np.array([x * leg - y * combined_radius, x * combined_radius + y * leg]) / dist_sq
            else:
                direction = -np.array([x * leg + y * combined_radius, -x * combined_radius + y * leg]) / dist_sq
            u = float(rel_velocity @ direction) * direction - rel_velocity
    else:
        w = rel_velocity - inv_step * rel_position
        w_len = math.hypot(w[0], w[1])
        unit_w = w / w_len if w_len > 0.0 else np.array([1.0, 0.0])
        direction = np.array([unit_w[1], -unit_w[0]])
        u = (combined_radius * inv_step - w_len) * unit_w
    return direction, u


def orca_velocity(
    position: np.ndarray,
    velocity: np.ndarray,
    preferred: np.ndarray,
    radius: float,
    max_speed: float,
    neighbours: list[tuple[np.ndarray, np.ndarray, float, float]],
    time_horizon: float,
    dt: float,
) -> np.ndarray:
    """The ORCA velocity of one agent; ``neighbours`` = ``[(position, velocity, radius, share)]``.

    ``share`` is this agent's responsibility towards that neighbour (0.5 in plain ORCA), given
    nearest first. Returns the preferred velocity itself (the same array values) when no line
    is violated by it.
    """
    points, dirs = [], []
    inv_h, inv_s = 1.0 / time_horizon, 1.0 / dt
    for other_p, other_v, other_r, share in neighbours:
        direction, u = _line(other_p - position, velocity - other_v, radius + other_r, inv_h, inv_s)
        points.append(velocity + share * u)
        dirs.append(direction)
    fail, result = _lp2(points, dirs, max_speed, preferred, False)
    if fail < len(points):
        result = _lp3(points, dirs, fail, max_speed, result)
    return np.asarray(result, dtype=np.float64)


class OrcaCrowd(ReactiveCrowd):
    """People who avoid the robot (and, optionally, each other) with ORCA; see the module docstring."""

    name = "orca"
    Config = OrcaConfig

    def __init__(self, config: OrcaConfig | None = None) -> None:
        super().__init__(OrcaConfig() if config is None else config)

    def _new_velocities(self, positions, velocities, preferred, robot_position, robot_velocity, reacting, dt):
        cfg: OrcaConfig = self.config  # type: ignore[assignment]
        crowd = self._require()
        if cfg.backend == "pyrvo":
            return self._pyrvo(positions, velocities, preferred, robot_position, robot_velocity, dt)
        radius = crowd.radius
        robot_radius = self._robot_radius + cfg.safety_margin
        new = velocities.copy()
        speeds = np.hypot(preferred[:, 0], preferred[:, 1])
        reach_sq = cfg.perception_radius**2
        for j in range(positions.shape[0]):
            candidates = []
            if reacting[j]:
                d = robot_position - positions[j]
                candidates.append((float(d @ d), -1, robot_position, robot_velocity, robot_radius, cfg.responsibility))
            if cfg.mutual_avoidance:
                gaps = np.sum((positions - positions[j]) ** 2, axis=1)
                for i in np.nonzero(gaps <= reach_sq)[0]:
                    if i != j:
                        candidates.append((float(gaps[i]), int(i), positions[i], velocities[i], radius, 0.5))
            if not candidates:
                continue
            candidates.sort(key=lambda c: (c[0], c[1]))
            neighbours = [(c[2], c[3], c[4], c[5]) for c in candidates[: cfg.max_neighbors]]
            new[j] = orca_velocity(
                positions[j], velocities[j], preferred[j], radius, cfg.max_speed_factor * speeds[j],
                neighbours, cfg.time_horizon, dt,
            )
        return new

    def _pyrvo(self, positions, velocities, preferred, robot_position, robot_velocity, dt):
        import pyrvo

        cfg: OrcaConfig = self.config  # type: ignore[assignment]
        crowd = self._require()
        z = positions.shape[0]
        sim = pyrvo.RVOSimulator()
        sim.set_time_step(float(dt))
        speeds = np.hypot(preferred[:, 0], preferred[:, 1])
        sim.set_agent_defaults(float(cfg.perception_radius), int(cfg.max_neighbors), float(cfg.time_horizon),
                               float(cfg.time_horizon), float(crowd.radius), 1.0)
        for j in range(z):
            sim.add_agent(tuple(map(float, positions[j])))
            sim.set_agent_max_speed(j, float(cfg.max_speed_factor * speeds[j]))
            sim.set_agent_velocity(j, tuple(map(float, velocities[j])))
            sim.set_agent_pref_velocity(j, tuple(map(float, preferred[j])))
        robot = sim.add_agent(tuple(map(float, robot_position)))
        sim.set_agent_radius(robot, float(self._robot_radius + cfg.safety_margin))
        sim.set_agent_max_speed(robot, float(np.hypot(*robot_velocity)) + 1e-3)
        sim.set_agent_velocity(robot, tuple(map(float, robot_velocity)))
        sim.set_agent_pref_velocity(robot, tuple(map(float, robot_velocity)))
        sim.do_step()
        return np.array([sim.get_agent_velocity(j).to_tuple() for j in range(z)], dtype=np.float64)
