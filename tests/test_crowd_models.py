"""Crowd models: reactive people avoid the robot, awareness 0 is the blind crowd, exact contacts on
piecewise-linear motion, determinism across processes, named errors."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ttd_gym  # noqa: F401
from ttd_gym.config import RobotConfig
from ttd_gym.crowd import Crowd
from ttd_gym.crowd_models import (
    MAX_INTERNAL_STEP,
    PeopleMotion,
    crowd_model_config,
    crowd_model_names,
    make_crowd_model,
)
from ttd_gym.crowd_models.base import awareness_uniforms
from ttd_gym.crowd_models.orca import OrcaConfig
from ttd_gym.errors import ConfigError
from ttd_gym.geometry import clearance_motion, first_contact_motion
from ttd_gym.robot.lipm import LIPMTrajectory

ROOT = Path(__file__).resolve().parent.parent
OMEGA = RobotConfig().omega
REACTIVE = ("orca", "social_force")


def standing(t0: float, t1: float, at: tuple[float, float] = (0.0, 0.0)) -> LIPMTrajectory:
    """The CoM of a robot standing still at ``at`` over [t0, t1]."""
    state = np.zeros((1, 3, 2))
    state[0, 0] = at
    return LIPMTrajectory(np.array([t0, t1]), state, np.zeros((1, 2)), OMEGA)


def walk(model, crowd: Crowd, period: float, seconds: float) -> tuple[list, float]:
    """Advance ``model`` next to a standing robot; (contacts, smallest clearance)."""
    model.reset(crowd, 0.5)
    contacts, clear = [], math.inf
    for k in range(round(seconds / period)):
        robot = standing(k * period, (k + 1) * period)
        motion = model.advance(robot, robot.start, robot.end)
        n = model.internal_steps(period) if hasattr(model, "internal_steps") else 1
        if hasattr(model, "internal_steps"):
            assert period / n <= MAX_INTERNAL_STEP + 1e-12  # internal step <= 0.1 s in both presets
        grid = np.linspace(robot.start, robot.end, n + 1)  # pieces merge internal steps, never split them
        assert motion.pieces <= n and np.all(np.min(np.abs(motion.times[:, None] - grid), axis=1) < 1e-12)
        contact = first_contact_motion(robot, motion, 0.5)
        if contact is not None:
            contacts.append(contact)
        clear = min(clear, clearance_motion(robot, motion, 0.5))
    return contacts, clear


# --- behaviour ----------------------------------------------------------------------------------


@pytest.mark.parametrize("period", [0.1, 1.0], ids=["fine", "paper"])
@pytest.mark.parametrize("name", REACTIVE)
def test_a_person_on_a_collision_course_with_a_standing_robot_deviates_and_does_not_touch_it(name, period):
    crowd = Crowd.from_people([[4.0, 0.2]], [[-0.5, 0.0]])
    contacts, clear = walk(make_crowd_model(name), crowd, period, 16.0)
    assert contacts == [] and clear > 0.0
    blind_contacts, blind_clear = walk(make_crowd_model("blind"), crowd, period, 16.0)
    assert blind_contacts and blind_clear < 0.0  # the blind person walks into it
    model = make_crowd_model(name)
    walk(model, crowd, period, 16.0)
    deviation = np.linalg.norm(model.positions - (crowd.positions + crowd.velocities * 16.0), axis=1)
    assert deviation[0] > 0.3  # [m] it went around (or stopped), it did not walk through


@pytest.mark.parametrize("name", REACTIVE)
def test_unaware_or_distant_people_keep_their_free_motion_exactly(name):
    crowd = Crowd.from_people([[4.0, 0.0], [30.0, 5.0]], [[-0.5, 0.0], [-0.5, 0.1]])
    model = make_crowd_model(name, {"awareness": 0.0})
    contacts, _ = walk(model, crowd, 1.0, 12.0)
    assert contacts  # nobody reacts: the first person walks into the robot as in the blind crowd
    np.testing.assert_array_equal(model.positions, crowd.positions + crowd.velocities * 12.0)
    model = make_crowd_model(name)
    walk(model, crowd, 0.1, 3.0)  # the far person never comes within the perception radius
    np.testing.assert_array_equal(model.velocities[1], crowd.velocities[1])


def test_reaction_time_delays_the_reaction():
    crowd = Crowd.from_people([[4.2, 0.1]], [[-0.5, 0.0]])  # within 4 m of the robot from t = 0.4 s
    early, late = make_crowd_model("social_force", {"reaction_time": 0.0}), make_crowd_model("social_force", {"reaction_time": 1.0})
    for model in (early, late):
        walk(model, crowd, 0.1, 1.0)
    assert not np.array_equal(early.velocities, crowd.velocities)
    np.testing.assert_array_equal(late.velocities, crowd.velocities)


def test_awareness_draw_is_a_property_of_the_crowd_and_nested():
    crowd = Crowd.from_people(np.arange(40.0).reshape(20, 2), np.full((20, 2), -0.5))
    u = awareness_uniforms(crowd)
    np.testing.assert_array_equal(u, awareness_uniforms(Crowd(crowd.positions.copy(), crowd.velocities.copy())))
    half = make_crowd_model("orca", {"awareness": 0.5})
    half.reset(crowd, 0.5)
    full = make_crowd_model("orca")
    full.reset(crowd, 0.5)
    assert 3 <= half.aware.sum() <= 17 and full.aware.all()
    assert np.all(half.aware <= full.aware)


def test_orca_responsibility_is_the_share_of_the_avoidance():
    crowd = Crowd.from_people([[2.0, 0.3]], [[-0.5, 0.0]])  # would touch the robot within the 3 s horizon
    lateral = {}
    for share in (0.5, 1.0):
        model = make_crowd_model("orca", {"responsibility": share, "reaction_time": 0.0})
        model.reset(crowd, 0.5)
        model.advance(standing(0.0, 0.1), 0.0, 0.1)
        lateral[share] = abs(model.velocities[0, 1])
    assert lateral[1.0] > lateral[0.5] > 0.0


@pytest.mark.skipif(importlib.util.find_spec("pyrvo") is None, reason="pip install 'ttd-gym[reactive]'")
def test_orca_port_agrees_with_the_pyrvo_wheel_on_plain_orca():
    rng = np.random.default_rng(3)
    positions = np.column_stack([rng.uniform(1.5, 4.0, 6), rng.uniform(-1.5, 1.5, 6)])
    crowd = Crowd.from_people(positions, np.column_stack([np.full(6, -0.5), rng.uniform(-0.2, 0.2, 6)]))
    plain = {"responsibility": 0.5, "mutual_avoidance": True, "awareness": 1.0, "reaction_time": 0.0}
    robot = LIPMTrajectory(np.array([0.0, 0.1]), np.array([[[0.0, 0.0], [0.4, 0.05], [0.0, 0.0]]]), np.zeros((1, 2)), OMEGA)
    velocities = {}
    for backend in ("numpy", "pyrvo"):
        model = make_crowd_model("orca", {**plain, "backend": backend})
        model.reset(crowd, 0.5)
        model.advance(robot, 0.0, 0.1)
        velocities[backend] = model.velocities
    assert not np.allclose(velocities["numpy"], crowd.velocities)  # the step is not trivial
    np.testing.assert_allclose(velocities["numpy"], velocities["pyrvo"], atol=1e-4)  # pyrvo is float32


# --- the blind crowd and awareness 0 in the environment ------------------------------------------


def _episode(preset: str, crowd_model: str, params: dict | None, crowd: Crowd, seconds: float) -> list:
    env = gym.make("ttd_gym/CrowdWalk-v0", controller="mpc_ps", preset=preset, max_time=seconds,
                   position_error=0.15, velocity_error=0.05, crowd_model=crowd_model, crowd_params=params)
    obs, info = env.reset(seed=5, options={"crowd": crowd})
    out = [(obs, info)]
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.zeros(2))
        out.append((obs, reward, info))
        done = terminated or truncated
    out.append(env.unwrapped.people_burden())
    return out


CROWD = Crowd.from_people([[4.5, 0.3], [5.0, -1.0], [6.0, 1.2], [9.0, 0.0]], [[-0.5, 0.0], [-0.5, 0.1], [-0.5, -0.1], [-0.5, 0.0]])


@pytest.mark.parametrize("preset, seconds", [("fine", 2.5), ("paper", 4.0)])
@pytest.mark.parametrize("name", REACTIVE)
def test_awareness_zero_is_the_blind_crowd_bit_for_bit(name, preset, seconds):
    blind = _episode(preset, "blind", None, CROWD, seconds)
    unaware = _episode(preset, name, {"awareness": 0.0}, CROWD, seconds)
    np.testing.assert_equal(unaware, blind)
    assert blind[-1].max_deviation == 0.0 and blind[-1].mean_delay == 0.0 and blind[-1].affected == 0
    aware = _episode(preset, name, None, CROWD, seconds)
    assert aware[-1].affected > 0 and aware[-1].max_deviation > 0.0  # the test can tell them apart
    with pytest.raises(AssertionError):
        np.testing.assert_equal(aware, blind)


@pytest.mark.parametrize("name", REACTIVE)
def test_reactive_envs_pass_gymnasiums_checker(name):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("ttd_gym/CrowdWalk-v0", crowd_model=name, max_time=0.5)
    check_env(env.unwrapped, skip_render_check=True)


_CHILD = """
import json, sys
from evaluation.episode import run_episode
from evaluation.scenarios import make_scenario
row = run_episode("mpc_ttd", make_scenario(24, 0.15, 0.05, 3), "fine", {"max_time": 6.0, "crowd_model": "orca"})
row.pop("wall_time")
print(json.dumps(row))
"""


@pytest.mark.slow  # several seconds (worker processes): outside the inner-loop subset, in the full suite
def test_a_reactive_episode_is_the_same_in_another_process():
    from evaluation.episode import run_episode
    from evaluation.scenarios import make_scenario

    here = run_episode("mpc_ttd", make_scenario(24, 0.15, 0.05, 3), "fine", {"max_time": 6.0, "crowd_model": "orca"})
    here.pop("wall_time")
    env = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONHASHSEED": "123"}
    out = subprocess.run([sys.executable, "-c", _CHILD], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    there = json.loads(out.stdout.strip().splitlines()[-1])
    assert there == json.loads(json.dumps(here))
    assert here["crowd_model"] == "orca" and here["people_affected"] > 0 and here["people_max_deviation"] > 0.0


# --- exact contacts and clearance on piecewise-linear motion -------------------------------------


def _zigzag() -> tuple[LIPMTrajectory, PeopleMotion]:
    """A person who veers towards the robot and away again inside one 1 s interval (5 pieces)."""
    times = np.linspace(0.0, 1.0, 6)
    velocities = np.array([[[-1.0, -1.5]], [[-1.0, -1.5]], [[-1.0, 1.5]], [[-1.0, 1.5]], [[-1.0, 0.0]]])
    positions = [np.array([[1.4, 1.05]])]
    for k in range(5):
        positions.append(positions[-1] + velocities[k] * 0.2)
    origins = np.array(positions[:-1])
    motion = PeopleMotion(times, times[:-1].copy(), origins, velocities, 0.5)
    robot = LIPMTrajectory(np.array([0.0, 0.5, 1.0]), np.array([[[0.0, 0.0], [0.4, 0.0], [0.1, 0.0]],
                                                               [[0.21, 0.0], [0.45, 0.0], [0.1, 0.0]]]),
                           np.array([[0.3, 0.0], [0.2, 0.0]]), OMEGA)
    return robot, motion


def _dense(robot: LIPMTrajectory, motion: PeopleMotion, step: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(motion.start, motion.end + step / 2, step)
    gaps = np.linalg.norm(motion.positions_at(t)[:, 0, :] - robot.position(t), axis=1) - 1.0
    return t, gaps


def test_contact_is_exact_on_piecewise_linear_motion_against_dense_sampling():
    robot, motion = _zigzag()
    t, gaps = _dense(robot, motion)
    inside = np.nonzero(gaps < 0.0)[0]
    assert inside.size  # the zigzag touches the robot ...
    chord = PeopleMotion(motion.times[[0, -1]], np.zeros(1), motion.origins[:1], ((motion.breakpoints()[-1] - motion.origins[0]) / 1.0)[None], 0.5)
    assert first_contact_motion(robot, chord, 0.5) is None  # ... which the straight chord misses
    contact = first_contact_motion(robot, motion, 0.5)
    assert contact is not None and contact.person == 0
    assert t[inside[0]] - 1e-5 - 1e-6 <= contact.time <= t[inside[0]] + 1e-6
    z = motion.positions_at(contact.time)[0]
    assert np.linalg.norm(robot.position(np.array(contact.time)) - z) < 1.0
    # clearance: exact, never above the dense minimum and below it by at most what 1e-5 s sampling
    # misses at a kink of the path ((relative speed) 1e-5 s / 2); the sampled metric (tol=None)
    # above the dense minimum by at most (relative speed) dt / 2
    true_min = float(np.min(gaps))
    exact = clearance_motion(robot, motion, 0.5)
    assert true_min - 2.5 * 1e-5 / 2 <= exact <= true_min + 1e-9
    sampled = clearance_motion(robot, motion, 0.5, tol=None)
    assert exact <= sampled and true_min - 1e-12 <= sampled <= true_min + 2.5 * 0.01 / 2
    np.testing.assert_allclose(motion.breakpoints()[1:-1], motion.positions_at(motion.times[1:-1]), atol=1e-15)


def test_a_graze_between_breakpoints_is_found():
    robot, motion = _zigzag()
    graze = PeopleMotion(motion.times, motion.t_ref, motion.origins + np.array([0.0, 0.15]), motion.velocities, 0.5)
    t, gaps = _dense(robot, graze)
    assert -0.01 < np.min(gaps) < 0.0  # a shallow touch, 4 mm deep, between breakpoints
    contact = first_contact_motion(robot, graze, 0.5)
    assert contact is not None and abs(contact.time - t[np.argmax(gaps < 0.0)]) < 2e-5
    away = PeopleMotion(motion.times, motion.t_ref, motion.origins + np.array([0.0, 0.2]), motion.velocities, 0.5)
    assert np.min(_dense(robot, away)[1]) > 0.0 and first_contact_motion(robot, away, 0.5) is None


# --- configuration errors -----------------------------------------------------------------------


def test_registry_and_named_errors(monkeypatch):
    assert crowd_model_names() == ["blind", "orca", "social_force"]
    with pytest.raises(ConfigError, match="did you mean 'orca'"):
        crowd_model_config("orcaa")
    with pytest.raises(ConfigError, match="did you mean 'awareness'"):
        crowd_model_config("social_force", {"awarenes": 0.5})
    with pytest.raises(ConfigError, match=r"awareness must be in \[0, 1\], got 1.5"):
        crowd_model_config("orca", {"awareness": 1.5})
    with pytest.raises(ConfigError, match=r"max_step must be in \(0, 0.1\] s, got 0.2"):
        crowd_model_config("social_force", {"max_step": 0.2})
    with pytest.raises(ConfigError, match="responsibility must be in"):
        crowd_model_config("orca", {"responsibility": 0.0})
    with pytest.raises(ConfigError, match="reaction_time must be >= 0"):
        crowd_model_config("orca", {"reaction_time": -1.0})
    with pytest.raises(ConfigError, match="relaxation_time must be > 0"):
        crowd_model_config("social_force", {"relaxation_time": 0})
    with pytest.raises(ConfigError, match="unknown BlindConfig field"):
        crowd_model_config("blind", {"awareness": 0.5})
    with pytest.raises(ConfigError, match="backend='pyrvo' is plain ORCA"):
        OrcaConfig(backend="pyrvo")
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "pyrvo" else real(name, *a))
    with pytest.raises(ConfigError, match=r"pip install 'ttd-gym\[reactive\]'"):
        OrcaConfig(backend="pyrvo", responsibility=0.5, mutual_avoidance=True, reaction_time=0.0)
    with pytest.raises(ConfigError, match="crowd_model must be one of"):
        gym.make("ttd_gym/CrowdWalk-v0", crowd_model="helbing")
    with pytest.raises(ConfigError, match="crowd_params must be a dict"):
        gym.make("ttd_gym/CrowdWalk-v0", crowd_model="orca", crowd_params=[("awareness", 1.0)])
