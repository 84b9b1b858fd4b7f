"""The clearance metric is exact (to 1e-9 m) in continuous time (ttd_gym.geometry.clearance*).

Checked against very dense sampling (1e-5 s, every piece boundary included) on random LIPM
trajectories and random piecewise-linear people, on constructed minima between two 10 ms samples,
and never above the sampled metric (``tol=None``, the value before the metric was made exact).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numerics import numpy_rounds_like_libm

from ttd_gym.config import RobotConfig
from ttd_gym.crowd import Crowd
from ttd_gym.crowd_models.base import PeopleMotion
from ttd_gym.errors import ConfigError
from ttd_gym.geometry import DEFAULT_CLEARANCE_TOL, clearance, clearance_motion
from ttd_gym.robot.lipm import LIPMTrajectory, propagate

OMEGA = RobotConfig().omega
R = 0.5  # robot radius [m]
R_PERSON = 0.3  # person radius [m]
DENSE = 1e-5  # [s]


def random_trajectory(rng: np.random.Generator, intervals: int, period: float, t0: float = 0.0) -> LIPMTrajectory:
    """A walking-like LIPM trajectory: random CoP velocities, chained exactly."""
    s = np.zeros((3, 2))
    s[1] = rng.normal(0.0, 0.6, 2)
    s[2] = rng.normal(0.0, 1.5, 2)
    states, us = [], []
    for _ in range(intervals):
        u = rng.normal(0.0, 0.8, 2)
        states.append(s)
        us.append(u)
        s = propagate(s, u, np.array(period), OMEGA)
    return LIPMTrajectory(t0 + period * np.arange(intervals + 1), np.array(states), np.array(us), OMEGA)


def random_motion(rng: np.random.Generator, t0: float, t1: float, people: int, pieces: int,
                  centre: np.ndarray) -> PeopleMotion:
    """People on ``pieces`` random linear pieces (continuous), near ``centre``."""
    times = np.sort(np.concatenate([[t0, t1], rng.uniform(t0, t1, pieces - 1)]))
    velocities = rng.normal(0.0, 1.0, (pieces, people, 2))
    origins = [centre + rng.normal(0.0, 1.3, (people, 2))]
    for k in range(pieces - 1):
        origins.append(origins[-1] + velocities[k] * (times[k + 1] - times[k]))
    return PeopleMotion(times, times[:-1].copy(), np.array(origins), velocities, R_PERSON)


def dense_clearance(trajectory: LIPMTrajectory, motion: PeopleMotion, step: float = DENSE) -> float:
    """Minimum surface distance over samples every ``step`` plus every boundary."""
    t = np.union1d(np.arange(motion.start, motion.end, step), np.concatenate([motion.times, trajectory.times]))
    t = t[(t >= motion.start) & (t <= motion.end)]
    gaps = np.linalg.norm(motion.positions_at(t) - trajectory.position(t)[:, None, :], axis=2)
    return float(np.min(gaps)) - R - R_PERSON


def dense_error(dense: float, step: float = DENSE, speed: float = 6.0) -> float:
    """A bound on how far dense sampling overestimates a smooth minimum: the centre distance's
    curvature is at most (relative speed)^2 / distance, at most ``step / 2`` from a sample."""
    return speed**2 * (step / 2) ** 2 / (2.0 * (dense + R + R_PERSON)) + 1e-12


def single_piece(crowd: Crowd, t0: float, t1: float) -> PeopleMotion:
    """The blind crowd's motion over ``[t0, t1]``: one piece referred to ``t = 0``."""
    return PeopleMotion(np.array([t0, t1]), np.zeros(1), crowd.positions[None].copy(),
                        crowd.velocities[None].copy(), crowd.radius)


@pytest.mark.parametrize("seed", range(12))
def test_exact_clearance_matches_dense_sampling_on_random_pieces(seed: int) -> None:
    rng = np.random.default_rng(seed)
    period = float(rng.choice([0.1, 0.25, 1.0]))
    intervals = int(rng.integers(1, 4))
    traj = random_trajectory(rng, intervals, period, t0=float(rng.uniform(0.0, 20.0)))
    motion = random_motion(rng, traj.start, traj.end, int(rng.integers(1, 7)), int(rng.integers(1, 6)),
                           traj.position(np.array(traj.start)))
    exact = clearance_motion(traj, motion, R)
    dense = dense_clearance(traj, motion)
    sampled = clearance_motion(traj, motion, R, tol=None)
    # dense sampling (boundaries included) overestimates the minimum by at most dense_error
    assert dense - dense_error(dense) - 1e-12 <= exact <= dense + DEFAULT_CLEARANCE_TOL + 1e-12
    assert exact <= sampled


def test_many_random_cases_never_above_dense_or_sampled() -> None:
    rng = np.random.default_rng(1234)
    improved = 0
    for _ in range(60):
        traj = random_trajectory(rng, int(rng.integers(1, 3)), 0.1)
        motion = random_motion(rng, traj.start, traj.end, 4, int(rng.integers(1, 4)), np.zeros(2))
        exact = clearance_motion(traj, motion, R)
        sampled = clearance_motion(traj, motion, R, tol=None)
        assert exact <= sampled
        dense = dense_clearance(traj, motion, 2e-5)
        assert dense - dense_error(dense, 2e-5) <= exact <= dense + DEFAULT_CLEARANCE_TOL
        improved += exact < sampled - 1e-7
    assert improved > 0  # sampling at 10 ms missed some minima by more than 0.1 um


def test_a_minimum_strictly_between_two_10ms_samples() -> None:
    # the robot stands at the origin; a person walks along y = 1.5 at 1 m/s and is closest at
    # t = 0.005 s, half-way between the samples at 0 and 0.01 s
    traj = LIPMTrajectory(np.array([0.0, 0.1]), np.zeros((1, 3, 2)), np.zeros((1, 2)), OMEGA)
    crowd = Crowd.from_people([[-0.005, 1.5]], [[1.0, 0.0]], radius=R_PERSON)
    truth = 1.5 - R - R_PERSON
    sampled = clearance(traj, crowd, R, 0.0, 0.1, tol=None)
    assert sampled == pytest.approx(math.hypot(0.005, 1.5) - R - R_PERSON, abs=1e-15)
    assert sampled > truth + 8e-6  # the old metric overestimates it by 8.3 um
    assert clearance(traj, crowd, R, 0.0, 0.1) == pytest.approx(truth, abs=DEFAULT_CLEARANCE_TOL)
    motion = single_piece(crowd, 0.0, 0.1)
    assert clearance_motion(traj, motion, R) == pytest.approx(truth, abs=DEFAULT_CLEARANCE_TOL)


def test_a_walking_robot_passing_a_person_between_samples() -> None:
    # a LIPM robot walking along x; a person walking the other way, closest between samples
    rng = np.random.default_rng(7)
    traj = random_trajectory(rng, 1, 0.1)
    c, c_dot = traj.position(np.array(0.0455)), traj.velocity(np.array(0.0455))
    v = np.array([-1.2, 0.3])
    normal = np.array([-(c_dot - v)[1], (c_dot - v)[0]]) / np.linalg.norm(c_dot - v)
    z_at = c + 1.1 * normal  # 1.1 m off the CoM, perpendicular to the relative velocity, at 45.5 ms
    crowd = Crowd.from_people([z_at - v * 0.0455], [v], radius=R_PERSON)
    motion = single_piece(crowd, 0.0, 0.1)
    exact = clearance_motion(traj, motion, R)
    sampled = clearance_motion(traj, motion, R, tol=None)
    dense = dense_clearance(traj, motion, 1e-6)
    assert exact == pytest.approx(dense, abs=2e-9) and exact <= 1.1 - R - R_PERSON + 1e-9
    assert sampled > exact + 1e-6  # the minimum is not at a 10 ms sample


def test_a_kink_of_the_people_motion_and_multiple_pieces() -> None:
    # a person who veers towards the robot and away inside one 1 s interval (closest at a kink)
    times = np.linspace(0.0, 1.0, 6)
    velocities = np.array([[[-1.0, -1.5]], [[-1.0, -1.5]], [[-1.0, 1.5]], [[-1.0, 1.5]], [[-1.0, 0.0]]])
    positions = [np.array([[1.4, 1.35]])]
    for k in range(5):
        positions.append(positions[-1] + velocities[k] * 0.2)
    motion = PeopleMotion(times, times[:-1].copy(), np.array(positions[:-1]), velocities, R_PERSON)
    traj = LIPMTrajectory(np.array([0.0, 0.5, 1.0]),
                          np.array([[[0.0, 0.0], [0.4, 0.0], [0.1, 0.0]], [[0.21, 0.0], [0.45, 0.0], [0.1, 0.0]]]),
                          np.array([[0.3, 0.0], [0.2, 0.0]]), OMEGA)
    exact = clearance_motion(traj, motion, R)
    assert exact == pytest.approx(dense_clearance(traj, motion), abs=2e-9)
    assert exact <= clearance_motion(traj, motion, R, tol=None)


def test_a_person_walking_alongside_the_robot(monkeypatch: pytest.MonkeyPatch) -> None:
    # the robot walks along x; a person 1.2 m to its side matches the CoM velocity at t* = 43.7 ms:
    # there g = h^2 + (c_ddot^2 / 4)(t - t*)^4, a minimum with g'' = 0 (convexity undecidable), so
    # the brackets around it are split before they are discarded
    import ttd_gym.geometry as geometry

    state = np.array([[0.0, 0.0], [0.5, 0.0], [1.2, 0.0]])
    u = np.array([0.4, 0.0])
    traj = LIPMTrajectory(np.array([0.0, 0.1]), state[None], u[None], OMEGA)
    t_star = 0.0437
    at = propagate(state, u, np.array(t_star), OMEGA)
    velocity = np.array([at[1, 0], 0.0])
    side = Crowd.from_people([at[0] + np.array([0.0, 1.2]) - velocity * t_star], [velocity], radius=R_PERSON)
    # and a 2-D case: relative speed 0 at t* with the acceleration across the line of centres
    state2 = np.array([[0.0, 0.0], [0.5, 0.0], [1.2, -0.8]])
    at2 = propagate(state2, u, np.array(t_star), OMEGA)
    traj2 = LIPMTrajectory(np.array([0.0, 0.1]), state2[None], u[None], OMEGA)
    side2 = Crowd.from_people([at2[0] + np.array([0.3, 1.0]) - at2[1] * t_star], [at2[1]], radius=R_PERSON)
    evaluations = []
    original = geometry._PairGap.split

    def counting(self, *args):  # type: ignore[no-untyped-def]
        evaluations.append(args)
        return original(self, *args)

    monkeypatch.setattr(geometry._PairGap, "split", counting)
    for trajectory, crowd in ((traj, side), (traj2, side2)):
        motion = single_piece(crowd, 0.0, 0.1)
        exact = clearance_motion(trajectory, motion, R)
        dense = dense_clearance(trajectory, motion, 1e-6)
        assert dense - dense_error(dense, 1e-6) <= exact <= dense + DEFAULT_CLEARANCE_TOL
        assert exact <= clearance_motion(trajectory, motion, R, tol=None)
    assert exact == pytest.approx(dense, abs=2e-9)
    assert clearance_motion(traj, single_piece(side, 0.0, 0.1), R) == pytest.approx(1.2 - R - R_PERSON, abs=1e-9)
    assert evaluations  # the undecided brackets were split


def test_overlap_is_negative_and_exact() -> None:
    rng = np.random.default_rng(3)
    traj = random_trajectory(rng, 2, 0.1)
    crowd = Crowd.from_people([[0.3, 0.25]], [[-0.4, -0.1]], radius=R_PERSON)
    motion = single_piece(crowd, traj.start, traj.end)
    exact = clearance_motion(traj, motion, R)
    assert exact < 0.0 and exact == pytest.approx(dense_clearance(traj, motion, 1e-6), abs=2e-9)


def test_the_blind_single_piece_case_equals_clearance() -> None:
    rng = np.random.default_rng(11)
    for _ in range(10):
        traj = random_trajectory(rng, 1, 0.1, t0=float(rng.uniform(0.0, 30.0)))
        crowd = Crowd.from_people(traj.position(np.array(traj.start)) + rng.normal(0.0, 1.5, (16, 2)),
                                  rng.normal(0.0, 1.0, (16, 2)), radius=R_PERSON)
        motion = single_piece(crowd, traj.start, traj.end)
        for tol in (None, DEFAULT_CLEARANCE_TOL):
            assert clearance_motion(traj, motion, R, tol=tol) == clearance(traj, crowd, R, traj.start, traj.end, tol=tol)
        assert clearance(traj, crowd, R, traj.start, traj.end) <= clearance(traj, crowd, R, traj.start, traj.end, tol=None)


def test_tol_none_is_the_sampled_metric_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    traj = random_trajectory(rng, 1, 0.1, t0=3.2)
    crowd = Crowd.from_people(rng.normal(0.0, 2.0, (8, 2)), rng.normal(0.0, 1.0, (8, 2)), radius=R_PERSON)
    t = np.linspace(traj.start, traj.end, 11)  # the old metric: 10 ms samples, both ends
    old = float(np.min(np.linalg.norm(crowd.positions_at(t) - traj.position(t)[:, None, :], axis=2)) - R - R_PERSON)
    assert clearance(traj, crowd, R, traj.start, traj.end, tol=None) == old
    assert clearance_motion(traj, single_piece(crowd, traj.start, traj.end), R, tol=None) == old


def test_empty_crowd_and_degenerate_window() -> None:
    rng = np.random.default_rng(2)
    traj = random_trajectory(rng, 2, 0.1)
    assert clearance(traj, Crowd.empty(), R, 0.0, 0.2) == math.inf
    empty = PeopleMotion(np.array([0.0, 0.1, 0.2]), np.array([0.0, 0.1]), np.zeros((2, 0, 2)), np.zeros((2, 0, 2)), R_PERSON)
    assert clearance_motion(traj, empty, R) == math.inf
    crowd = Crowd.from_people([[2.0, 0.0]], [[0.0, 1.0]], radius=R_PERSON)
    at = float(np.linalg.norm(crowd.positions_at(np.array(0.1))[0] - traj.position(np.array(0.1))) - R - R_PERSON)
    assert clearance(traj, crowd, R, 0.1, 0.1) == pytest.approx(at, abs=1e-15)


@pytest.mark.parametrize("tol", [0.0, -1e-9, math.nan, math.inf, "1e-9"])
def test_bad_tolerance_is_a_named_error(tol: object) -> None:
    traj = random_trajectory(np.random.default_rng(0), 1, 0.1)
    crowd = Crowd.from_people([[2.0, 0.0]], [[0.0, 1.0]], radius=R_PERSON)
    with pytest.raises(ConfigError, match="tol"):
        clearance(traj, crowd, R, 0.0, 0.1, tol=tol)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="tol"):
        clearance_motion(traj, single_piece(crowd, 0.0, 0.1), R, tol=tol)  # type: ignore[arg-type]


def test_bad_inputs_are_named_errors() -> None:
    traj = random_trajectory(np.random.default_rng(0), 1, 0.1)
    crowd = Crowd.from_people([[2.0, 0.0]], [[0.0, 1.0]], radius=R_PERSON)
    with pytest.raises(ConfigError, match="trajectory"):
        clearance_motion("not a trajectory", single_piece(crowd, 0.0, 0.1), R)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="PeopleMotion"):
        clearance_motion(traj, crowd, R)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="robot_radius"):
        clearance_motion(traj, single_piece(crowd, 0.0, 0.1), -1.0)
    with pytest.raises(ConfigError, match="dt"):
        clearance_motion(traj, single_piece(crowd, 0.0, 0.1), R, dt=0.0)
    with pytest.raises(ConfigError, match="window"):
        clearance(traj, crowd, R, 0.0, 0.5)


def test_each_bracket_uses_its_own_interval_up_to_a_discontinuity() -> None:
    # intervals that do not chain: the robot stands at the origin on [0, 0.5) and at (3, 0) from
    # 0.5; a person passes closest to the origin exactly at 0.5, so the infimum is the left limit
    states = np.zeros((2, 3, 2))
    states[1, 0] = [3.0, 0.0]
    traj = LIPMTrajectory(np.array([0.0, 0.5, 1.0]), states, np.zeros((2, 2)), OMEGA)
    crowd = Crowd.from_people([[-1.0, 1.0]], [[2.0, 0.0]], radius=R_PERSON)
    exact = clearance(traj, crowd, R, 0.0, 1.0)
    assert exact == pytest.approx(1.0 - R - R_PERSON, abs=DEFAULT_CLEARANCE_TOL)
    assert clearance(traj, crowd, R, 0.0, 1.0, tol=None) == pytest.approx(math.hypot(0.02, 1.0) - R - R_PERSON)


def test_a_window_ending_at_a_discontinuity() -> None:
    # the same robot, the window [0, 0.5] ending where the next interval starts: the infimum is the
    # left limit of the first interval (the sample at 0.5 belongs to the second)
    states = np.zeros((2, 3, 2))
    states[1, 0] = [3.0, 0.0]
    traj = LIPMTrajectory(np.array([0.0, 0.5, 1.0]), states, np.zeros((2, 2)), OMEGA)
    crowd = Crowd.from_people([[-1.0, 1.0]], [[2.0, 0.0]], radius=R_PERSON)
    assert clearance(traj, crowd, R, 0.0, 0.5) == pytest.approx(1.0 - R - R_PERSON, abs=DEFAULT_CLEARANCE_TOL)


@pytest.mark.skipif(not numpy_rounds_like_libm(), reason="NumPy's cosh/sinh/hypot here are not the C library's")
@pytest.mark.parametrize("seed", range(40))
def test_compiled_screen_gives_the_numpy_clearance_bit_for_bit(seed: int) -> None:
    """Random multi-interval trajectories, multi-piece people (kinks, boundaries inside brackets,
    windows ending on a boundary), sample steps and tolerances: ``_min_distance`` (compiled
    sampling and screen, Python refinement) returns exactly the NumPy reference's value."""
    from ttd_gym.geometry import _LinearPieces, _min_distance, _min_distance_numpy, _sample_times

    rng = np.random.default_rng(1000 + seed)
    period = float(rng.choice([0.1, 0.25, 1.0]))
    traj = random_trajectory(rng, int(rng.integers(1, 5)), period, t0=float(rng.uniform(0.0, 20.0)))
    motion = random_motion(rng, traj.start, traj.end, int(rng.integers(1, 9)), int(rng.integers(1, 6)),
                           traj.position(np.array(traj.start)))
    pieces = _LinearPieces(motion.times, motion.t_ref, motion.origins, motion.velocities)
    for dt in (0.01, 0.03, period):
        t = _sample_times(motion.start, motion.end, dt)
        if motion.pieces > 1:
            t = np.union1d(t, motion.times[1:-1])
        for tol in (None, DEFAULT_CLEARANCE_TOL, 1e-4):
            assert _min_distance(traj, pieces, t, tol) == _min_distance_numpy(traj, pieces, t, tol)
    one = np.array([traj.start, traj.start])  # a zero-length window
    assert _min_distance(traj, pieces, one, DEFAULT_CLEARANCE_TOL) == _min_distance_numpy(traj, pieces, one, DEFAULT_CLEARANCE_TOL)
