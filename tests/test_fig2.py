"""The paper's Fig. 2 (1-D): lifting the PFS or PS constraints pushes Time to Danger later.

A robot starting at x = 0.5 walks away (towards -x) from a person starting at x = 1 and walking
towards -x faster than the robot can. Three sets of LIPM motions, each a member of the next
(eq. 22): walk away, then stop (CoP onto the capture point) so as to be at rest (CoM speed below
0.05 m/s) ``T_s`` = 0.25 s before entering the danger zone (PFS);
walk away, then stop so as to be at rest when entering it (PS); any motion, here walking away at
full speed (free). The maximum TTD over each family (computed with the package's certified
``time_to_danger``) obeys eq. (23): TTD(PFS) <= TTD(PS) <= TTD(free), strictly in this scenario.
"""

from __future__ import annotations

import numpy as np

from ttd_gym.config import RobotConfig
from ttd_gym.geometry import time_to_danger
from ttd_gym.robot.lipm import LIPMTrajectory, propagate
from ttd_gym.zones import DangerZones

ROBOT = RobotConfig(radius=0.1)
W = ROBOT.omega
SPEED = 0.25  # [m/s] the robot's walking speed (away from the person)
PERSON = DangerZones(0.0, np.array([[1.0, 0.0]]), np.array([[-0.5, 0.0]]), np.array([0.1]),
                     np.zeros(1), np.array([0]))
HORIZON = 10.0  # [s]
REST = 0.05  # [m/s] "at rest": CoM speed below this (a LIPM only converges to rest)


def walk_then_stop(t_stop: float) -> LIPMTrajectory:
    """Walk at -SPEED (CoP under the CoM), then at ``t_stop`` put the CoP on the capture point."""
    start = np.array([[0.5, 0.0], [-SPEED, 0.0], [0.0, 0.0]])
    at_stop = propagate(start, np.array([-SPEED, 0.0]), np.array(t_stop), W)
    xi = at_stop[0] + at_stop[1] / W
    stopped = at_stop.copy()
    stopped[2] = W**2 * (at_stop[0] - xi)  # CoP on the capture point: it stays there
    return LIPMTrajectory(times=np.array([0.0, t_stop, HORIZON]), states=np.stack([start, stopped]),
                          cop_velocities=np.zeros((2, 2)) + np.array([[-SPEED, 0.0], [0.0, 0.0]]), omega=W)


def free() -> LIPMTrajectory:
    start = np.array([[0.5, 0.0], [-SPEED, 0.0], [0.0, 0.0]])
    return LIPMTrajectory(times=np.array([0.0, HORIZON]), states=start[None],
                          cop_velocities=np.array([[-SPEED, 0.0]]), omega=W)


def best_ttd(lead: float) -> float:
    """Max TTD over the stopping motions at rest ``lead`` seconds before entering the zone."""
    best = 0.0
    for t_stop in np.linspace(0.0, 3.0, 301):
        trajectory = walk_then_stop(float(t_stop))
        ttd = time_to_danger(trajectory, PERSON, ROBOT.radius)
        if not np.isfinite(ttd):
            continue
        when = ttd - lead
        if when >= 0.0 and np.linalg.norm(trajectory.velocity(np.array(when))) <= REST:
            best = max(best, ttd)
    return best


def test_fig2_ttd_ordering():
    ttd_free = time_to_danger(free(), PERSON, ROBOT.radius)
    ttd_ps = best_ttd(0.0)
    ttd_pfs = best_ttd(0.25)
    # free: the gap 0.3 m closes at 0.25 m/s
    assert abs(ttd_free - 0.3 / 0.25) < 1e-4
    assert 0.0 < ttd_pfs < ttd_ps < ttd_free, (ttd_pfs, ttd_ps, ttd_free)
