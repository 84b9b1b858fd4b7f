"""Tests of ``agents``: training (PPO, SAC), save/load, reproducibility, harness, mismatches."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np
import pandas as pd
import pytest

import agents
import ttd_gym  # noqa: F401  (registers the env)
from agents import ModelLoadError, ModelMismatchError
from evaluation.scenarios import paper_grid
from ttd_gym.errors import ConfigError, TTDGymError

torch = pytest.importorskip("torch")

ENV_KWARGS = {"max_time": 1.0}  # 10 steps per episode (fine preset)
SMALL = {"net_arch": [16]}


def _ppo(out: Path, seed: int = 0, timesteps: int = 256) -> agents.TrainedPolicy:
    return agents.train(
        "ppo", timesteps=timesteps, seed=seed, n_envs=1, out=out, env_kwargs=ENV_KWARGS,
        policy_kwargs=SMALL, eval_every=128, eval_episodes=2, progress=False,
    )


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory: pytest.TempPathFactory) -> agents.TrainedPolicy:
    return _ppo(tmp_path_factory.mktemp("ppo") / "run")


@pytest.fixture(scope="module")
def observations() -> np.ndarray:
    """A batch of real observations from a random rollout (crowd of 16, perception errors)."""
    env = gymnasium.make("ttd_gym/CrowdWalk-v0", position_error=0.15, velocity_error=0.05, max_time=2.0)
    obs, _ = env.reset(seed=3)
    batch = [obs]
    rng = np.random.default_rng(0)
    for _ in range(19):
        obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        batch.append(obs)
        if terminated or truncated:
            obs, _ = env.reset()
    return np.stack(batch)


def _params(policy: agents.LearnedPolicy) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in policy.model.policy.state_dict().items()}


@pytest.mark.slow  # (a process of its own or a pool: seconds; the full suite runs it)
def test_import_agents_does_not_import_torch() -> None:
    code = "import sys, agents, evaluation.cli; print('torch' in sys.modules, 'stable_baselines3' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_validation_seeds_are_disjoint_from_the_paper_grid() -> None:
    grid = {s.seed for s in paper_grid(100)}
    assert len(grid) == 3600
    val = agents.validation_seeds(2000)
    assert len(set(val)) == 2000
    assert grid.isdisjoint(val)
    assert all(0 <= s < 2**63 for s in val)
    assert agents.validation_seeds(3) == agents.validation_seeds(5)[:3]  # stable prefix
    assert agents.validation_seeds(3, base_seed=1) != agents.validation_seeds(3)


def test_ppo_run_writes_model_metadata_curves_and_checkpoints(ppo_run: agents.TrainedPolicy) -> None:
    out = ppo_run.out
    for name in ("model.zip", "model.json", "monitor.csv", "evaluations.csv", "tb/progress.csv"):
        assert (out / name).is_file(), name
    assert list((out / "tb").glob("events.out.tfevents.*"))
    assert sorted((out / "checkpoints").glob("step_*/model.zip"))  # at least one checkpoint
    assert (out / "checkpoints" / "latest.json").is_file()
    meta = json.loads((out / "model.json").read_text())
    assert meta["algo"] == "ppo" and meta["controller"] == "mpc_ttd" and meta["preset"] == "fine"
    assert meta["env_kwargs"] == ENV_KWARGS and meta["seed"] == 0 and meta["timesteps"] == 256
    assert meta["num_timesteps"] == ppo_run.num_timesteps >= 256
    layout = agents.observation_layout(8)
    assert meta["observation"] == layout.to_json() and meta["observation"]["shape"] == [16 + 7 * 8]
    assert meta["observation"]["fields"][:2] == ["com_velocity_x", "com_velocity_y"]
    assert meta["action_space"] == {"shape": [2], "low": [-1.0, -1.0], "high": [1.0, 1.0]}
    assert meta["versions"]["torch"] == torch.__version__ and meta["versions"]["ttd_gym"] == ttd_gym.__version__
    from evaluation.environment import describe

    assert meta["environment"] == describe()  # the machine and library stack it was trained on
    assert meta["training"]["status"] == "complete"
    curve = pd.read_csv(out / "evaluations.csv")
    assert list(curve["timesteps"]) == [128, 256]
    assert curve["mean_length"].le(10).all()
    monitor = pd.read_csv(out / "monitor.csv", skiprows=1)
    assert len(monitor) >= 256 // 10 - 1 and monitor["l"].le(10).all()


def test_checkpoint_loads_with_the_run_metadata(ppo_run: agents.TrainedPolicy, observations: np.ndarray) -> None:
    checkpoint = sorted((ppo_run.out / "checkpoints").glob("step_*/model.zip"))[0]
    policy = agents.load(checkpoint)
    action, _ = policy.predict(observations)
    assert action.shape == (len(observations), 2)


def test_save_load_gives_identical_predictions(ppo_run: agents.TrainedPolicy, observations: np.ndarray) -> None:
    loaded = agents.load(ppo_run.out)  # the directory
    assert (loaded.name, loaded.controller, loaded.preset) == ("ppo_mpc_ttd", "mpc_ttd", "fine")
    expected, _ = ppo_run.predict(observations)
    actual, _ = loaded.predict(observations)
    np.testing.assert_array_equal(actual, expected)
    single, state = agents.load(ppo_run.out / "model.zip").predict(observations[5])
    assert state is None
    np.testing.assert_array_equal(single, ppo_run.predict(observations[5])[0])
    np.testing.assert_allclose(single, expected[5], rtol=1e-5, atol=1e-6)  # batch vs single matmul
    # a trained policy is not the zero action of the baseline
    assert np.abs(expected).max() > 0


def test_same_seed_same_training_bit_for_bit(ppo_run: agents.TrainedPolicy, tmp_path: Path) -> None:
    again = _ppo(tmp_path / "again")
    a, b = _params(ppo_run), _params(again)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    m1 = pd.read_csv(ppo_run.out / "monitor.csv", skiprows=1)
    m2 = pd.read_csv(again.out / "monitor.csv", skiprows=1)
    pd.testing.assert_frame_equal(m1[["r", "l", "collision"]], m2[["r", "l", "collision"]])
    other = _ppo(tmp_path / "other", seed=1)
    assert any(not np.array_equal(a[k], v) for k, v in _params(other).items())


def test_sac_smoke_train_save_load(tmp_path: Path, observations: np.ndarray) -> None:
    sac = agents.train(
        "sac", timesteps=120, n_envs=1, out=tmp_path / "sac", env_kwargs=ENV_KWARGS,
        policy_kwargs=SMALL, eval_every=0, eval_episodes=1, progress=False,
        algo_kwargs={"learning_starts": 40, "batch_size": 32},
    )
    meta = agents.read_metadata(tmp_path / "sac")
    assert meta["algo"] == "sac" and meta["num_timesteps"] == 120
    loaded = agents.load(tmp_path / "sac" / "model.zip")
    assert loaded.name == "sac_mpc_ttd"
    np.testing.assert_array_equal(loaded.predict(observations)[0], sac.predict(observations)[0])
    # the actor was trained: its parameters moved away from their initial values
    assert sac.model.actor.optimizer.state  # Adam took steps
    assert len(pd.read_csv(tmp_path / "sac" / "evaluations.csv")) == 1  # final validation only


def test_harness_evaluates_a_loaded_model(ppo_run: agents.TrainedPolicy) -> None:
    from evaluation import evaluate, mcnemar

    scenarios = paper_grid(2, crowd_sizes=(16,), position_errors=(0.15,), velocity_errors=(0.05,))
    table = evaluate(
        [str(ppo_run.out / "model.zip"), "mpc_ttd"], scenarios, executor="serial", progress=False, env_kwargs=ENV_KWARGS
    )
    assert sorted(table["policy"].unique()) == ["mpc_ttd", "ppo_mpc_ttd"]
    assert len(table) == 4 and table["episode_length"].le(10).all()
    learned = table[table["policy"] == "ppo_mpc_ttd"].sort_values("scenario")
    baseline = table[table["policy"] == "mpc_ttd"].sort_values("scenario")
    assert list(learned["seed"]) == list(baseline["seed"])
    # the learned policy acts: its trajectories differ from the zero-action baseline
    assert not np.allclose(learned["distance_walked"].to_numpy(), baseline["distance_walked"].to_numpy())
    mcnemar(table, "ppo_mpc_ttd", "mpc_ttd")  # the paired test accepts the table


def _copy_with(ppo_run: agents.TrainedPolicy, tmp_path: Path, **observation: object) -> Path:
    target = tmp_path / "edited"
    shutil.copytree(ppo_run.out, target, ignore=shutil.ignore_patterns("checkpoints", "tb"))
    meta = json.loads((target / "model.json").read_text())
    meta["observation"].update(observation)
    (target / "model.json").write_text(json.dumps(meta))
    return target


def test_mismatched_observation_layout_is_refused(ppo_run: agents.TrainedPolicy, tmp_path: Path) -> None:
    other = agents.observation_layout(4)
    edited = _copy_with(ppo_run, tmp_path, **other.to_json())
    with pytest.raises(ModelMismatchError) as info:
        agents.load(edited)
    message = str(info.value)
    assert other.layout_id in message and agents.observation_layout(8).layout_id in message
    assert isinstance(info.value, TTDGymError)
    # the harness refuses it too, with the same error
    from evaluation import run_episode

    with pytest.raises(ModelMismatchError):
        run_episode(str(edited / "model.zip"), paper_grid(1, crowd_sizes=(8,), position_errors=(0.0,), velocity_errors=(0.0,))[0], env_kwargs=ENV_KWARGS)


def test_env_with_other_observed_zones_is_refused(ppo_run: agents.TrainedPolicy, observations: np.ndarray) -> None:
    with pytest.raises(ModelMismatchError, match=r"k8/.*k4/"):
        agents.load(ppo_run.out, env_kwargs={"observed_zones": 4})
    with pytest.raises(ModelMismatchError, match=r"shape \(2, 44\)"):
        ppo_run.predict(observations[:2, :44])


def test_same_shape_other_fields_is_refused(ppo_run: agents.TrainedPolicy, tmp_path: Path) -> None:
    edited = _copy_with(ppo_run, tmp_path, layout_id="crowd_walk-v0/k8/000000000000")
    with pytest.raises(ModelMismatchError, match="crowd_walk-v0/k8/000000000000"):
        agents.load(edited)


def test_missing_and_corrupt_files_raise_package_errors(ppo_run: agents.TrainedPolicy, tmp_path: Path) -> None:
    with pytest.raises(ModelLoadError, match="no saved model"):
        agents.load(tmp_path / "nowhere.zip")
    with pytest.raises(ModelLoadError, match="neither a model directory nor a .zip"):
        agents.load(ppo_run.out / "model.json")
    target = tmp_path / "corrupt"
    target.mkdir()
    shutil.copy(ppo_run.out / "model.json", target / "model.json")
    (target / "model.zip").write_bytes(b"not a zip file")
    with pytest.raises(ModelLoadError, match="cannot load model"):
        agents.load(target)
    (target / "model.json").write_text("{ truncated")
    with pytest.raises(ModelLoadError, match="cannot read model metadata"):
        agents.load(target)
    (target / "model.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(ModelLoadError, match="not ttd-gym model metadata"):
        agents.load(target)
    (target / "model.json").unlink()
    lonely = tmp_path / "lonely"
    lonely.mkdir()
    shutil.copy(ppo_run.out / "model.zip", lonely / "model.zip")
    with pytest.raises(ModelLoadError, match="no metadata"):
        agents.load(lonely)


def test_train_rejects_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="algo"):
        agents.train("dqn", timesteps=10, out=tmp_path)
    with pytest.raises(ConfigError, match="controller"):
        agents.train("ppo", controller="mpc_xx", timesteps=10, out=tmp_path)
    with pytest.raises(ConfigError, match="env_kwargs must not set 'preset'"):
        agents.train("ppo", timesteps=10, out=tmp_path, env_kwargs={"preset": "paper"})
    with pytest.raises(ConfigError, match="JSON"):
        agents.train("ppo", timesteps=10, out=tmp_path, env_kwargs={"robot": object()})
    with pytest.raises(ConfigError, match="timesteps"):
        agents.train("ppo", timesteps=0, out=tmp_path)


def test_cli_train_then_evaluate_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from evaluation.cli import main

    run = tmp_path / "cli_ppo"
    assert main(["train", "--algo", "ppo", "--timesteps", "32", "--n-envs", "1", "--max-time", "1",
                 "--net-arch", "16", "--algo-kwargs", "{\"n_steps\": 16, \"batch_size\": 16}", "--eval-episodes", "1", "--no-progress", "--out", str(run)]) == 0
    assert agents.read_metadata(run)["num_timesteps"] == 32
    out = tmp_path / "eval"
    assert main(["evaluate", "--policy", str(run / "model.zip"), "--policy", "mpc_ttd", "--policy", "mpc_ps",
                 "-k", "1", "--crowd-size", "8", "--position-error", "0", "--velocity-error", "0",
                 "--max-time", "1", "--executor", "serial", "--no-progress", "--out", str(out)]) == 0
    table = pd.read_csv(out / "episodes.csv")
    assert sorted(table["policy"]) == ["mpc_ps", "mpc_ttd", "ppo_mpc_ttd"]
    assert (out / "report.md").is_file()
    assert main(["train", "--algo", "a2c", "--timesteps", "8", "--out", str(tmp_path / "bad")]) == 2
    assert "algo" in capsys.readouterr().err


def test_training_curve_from_saved_records(ppo_run: agents.TrainedPolicy, tmp_path: Path) -> None:
    from agents.curves import training_curve, write_training_curve

    curve = training_curve(ppo_run.out, window=5)
    monitor = pd.read_csv(ppo_run.out / "monitor.csv", skiprows=1)
    assert len(curve) == len(monitor)
    assert curve["timesteps"].iloc[-1] == monitor["l"].sum()
    assert curve["reward_avg"].iloc[4] == pytest.approx(monitor["r"].iloc[:5].mean())
    assert curve["mean_speed_avg"].iloc[4] == pytest.approx(monitor["mean_speed"].iloc[:5].mean())
    csv_path, png_path = write_training_curve(ppo_run.out, tmp_path)
    assert len(pd.read_csv(csv_path)) == len(monitor) and png_path.stat().st_size > 1000
    run = tmp_path / "run"  # with the zero-action reference lines of the validation crowds
    run.mkdir()
    shutil.copy(ppo_run.out / "monitor.csv", run / "monitor.csv")
    (run / "validation_baselines.csv").write_text("strategy,mean_reward,std_reward,collision_rate,mean_distance,mean_length\n"
                                                   "mpc_ttd,1,0,0.5,1,10\nmpc_ps,1,0,0.6,1,10\n")
    assert write_training_curve(run)[1].stat().st_size > 1000
    with pytest.raises(ModelLoadError, match="no training record"):
        training_curve(tmp_path)


def test_training_closes_its_log_files(tmp_path):
    """The SB3 logger's progress.csv / TensorBoard files are closed when train() returns."""
    import gc
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        agents.train(algo="ppo", timesteps=64, n_envs=1, out=tmp_path / "run", env_kwargs={"max_time": 0.5},
                     policy_kwargs={"net_arch": [8]}, eval_every=10**9, eval_episodes=1, progress=False,
                     algo_kwargs={"n_steps": 32, "batch_size": 32})
        gc.collect()
    assert [str(w.message) for w in caught if issubclass(w.category, ResourceWarning)] == []


def test_cli_train_reward_weights(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from evaluation.cli import main

    run = tmp_path / "weighted"
    assert main(["train", "--algo", "ppo", "--timesteps", "16", "--n-envs", "1", "--max-time", "1", "--net-arch", "8",
                 "--reward-weights", '{"collision": 50, "ttd": 0}', "--algo-kwargs", '{"n_steps": 16, "batch_size": 16}',
                 "--eval-episodes", "0", "--no-progress", "--out", str(run)]) == 0
    assert agents.read_metadata(run)["env_kwargs"]["reward_weights"] == {"collision": 50, "ttd": 0}
    policy = agents.load(run)
    assert policy.metadata["env_kwargs"]["reward_weights"] == {"collision": 50, "ttd": 0}
    capsys.readouterr()
    assert main(["train", "--reward-weights", '{"speed": 1}', "--timesteps", "8", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "speed" in err and "collision" in err
    with pytest.raises(SystemExit) as exit_info:  # argparse's own one-line usage error
        main(["train", "--reward-weights", "[1]", "--timesteps", "8", "--out", str(tmp_path / "bad2")])
    assert exit_info.value.code == 2 and "expected a JSON object" in capsys.readouterr().err


def test_cli_train_with_the_activeset_solver_records_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from evaluation.cli import main

    run = tmp_path / "activeset"
    assert main(["train", "--algo", "ppo", "--timesteps", "16", "--n-envs", "1", "--max-time", "1", "--net-arch", "8",
                 "--solver", "activeset", "--algo-kwargs", '{"n_steps": 16, "batch_size": 16}',
                 "--eval-episodes", "0", "--no-progress", "--out", str(run)]) == 0
    assert agents.read_metadata(run)["env_kwargs"]["controller_options"] == {"solver": "activeset"}
    capsys.readouterr()
    assert main(["train", "--solver", "activeste", "--timesteps", "8", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "activeste" in err and "activeset" in err
