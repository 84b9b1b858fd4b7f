"""The speed-matched comparison: baselines at several reference speeds, the front, the verdicts."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import baselines
from evaluation import evaluate
from evaluation.cli import main
from evaluation.metrics import front_comparison, speed_front
from evaluation.results import load_results
from evaluation.scenarios import paper_grid
from ttd_gym.errors import ConfigError


def _rows(policy: str, speed: float, collided: list[bool]) -> list[dict]:
    return [{"policy": policy, "preset": "fine", "scenario": f"s{i}", "collided": c, "mean_speed": speed + 0.05,
             "progress_speed": speed} for i, c in enumerate(collided)]


def test_front_and_verdicts_on_a_hand_made_table():
    n = 40
    df = pd.DataFrame(
        _rows("mpc_ps@0.2", 0.15, [i < 10 for i in range(n)])
        + _rows("mpc_ps@0.4", 0.30, [i < 20 for i in range(n)])
        # faster than the 0.3 point and collides on 2 of its 20 crowds only: outside the front
        + _rows("good", 0.31, [i < 2 for i in range(n)])
        # slower than the 0.15 point and collides on 30 crowds (its 10 and 20 more): inside
        + _rows("bad", 0.14, [i < 30 for i in range(n)])
        # slower and fewer collisions: speed alone may explain it
        + _rows("slow", 0.16, [i < 9 for i in range(n)])
    )
    front = speed_front(df)
    assert list(front.index) == ["mpc_ps@0.2", "mpc_ps@0.4"]
    assert front.loc["mpc_ps@0.4", "rate [%]"] == 50.0 and front.loc["mpc_ps@0.2", "reference speed [m/s]"] == 0.2
    verdicts = front_comparison(df)
    assert verdicts.loc["good", "nearest point"] == "mpc_ps@0.4"
    assert verdicts.loc["good", "only policy"] == 0 and verdicts.loc["good", "only point"] == 18
    assert verdicts.loc["good", "verdict"] == "outside the front"
    assert verdicts.loc["bad", "nearest point"] == "mpc_ps@0.2" and verdicts.loc["bad", "verdict"] == "inside the front"
    assert verdicts.loc["slow", "verdict"] == "on the front"
    assert speed_front(df[~df["policy"].str.contains("@")]).empty


def test_front_comparison_uses_the_crowds_the_front_ran():
    n = 40
    # the front ran on the first 20 crowds only; the policy on all 40, colliding on crowds 20-39 only
    df = pd.DataFrame(
        _rows("mpc_ps@0.2", 0.15, [i < 10 for i in range(n // 2)])
        + _rows("mpc_ps@0.4", 0.30, [i < 10 for i in range(n // 2)])
        + [{**r, "progress_speed": 0.30 if i < n // 2 else 0.05} for i, r in enumerate(
            _rows("late", 0.30, [i >= n // 2 for i in range(n)]))]
    )
    verdicts = front_comparison(df)
    # on the front's 20 crowds: no collision at 0.30 m/s, against the 0.4 point's 10 of 20
    assert verdicts.loc["late", "rate [%]"] == 0.0
    assert verdicts.loc["late", "progress speed [m/s]"] == pytest.approx(0.30)
    assert verdicts.loc["late", "nearest point"] == "mpc_ps@0.4" and verdicts.loc["late", "pairs"] == 20
    assert verdicts.loc["late", "verdict"] == "outside the front"


def test_reference_speed_policies_by_name():
    policy = baselines.make("mpc_ttd@0.3")
    assert policy.name == "mpc_ttd@0.3" and policy.controller == "mpc_ttd"
    assert policy.env_kwargs == {"reference_velocity": (0.3, 0.0)}
    assert baselines.make("mpc_ttd").env_kwargs == {}
    for bad, message in (("mpc_ttd@", "must be a number"), ("mpc_ttd@-0.1", "in \\(0, 1\\]"),
                         ("mpc_tdd@0.3", "did you mean 'mpc_ttd'")):
        with pytest.raises(ConfigError, match=message):
            baselines.make(bad)
    with pytest.raises(ConfigError, match="sets the env argument 'reference_velocity' itself"):
        evaluate(["mpc_ttd@0.3"], paper_grid(1)[:1], executor="serial", progress=False,
                 env_kwargs={"reference_velocity": (0.4, 0.0)})


@pytest.mark.slow
def test_cli_reference_speeds_on_a_tiny_grid(tmp_path, capsys):
    out = tmp_path / "front"
    argv = ["evaluate", "-k", "2", "--crowd-size", "8", "--position-error", "0", "--velocity-error", "0",
            "--max-time", "4", "--reference-speeds", "0.25,0.5", "--policy", "mpc_ttd", "--workers", "1",
            "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    df = load_results(out)
    assert sorted(set(df["policy"])) == ["mpc_ps@0.25", "mpc_ps@0.5", "mpc_ttd", "mpc_ttd@0.25", "mpc_ttd@0.5"]
    slow = df[df["policy"] == "mpc_ttd@0.25"]["progress_speed"].to_numpy()
    fast = df[df["policy"] == "mpc_ttd@0.5"]["progress_speed"].to_numpy()
    assert np.all(slow < 0.26) and np.all(fast > slow)  # the reference speed reached the env
    # mpc_ttd and mpc_ttd@0.5 are the same controller at the same speed, but other settings rows
    plain = df[df["policy"] == "mpc_ttd"]
    assert set(plain["settings"]).isdisjoint(set(df[df["policy"] == "mpc_ttd@0.5"]["settings"]))
    np.testing.assert_array_equal(plain["progress_speed"].to_numpy(), fast)
    report = (out / "report.md").read_text()
    assert "### Speed-matched comparison" in report and "figures/fine_speed_front.png" in report
    assert (out / "figures" / "fine_speed_front.png").stat().st_size > 0
    assert "| mpc_ttd |" in report.split("### Speed-matched comparison", 1)[1]
    # the points are tested against the policies in the front's section only, not pair by pair:
    # with one policy besides them there is no pairwise table
    assert "### Paired comparisons" not in report
    capsys.readouterr()
