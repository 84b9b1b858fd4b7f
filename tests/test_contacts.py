"""Continue-after-contact: every contact of an episode (geometry, environment, harness, report)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from evaluation import evaluate
from evaluation.metrics import contact_summary
from evaluation.report import write_report
from evaluation.results import load_results
from ttd_gym.crowd_models.base import PeopleMotion
from ttd_gym.errors import ConfigError
from ttd_gym.geometry import contacts_motion
from ttd_gym.robot.lipm import LIPMTrajectory

OMEGA = math.sqrt(9.81 / 0.814)


def _standing(t0: float, t1: float) -> LIPMTrajectory:
    """The robot at rest at the origin (CoP under the CoM) over [t0, t1]."""
    return LIPMTrajectory(times=np.array([t0, t1]), states=np.zeros((1, 3, 2)), cop_velocities=np.zeros((1, 2)),
                          omega=OMEGA)


def _walkers(t0: float, t1: float, origins, velocities) -> PeopleMotion:
    origins = np.asarray(origins, dtype=float)[None]
    velocities = np.asarray(velocities, dtype=float)[None]
    return PeopleMotion(np.array([t0, t1]), np.array([0.0]), origins, velocities, 0.5)


def test_a_person_walking_through_a_standing_robot_is_one_contact_of_the_analytic_length():
    # person from x = 3 at -0.5 m/s: enters the 1 m contact distance at t = 4 s, leaves at t = 8 s
    touching = None
    events, total = [], 0.0
    for k in range(100):  # 10 s in 0.1 s windows, the state carried across windows
        t0, t1 = 0.1 * k, 0.1 * (k + 1)
        span = contacts_motion(_standing(t0, t1), _walkers(t0, t1, [[3.0, 0.0]], [[-0.5, 0.0]]), 0.5, touching)
        touching = span.touching
        events += span.events
        total += span.contact_time
    assert len(events) == 1
    assert events[0].time == pytest.approx(4.0, abs=1e-5)
    assert events[0].normal_speed == pytest.approx(0.5, abs=1e-6)
    assert total == pytest.approx(4.0, abs=0.02)


def test_two_people_in_one_window_and_a_grazing_pass():
    # one head-on at 0.5 m/s (enters at 1.0 s) and one crossing at y = 0.6 from the side (1.5 m/s):
    # distance sqrt(x^2 + 0.36) < 1 while |x| < 0.8, entering at t = (2 - 0.8) / 1.5 = 0.8 s with
    # closing speed 1.5 * 0.8 = 1.2 m/s
    span = contacts_motion(_standing(0.0, 3.0), _walkers(0.0, 3.0, [[1.5, 0.0], [-2.0, 0.6]],
                                                          [[-0.5, 0.0], [1.5, 0.0]]), 0.5)
    times = sorted((e.time, e.person, e.normal_speed) for e in span.events)
    assert [p for _, p, _ in times] == [1, 0]
    assert times[0][0] == pytest.approx(0.8, abs=1e-5) and times[0][2] == pytest.approx(1.2, abs=1e-5)
    assert times[1][0] == pytest.approx(1.0, abs=1e-5) and times[1][2] == pytest.approx(0.5, abs=1e-5)
    # person 1 touches for 1.6 / 1.5 s from 0.8 s; person 0 from 1.0 s to the end (2 s): union [0.8, 3]
    assert span.contact_time == pytest.approx(2.2, abs=0.02)
    assert span.touching.tolist() == [True, False]
    with pytest.raises(ConfigError, match="touching must have shape"):
        contacts_motion(_standing(0.0, 1.0), _walkers(0.0, 1.0, [[3.0, 0.0]], [[0.0, 0.0]]), 0.5, np.zeros(2))


def test_env_reports_contacts_only_in_continue_mode():
    import gymnasium as gym

    import ttd_gym  # noqa: F401

    env = gym.make("ttd_gym/CrowdWalk-v0", controller="mpc_ps", crowd_size=32, max_time=2.0)
    _, info = env.reset(seed=0)
    assert "contacts_begun" not in info
    env = gym.make("ttd_gym/CrowdWalk-v0", controller="mpc_ps", crowd_size=32, max_time=2.0,
                   continue_after_collision=True)
    _, info = env.reset(seed=0)
    assert info["contacts_begun"] == 0 and info["contact_time"] == 0.0 and info["max_closing_speed"] == 0.0


@pytest.mark.slow
def test_harness_continue_mode_runs_through_contacts(tmp_path):
    # a crowd where MPC_PS collides at 9.47 s (stop mode) and then meets more people
    from evaluation.scenarios import paper_grid

    scenario = [s for s in paper_grid(1) if s.crowd_size == 32 and s.position_error == 0 and s.velocity_error == 0][0]
    stop = evaluate(["mpc_ps"], [scenario], executor="serial", progress=False, out=tmp_path / "stop")
    cont = evaluate(["mpc_ps"], [scenario], executor="serial", progress=False, out=tmp_path / "cont",
                    after_contact="continue")
    s, c = stop.iloc[0], cont.iloc[0]
    assert s.after_contact == "stop" and c.after_contact == "continue"
    assert s.collided and c.collided and c.collision_time == s.collision_time
    assert c.normal_speed == s.normal_speed and c.relative_velocity == s.relative_velocity
    assert s.contact_count == 1 and math.isnan(s.contact_time) and s.worst_closing_speed == s.normal_speed
    assert c.duration == pytest.approx(20.0) and s.duration == pytest.approx(s.collision_time)
    assert c.contact_count >= 2 and c.contact_time > 0.5 and c.worst_closing_speed >= c.normal_speed
    assert c.settings != s.settings  # the two modes never share a directory's rows
    report = write_report(tmp_path / "cont").read_text()
    assert "### Every contact" in report
    assert "### Every contact" not in write_report(tmp_path / "stop").read_text()
    back = load_results(tmp_path / "cont")
    assert back.iloc[0].contact_count == c.contact_count
    with pytest.raises(ConfigError, match="after_contact"):
        evaluate(["mpc_ps"], [scenario], executor="serial", progress=False, after_contact="go on")
    with pytest.raises(ConfigError, match="continue_after_collision"):
        evaluate(["mpc_ps"], [scenario], executor="serial", progress=False,
                 env_kwargs={"continue_after_collision": True})


def test_contact_summary_and_old_files():
    df = pd.DataFrame({
        "policy": ["a", "a", "a", "b"],
        "after_contact": ["continue", "continue", "continue", "stop"],
        "contact_count": [0.0, 1.0, 3.0, 1.0],
        "contact_time": [0.0, 2.0, 4.0, float("nan")],
        "worst_closing_speed": [float("nan"), 0.4, 0.6, 0.5],
    })
    table = contact_summary(df)
    assert list(table.index) == ["a"]
    row = table.loc["a"]
    assert row["episodes"] == 3 and row["with contact [%]"] == pytest.approx(200 / 3)
    assert row["contacts / episode"] == pytest.approx(4 / 3) and row[">= 2 contacts [%]"] == pytest.approx(100 / 3)
    assert row["contact time / episode [s]"] == pytest.approx(2.0)
    assert row["worst closing, median [m/s]"] == pytest.approx(0.5) and row["worst closing, max [m/s]"] == 0.6


def test_committed_results_without_the_contact_columns_load():
    from pathlib import Path

    df = load_results(Path(__file__).resolve().parent.parent / "results" / "fine_daqp")
    assert (df["after_contact"] == "stop").all() and df["contact_count"].isna().all()
