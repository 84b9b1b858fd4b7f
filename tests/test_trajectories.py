"""--store-trajectories: per-episode arrays from which metrics are recomputed and episodes rendered."""

from __future__ import annotations

import numpy as np
import pytest

from evaluation import evaluate
from evaluation.cli import main
from evaluation.scenarios import paper_grid
from evaluation.trajectories import load_trajectory, recompute, scenes, trajectory_path
from ttd_gym.errors import ConfigError


@pytest.mark.slow
def test_stored_trajectories_recompute_the_row_and_render(tmp_path, capsys):
    grid = [s for s in paper_grid(1) if s.crowd_size == 32 and s.position_error == 0.15][:2]
    out = tmp_path / "run"
    df = evaluate(["mpc_ps", "mpc_ttd"], grid, executor="serial", progress=False, out=out,
                  env_kwargs={"max_time": 12.0}, store_trajectories=True)
    assert df["collided"].any()  # the test covers an episode stopped at a contact
    for row in df.to_dict("records"):
        trajectory = load_trajectory(trajectory_path(out, row["policy"], row["scenario"]))
        assert trajectory["meta"]["policy"] == row["policy"] and trajectory["meta"]["scenario"] == row["scenario"]
        steps = row["episode_length"]
        assert trajectory["com"].shape == (steps + 1, 2) and trajectory["people"].shape == (steps + 1, 32, 2)
        assert np.isnan(trajectory["action"][-1]).all() and not np.isnan(trajectory["action"][:-1]).any()
        again = recompute(trajectory)
        for column, value in again.items():
            assert value == row[column], column  # the same arithmetic as the harness: exact
        frames = list(scenes(trajectory))
        assert len(frames) == steps + 1 and frames[-1].collision_count == int(row["collided"])
    episode = f"mpc_ps/{grid[0].id}"
    assert main(["render", "--from", str(out), "--episode", episode, "--out", str(tmp_path / "e.gif")]) == 0
    assert (tmp_path / "e.gif").stat().st_size > 0
    assert main(["render", "--from", str(out), "--episode", "mpc_ps/none", "--out", str(tmp_path / "x.gif")]) == 2
    assert "no stored episode 'mpc_ps/none'" in capsys.readouterr().err


def test_store_trajectories_needs_an_out_directory_and_a_good_episode_id(tmp_path, capsys):
    with pytest.raises(ConfigError, match="needs an out directory"):
        evaluate(["mpc_ps"], paper_grid(1)[:1], executor="serial", progress=False, store_trajectories=True)
    assert main(["render", "--from", str(tmp_path), "--out", str(tmp_path / "x.gif")]) == 2
    assert "--from needs --episode" in capsys.readouterr().err
    assert main(["render", "--from", str(tmp_path), "--episode", "nopolicy", "--out", str(tmp_path / "x.gif")]) == 2
    assert "POLICY/SCENARIO" in capsys.readouterr().err
    with pytest.raises(ConfigError, match="no stored trajectory"):
        load_trajectory(tmp_path / "missing.npz")
    with pytest.raises(ConfigError, match="cannot name a trajectory file"):
        trajectory_path(tmp_path, "a/b", "s")
