"""Tests of grid training, the algorithms by name, checkpoints and resume, and rl-zoo3 (issue 15)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np
import pandas as pd
import pytest

import agents
import ttd_gym  # noqa: F401  (registers the envs)
from agents import ResumeError
from agents.grid import GridCrowdWalkEnv, TrainingGrid
from agents.seeds import reserved_seeds, training_draw
from evaluation.scenarios import grid as scenario_grid
from evaluation.scenarios import paper_grid
from ttd_gym.errors import ConfigError, TTDGymError

torch = pytest.importorskip("torch")

ROOT = Path(__file__).resolve().parents[1]
FAST = {"max_time": 1.0}  # 10 steps per episode (fine preset)
SMALL = {"net_arch": [16]}
PPO_KW = {"n_steps": 16, "batch_size": 16, "n_epochs": 1}


# --- the training seed stream ------------------------------------------------------------------


def test_training_seeds_never_meet_evaluation_or_validation_seeds() -> None:
    evaluation = {s.seed for b in range(3) for s in paper_grid(100, b)}
    # other conditions and later crowds than the reserved set (disjoint by the stream, not by rejection)
    evaluation |= {s.seed for s in scenario_grid((2, 12, 40), (0.05,), (0.02,), 300, base_seed=7)}
    evaluation |= set(agents.validation_seeds(2000))
    train = {training_draw(seed, worker, episode)[0] for seed in range(3) for worker in range(4) for episode in range(4000)}
    assert len(train) == 3 * 4 * 4000  # no repeats within the stream either
    assert train.isdisjoint(evaluation)
    assert train.isdisjoint(reserved_seeds())
    assert all(0 <= s < 2**63 for s in train)
    assert training_draw(0, 1, 5) == training_draw(0, 1, 5) != training_draw(0, 0, 5)


def test_a_training_seed_that_hits_the_reserved_set_is_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    import agents.seeds as seeds

    first = training_draw(3, 0, 0)
    monkeypatch.setattr(seeds, "reserved_seeds", lambda: frozenset({first[0]}))
    again = seeds.training_draw(3, 0, 0)
    assert again[0] != first[0] and again[1] == first[1]


# --- the grid env --------------------------------------------------------------------------------


def test_grid_env_draws_every_condition_deterministically_and_matches_crowdwalk() -> None:
    env = gymnasium.make("ttd_gym/CrowdWalkGrid-v0", grid="paper", seed=0, worker=0, max_time=0.5)
    seen, first = set(), []
    for episode in range(160):
        obs, info = env.reset()
        assert env.observation_space.contains(obs)
        seen.add(info["condition"])
        if episode < 3:
            first.append((info["condition"], info["crowd_seed"], obs.copy()))
    assert len(seen) >= 30  # of 36, drawn uniformly
    # the same seed gives the same first episodes
    again = GridCrowdWalkEnv(grid="paper", seed=0, max_time=0.5)
    for condition, crowd_seed, obs in first:
        o, info = again.reset()
        assert (info["condition"], info["crowd_seed"]) == (condition, crowd_seed)
        np.testing.assert_array_equal(o, obs)
    # an episode is exactly CrowdWalk-v0's on that condition and seed
    condition, crowd_seed, obs = first[1]
    z, p, v = TrainingGrid.paper().conditions[condition]
    plain = gymnasium.make("ttd_gym/CrowdWalk-v0", crowd_size=z, position_error=p, velocity_error=v, max_time=0.5)
    np.testing.assert_array_equal(plain.reset(seed=crowd_seed)[0], obs)
    # the stream position survives a save / restore, and a seeded reset restarts it
    state = again.stream_state()
    after = [again.reset()[1]["crowd_seed"] for _ in range(2)]
    again.set_stream_state(state)
    assert [again.reset()[1]["crowd_seed"] for _ in range(2)] == after
    assert again.reset(seed=0)[1]["crowd_seed"] == first[0][1]
    for e in (env, again, plain):
        e.close()


def test_grid_arguments_are_checked() -> None:
    with pytest.raises(ConfigError, match="crowd_sizes"):
        TrainingGrid((8, 8), (0.0,), (0.0,))
    with pytest.raises(ConfigError, match="position_errors\\[0\\]"):
        TrainingGrid((8,), (-0.1,), (0.0,))
    with pytest.raises(ConfigError, match="unknown key"):
        TrainingGrid.from_json({"crowd_size": [8]})
    with pytest.raises(ConfigError, match="grid must be 'paper'"):
        TrainingGrid.from_json("papers")
    with pytest.raises(ConfigError, match="sets 'crowd_size' per episode"):
        GridCrowdWalkEnv(grid="paper", crowd_size=8)
    with pytest.raises(ConfigError, match="env_kwargs must not set \\['crowd_size'\\] when training on a grid"):
        agents.train("ppo", timesteps=16, out="/nonexistent/never", grid="paper", env_kwargs={"crowd_size": 8})


# --- the algorithms by name ------------------------------------------------------------------------


@pytest.mark.parametrize("algo", ["ppo", "sac", "recurrent_ppo", "ppo_lagrangian"])
def test_each_algorithm_trains_on_the_grid_saves_loads_and_predicts(algo: str, tmp_path: Path) -> None:
    policy_kwargs = {"net_arch": [16], "lstm_hidden_size": 8} if algo == "recurrent_ppo" else SMALL
    algo_kwargs = {"learning_starts": 16, "batch_size": 16} if algo == "sac" else PPO_KW
    run = agents.train(algo, timesteps=64, n_envs=1, out=tmp_path / algo, env_kwargs=FAST, grid="paper",
                       policy_kwargs=policy_kwargs, algo_kwargs=algo_kwargs, eval_every=32, eval_episodes=2,
                       checkpoint_every=32, progress=False)
    assert run.num_timesteps == 64
    meta = agents.read_metadata(tmp_path / algo)
    assert meta["algo"] == algo and meta["grid"] == TrainingGrid.paper().to_json()
    assert meta["training"]["status"] == "complete"
    loaded = agents.load(tmp_path / algo)  # safe: nothing unpickled
    obs = np.stack([gymnasium.make("ttd_gym/CrowdWalk-v0", crowd_size=8, position_error=0.3, velocity_error=0.1).reset(seed=s)[0] for s in range(3)])
    expected, _ = run.predict(obs)
    actual, state = loaded.predict(obs, episode_start=np.ones(3, dtype=bool))
    np.testing.assert_allclose(actual, expected, rtol=1e-6, atol=1e-7)
    assert actual.shape == (3, 2) and np.all(np.abs(actual) <= 1)
    if algo == "recurrent_ppo":
        assert state is not None  # the LSTM state comes back for the next step
    progress = pd.read_csv(tmp_path / algo / "tb" / "progress.csv")
    assert {"rollout/collision_rate", "rollout/mean_speed"} <= set(progress.columns)
    if algo == "ppo_lagrangian":
        assert "lagrangian/lambda" in progress.columns
        assert meta["algo_kwargs"]["cost_limit"] == 0.05
        assert meta["training"]["lagrange_multiplier"] == loaded.model.lagrange_multiplier >= 0
    monitor = pd.read_csv(tmp_path / algo / "monitor.csv", skiprows=1)
    assert {"collision", "mean_speed", "crowd_size", "position_error", "velocity_error"} <= set(monitor.columns)
    assert monitor["crowd_size"].nunique() > 1  # conditions vary per episode


def test_bad_algorithm_and_cost_limit_are_named_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="algo must be one of \\['ppo', 'sac', 'recurrent_ppo', 'ppo_lagrangian'\\], got 'trpo'"):
        agents.train("trpo", timesteps=16, out=tmp_path)
    for bad in (-0.1, float("nan"), float("inf"), "0.1", True):
        with pytest.raises(ConfigError, match="cost_limit must be a finite number >= 0"):
            agents.train("ppo_lagrangian", timesteps=16, out=tmp_path, cost_limit=bad)
    with pytest.raises(ConfigError, match="cost_limit applies only to algo 'ppo_lagrangian', got algo 'ppo'"):
        agents.train("ppo", timesteps=16, out=tmp_path, cost_limit=0.1)
    with pytest.raises(ConfigError, match="lambda_lr must be > 0"):
        agents.train("ppo_lagrangian", timesteps=16, out=tmp_path, lambda_lr=0.0)
    with pytest.raises(ConfigError, match="unknown argument\\(s\\) \\['nstep'\\]"):
        agents.train("ppo_lagrangian", timesteps=16, out=tmp_path, algo_kwargs={"nstep": 8})


class _CostEnv(gymnasium.Env):
    """Reward 1 every step, cost 1 on every other step, episodes of 4 steps."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(2, np.float32), 1.0, False, self.t >= 4, {"cost": float(self.t % 2 == 0)}


def test_lagrangian_shapes_rewards_and_updates_the_multiplier_by_dual_ascent() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.lagrangian import LagrangianPPO

    model = LagrangianPPO("MlpPolicy", DummyVecEnv([_CostEnv]), n_steps=8, batch_size=8, n_epochs=1, cost_limit=0.5,
                          lambda_lr=0.25, lambda_init=1.5, seed=0, device="cpu")
    buffer_rewards = []
    model.learn(8, callback=None)
    buffer_rewards = model.rollout_buffer.rewards[:, 0].copy()
    # shaped with the multiplier of that rollout (1.5): 1 - 1.5 c; the last step of each episode
    # also gets the bootstrapped value of its truncation, so compare the non-final steps only
    np.testing.assert_allclose(buffer_rewards[[0, 1, 2, 4, 5, 6]], [1.0, -0.5, 1.0, 1.0, -0.5, 1.0], rtol=1e-6)
    # two episodes of cost 2 each: lambda <- 1.5 + 0.25 (2 - 0.5)
    assert model.lagrange_multiplier == pytest.approx(1.875)
    assert model.update_multiplier([0.0] * 3) == pytest.approx(1.75)
    assert model.update_multiplier([]) == pytest.approx(1.75)  # no episode ended: no step
    for _ in range(20):
        model.update_multiplier([0.0])
    assert model.lagrange_multiplier == 0.0  # projected on lambda >= 0


# --- checkpoints and resume ------------------------------------------------------------------------


def _train_small(out: Path, algo: str = "ppo", timesteps: int = 64, **kw: object) -> agents.TrainedPolicy:
    algo_kwargs = {"learning_starts": 8, "batch_size": 8} if algo == "sac" else PPO_KW
    return agents.train(algo, timesteps=timesteps, n_envs=1, out=out, env_kwargs={**FAST, "crowd_size": 4},
                        policy_kwargs=SMALL, algo_kwargs=algo_kwargs, eval_every=32, eval_episodes=1,
                        checkpoint_every=32, progress=False, **kw)


def test_resume_continues_counter_records_and_seed_streams(tmp_path: Path) -> None:
    out = tmp_path / "run"
    first = _train_small(out, timesteps=64)
    state = json.loads((out / "checkpoints" / "step_000000000064" / "state.json").read_text())
    assert state["num_timesteps"] == 64 and state["streams"][0]["worker"] == 0
    rows_before = len(pd.read_csv(out / "monitor.csv", skiprows=1))
    assert state["monitor_rows"] == rows_before
    resumed = agents.resume(out, timesteps=128, progress=False)
    assert resumed.num_timesteps == 128
    meta = agents.read_metadata(out)
    assert meta["num_timesteps"] == 128 and meta["training"]["resumed_from"] == 64
    assert meta["training"]["seconds"] > first.seconds
    monitor = pd.read_csv(out / "monitor.csv", skiprows=1)
    assert len(monitor) > rows_before and monitor["l"].le(10).all()
    assert list(pd.read_csv(out / "evaluations.csv")["timesteps"]) == [32, 64, 96, 128]
    later = json.loads((out / "checkpoints" / "step_000000000128" / "state.json").read_text())
    assert later["streams"][0]["episode"] > state["streams"][0]["episode"]  # the stream went on, not restarted
    assert (out / "tb" / "progress_from_64.csv").is_file()
    with pytest.raises(ResumeError, match="already trained 128 of timesteps=128"):
        agents.resume(out, progress=False)


def test_sac_resume_restores_the_replay_buffer(tmp_path: Path) -> None:
    out = tmp_path / "sac"
    _train_small(out, algo="sac", timesteps=48)
    latest = out / "checkpoints" / "step_000000000048"
    assert (latest / "replay.npz").is_file()
    assert not (out / "checkpoints" / "step_000000000032" / "replay.npz").exists()  # only the latest keeps it
    with np.load(latest / "replay.npz") as saved:
        observations = saved["observations"].copy()
    assert len(observations) == 48
    resumed = agents.resume(out, timesteps=64, progress=False)
    buffer = resumed.model.replay_buffer
    assert buffer.pos == 64  # the 48 restored transitions plus the 16 new ones
    np.testing.assert_array_equal(buffer.observations[:48], observations)
    assert not (latest / "replay.npz").exists() and (out / "checkpoints" / "step_000000000064" / "replay.npz").is_file()


def test_resume_refuses_what_is_not_a_resumable_run(tmp_path: Path) -> None:
    with pytest.raises(ResumeError, match="is not a training run directory"):
        agents.resume(tmp_path / "nothing")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "model.json").write_text('{"format": "other"}')
    with pytest.raises(ResumeError, match="is not a training run directory"):
        agents.resume(tmp_path / "foreign")
    out = tmp_path / "run"
    _train_small(out, timesteps=32)
    with pytest.raises(ResumeError, match="cannot resume .* with algo='sac': the run was trained with algo='ppo'"):
        agents.resume(out, timesteps=64, algo="sac")
    with pytest.raises(ResumeError, match="with seed=1: the run was trained with seed=0"):
        agents.resume(out, timesteps=64, seed=1)
    with pytest.raises(ResumeError, match="with n_envs=2"):
        agents.resume(out, timesteps=64, n_envs=2)
    with pytest.raises(ConfigError, match="unknown setting"):
        agents.resume(out, timesteps=64, colour="red")
    (out / "checkpoints" / "latest.json").unlink()
    with pytest.raises(ResumeError, match="has no checkpoint to resume from"):
        agents.resume(out, timesteps=64)
    assert issubclass(ResumeError, TTDGymError)


def test_cli_grid_lagrangian_and_resume_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from evaluation.cli import main

    run = tmp_path / "cli"
    assert main(["train", "--algo", "ppo_lagrangian", "--cost-limit", "0.1", "--timesteps", "32", "--n-envs", "1",
                 "--crowd-sizes", "2", "4", "--position-errors", "0", "0.15", "--max-time", "1", "--net-arch", "8",
                 "--algo-kwargs", '{"n_steps": 16, "batch_size": 16}', "--eval-episodes", "1", "--checkpoint-every", "16",
                 "--no-progress", "--out", str(run)]) == 0
    meta = agents.read_metadata(run)
    assert meta["grid"] == {"crowd_sizes": [2, 4], "position_errors": [0.0, 0.15], "velocity_errors": [0.0]}
    assert meta["algo_kwargs"]["cost_limit"] == 0.1
    assert main(["train", "--resume", "--timesteps", "48", "--no-progress", "--out", str(run)]) == 0
    assert agents.read_metadata(run)["num_timesteps"] == 48
    capsys.readouterr()
    assert main(["train", "--resume", "--algo", "ppo", "--timesteps", "64", "--out", str(run)]) == 2
    assert "algo='ppo': the run was trained with algo='ppo_lagrangian'" in capsys.readouterr().err
    assert main(["train", "--resume", "--out", str(tmp_path / "missing")]) == 2
    assert "is not a training run directory" in capsys.readouterr().err
    assert main(["train", "--algo", "ppo_lagrangian", "--cost-limit", "-1", "--timesteps", "8", "--out", str(tmp_path / "b")]) == 2
    assert "cost_limit must be a finite number >= 0" in capsys.readouterr().err
    assert main(["train", "--grid", "paper", "--crowd-size", "8", "--timesteps", "8", "--out", str(tmp_path / "b")]) == 2
    assert "--crowd-size set one condition" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path / "b")]) == 2
    assert "--timesteps is required" in capsys.readouterr().err


def _wait_for_checkpoint(out: Path, steps: int, proc: subprocess.Popen, limit: float = 120.0) -> int:
    deadline = time.monotonic() + limit
    while time.monotonic() < deadline:
        latest = out / "checkpoints" / "latest.json"
        if latest.is_file():
            step = json.loads(latest.read_text())["step"]
            if step >= steps:
                return step
        if proc.poll() is not None:
            raise AssertionError(f"training exited early ({proc.returncode}): {proc.stderr.read() if proc.stderr else ''}")
        time.sleep(0.2)
    raise AssertionError(f"no checkpoint at {steps} timesteps within {limit} s")


@pytest.mark.slow
def test_sigkill_then_resume_with_two_subprocess_envs(tmp_path: Path) -> None:
    """A real kill (SIGKILL to the trainer and its SubprocVecEnv workers), then ``--resume``."""
    out = tmp_path / "killed"
    args = ["train", "--algo", "ppo", "--timesteps", "100000", "--n-envs", "2", "--grid", "paper", "--max-time", "1",
            "--net-arch", "8", "--algo-kwargs", '{"n_steps": 16, "batch_size": 32, "n_epochs": 1}', "--eval-episodes", "0",
            "--checkpoint-every", "32", "--no-progress", "--out", str(out)]
    code = f"from evaluation.cli import main; raise SystemExit(main({args!r}))"
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, start_new_session=True, stderr=subprocess.PIPE, text=True)
    try:
        step = _wait_for_checkpoint(out, 96, proc)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert agents.read_metadata(out / "model.json")["training"]["status"] == "running"  # it never finished
    assert not (out / "model.zip").exists()
    step = json.loads((out / "checkpoints" / "latest.json").read_text())["step"]
    assert step >= 96 and step % 32 == 0
    assert not list((out / "checkpoints").glob("step_*/model.zip")) or all(
        (p.parent / "state.json").is_file() for p in (out / "checkpoints").glob("step_*/model.zip")
    )
    before = json.loads((out / "checkpoints" / f"step_{step:012d}" / "state.json").read_text())
    from evaluation.cli import main

    target = step + 64
    start = time.perf_counter()
    assert main(["train", "--resume", "--timesteps", str(target), "--no-progress", "--out", str(out)]) == 0
    resume_seconds = time.perf_counter() - start
    meta = agents.read_metadata(out)
    assert meta["num_timesteps"] == target and meta["training"]["status"] == "complete"
    assert meta["training"]["resumed_from"] == step and meta["n_envs"] == 2
    after = json.loads((out / "checkpoints" / f"step_{target:012d}" / "state.json").read_text())
    for old, new in zip(before["streams"], after["streams"], strict=True):
        assert new["worker"] == old["worker"] and new["seed"] == old["seed"] and new["episode"] > old["episode"]
    monitor = pd.read_csv(out / "monitor.csv", skiprows=1)
    assert len(monitor) >= after["monitor_rows"] > before["monitor_rows"]
    agents.load(out).predict(np.zeros(72, np.float32))
    print(f"resume of {target - step} steps took {resume_seconds:.1f} s")


# --- rl-zoo3 ---------------------------------------------------------------------------------------


@pytest.mark.slow
def test_rl_zoo3_trains_with_the_shipped_hyperparameters(tmp_path: Path) -> None:
    pytest.importorskip("rl_zoo3")
    conf = ROOT / "agents" / "hyperparams" / "ppo.yml"
    assert conf.is_file()
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "ttd_gym/CrowdWalkGrid-v0", "--gym-packages", "ttd_gym",
           "-n", "64", "--conf-file", str(conf), "--env-kwargs", "max_time:1.0", "--hyperparams", "n_envs:1", "n_steps:32",
           "batch_size:32", "-f", str(tmp_path), "--seed", "0", "--eval-freq", "-1"]
    done = subprocess.run(cmd, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    saved = list(tmp_path.glob("ppo/*/ttd_gym-CrowdWalkGrid-v0.zip"))
    assert len(saved) == 1
