"""End to end with the real environment and baselines: the CLI, the report, executors agree."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from evaluation.cli import build_parser, main, register_subcommand
from evaluation.harness import evaluate
from evaluation.results import COLUMNS, load_results
from evaluation.scenarios import grid

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--crowd-size", "8", "--position-error", "0", "--velocity-error", "0"]


@pytest.mark.slow  # ~5 s: kept out of the fast subset (-m 'not slow'), in the full suite
def test_cli_evaluate_report_and_resume_end_to_end(tmp_path, capsys):
    out = tmp_path / "results"
    args = ["evaluate", "-k", "2", *TINY, "--max-time", "6", "--out", str(out), "--workers", "2", "--no-progress"]
    assert main(args) == 0
    df = load_results(out)
    assert len(df) == 4 and sorted(df["policy"].unique()) == ["mpc_ps", "mpc_ttd"]
    assert list(df.columns) == list(COLUMNS)
    assert (df["episode_length"] <= 60).all() and (df["duration"] <= 6.0 + 1e-9).all()
    assert (df["solver_failures"] <= df["episode_length"]).all()
    assert (df["mean_ttd"] <= 1.6 + 1e-12).all() and (df["min_ttd"] <= df["mean_ttd"] + 1e-12).all()
    collided = df[df["collided"]]
    assert collided["collision_time"].notna().all() and collided["relative_velocity"].notna().all()
    assert df.loc[~df["collided"], "collision_time"].isna().all()
    report = (out / "report.md").read_text()
    assert "The paper's findings" in report and "McNemar" in report
    for name in ("collision_time", "collision_velocity", "rate_by_crowd_size", "rate_by_error"):
        assert (out / "figures" / f"fine_{name}.png").stat().st_size > 1000
    # a rerun of the same command repeats nothing
    before = (out / "episodes.csv").read_text()
    assert main(args) == 0
    assert (out / "episodes.csv").read_text() == before
    # the report is re-drawn from saved results only
    report = (out / "report.md").read_text()
    (out / "report.md").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "report.md").read_text() == report
    capsys.readouterr()


@pytest.mark.slow  # ~5 s: kept out of the fast subset (-m 'not slow'), in the full suite
def test_cli_policy_labels_name_the_rows(tmp_path, capsys):
    """``--policy NAME=SPEC`` names a policy in the results (the same episodes as unnamed)."""
    out = tmp_path / "named"
    common = ["-k", "1", *TINY, "--max-time", "2", "--workers", "1", "--no-progress"]
    assert main(["evaluate", "--policy", "fast=mpc_ttd@0.6", "--policy", "mpc_ps", "--out", str(out), *common]) == 0
    plain = tmp_path / "plain"
    assert main(["evaluate", "--policy", "mpc_ttd@0.6", "--out", str(plain), *common]) == 0
    named, unnamed = load_results(out), load_results(plain)
    assert sorted(named["policy"].unique()) == ["fast", "mpc_ps"]
    cols = [c for c in COLUMNS if c not in ("policy", "wall_time")]
    pd.testing.assert_frame_equal(named[named["policy"] == "fast"][cols].reset_index(drop=True),
                                  unnamed[cols].reset_index(drop=True))
    capsys.readouterr()


@pytest.mark.slow  # several seconds (worker processes): outside the inner-loop subset, in the full suite
def test_executors_agree_on_the_real_environment():
    scenarios = grid((16,), (0.15,), (0.05,), 2)
    kwargs = {"env_kwargs": {"max_time": 3.0}, "progress": False}
    serial = evaluate(["mpc_ps", "mpc_ttd"], scenarios, executor="serial", **kwargs)
    local = evaluate(["mpc_ps", "mpc_ttd"], scenarios, executor="local", workers=2, **kwargs)
    pd.testing.assert_frame_equal(serial.drop(columns="wall_time"), local.drop(columns="wall_time"))
    assert (serial["episode_length"] == 30).all() or serial["collided"].any()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--policy", "mpc_pss"], "did you mean 'mpc_ps'"),
        (["evaluate", "-k", "0"], "--crowds-per-condition must be >= 1"),
        (["evaluate", "--preset", "papr"], "did you mean 'paper'"),
        (["evaluate", "--executor", "dask"], "--executor must be one of"),
        (["report", "/nonexistent/dir"], "no results"),
        (["render", "--out", "x.avi"], ".gif or .mp4"),
        (["evaluate", "--after-contact", "keep"], "--after-contact must be one of"),
        (["evaluate", "--reference-speeds", "0.2,fast"], "'fast' is not a speed"),
        (["evaluate", "--reference-speeds", "0.2,0"], "must be in (0, 1] m/s"),
        (["evaluate", "--reference-speeds", "0.2,0.2"], "repeated reference speed"),
        (["evaluate", "--policy", "bad name=mpc_ps"], "NAME=SPEC needs a NAME"),
        (["evaluate", "--policy", "fast="], "NAME=SPEC needs a NAME"),
        (["evaluate", "--policy", "mpc_ps=mpc_ttd", "--policy", "mpc_ps"], "named ['mpc_ps']"),
        (["evaluate", "--policy", "a=mpc_pss"], "did you mean 'mpc_ps'"),
    ],
)
def test_cli_bad_arguments_exit_2_with_one_line(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ttd-gym: error:") and message in err[0]
    assert not (tmp_path / "ttd-gym-results").exists()


@pytest.mark.slow  # (a process of its own or a pool: seconds; the full suite runs it)
def test_console_entry_point_prints_no_traceback(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "evaluation.cli", "evaluate", "--policy", "nope", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "unknown policy 'nope'" in proc.stderr


def test_render_writes_a_gif(tmp_path, capsys):
    import imageio.v3 as iio

    path = tmp_path / "episode.gif"
    assert main(["render", "--policy", "mpc_ps", "--seed", "3", "--max-time", "0.5", "--out", str(path)]) == 0
    frames = iio.imread(path)
    assert frames.shape[0] == 6 and frames.shape[-1] == 3
    assert "mpc_ps" in capsys.readouterr().out


def test_subcommands_can_be_registered_lazily_and_eagerly(monkeypatch, capsys):
    from evaluation import cli

    monkeypatch.setattr(cli, "SUBCOMMANDS", dict(cli.SUBCOMMANDS))
    monkeypatch.setattr(cli, "LAZY_SUBCOMMANDS", dict(cli.LAZY_SUBCOMMANDS))

    def build(parser):
        parser.add_argument("--n", type=int, default=1)
        return lambda args: print(f"hello {args.n}") or 0

    register_subcommand("hello", "say hello", build)
    register_subcommand("later", "imported when used", "test_evaluation_cli:_lazy_builder")
    assert main(["hello", "--n", "3"]) == 0 and capsys.readouterr().out == "hello 3\n"
    _, handlers = build_parser("evaluate")
    assert "later" not in handlers  # not imported unless selected
    assert main(["later"]) == 7


def _lazy_builder(parser):
    return lambda args: 7


def test_cli_interrupt_exits_130_and_says_how_to_resume(monkeypatch, tmp_path, capsys):
    import evaluation.harness

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(evaluation.harness, "evaluate", interrupted)
    assert main(["evaluate", "-k", "1", "--out", str(tmp_path), "--no-progress"]) == 130
    assert "rerun the same command to resume" in capsys.readouterr().err


def test_paper_preset_episode_caps_ttd_at_its_16_s_horizon():
    from evaluation.episode import run_episode

    row = run_episode("mpc_ttd", grid((8,), (0.0,), (0.0,), 1)[0], preset="paper", env_kwargs={"max_time": 4.0})
    assert row["preset"] == "paper" and row["episode_length"] <= 4
    # nobody is in view during the first 4 s: every TTD is +inf, recorded as the horizon N T = 16 s
    assert row["min_ttd"] == row["mean_ttd"] == 16.0
