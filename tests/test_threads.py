"""Worker processes get single-threaded numerical libraries (ttd_gym.threads): the harness's pool
and the RL trainer's vectorised envs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ttd_gym.threads import SINGLE_THREAD_ENV, single_threaded_children


def _child_env(names: list[str]) -> list[str]:
    code = f"import os; print(','.join(os.environ.get(k, '-') for k in {names!r}))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip().split(",")


def test_children_started_inside_are_single_threaded_and_the_environment_is_restored(monkeypatch: pytest.MonkeyPatch) -> None:
    names = list(SINGLE_THREAD_ENV)
    for name in names:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")  # the user's own setting is kept
    with single_threaded_children():
        inside = _child_env(names)
    assert dict(zip(names, inside, strict=True)) == {**SINGLE_THREAD_ENV, "MKL_NUM_THREADS": "3"}
    assert os.environ["MKL_NUM_THREADS"] == "3"
    assert all(name not in os.environ for name in names if name != "MKL_NUM_THREADS")
    assert _child_env(["OPENBLAS_NUM_THREADS"]) == ["-"]


def test_the_trainers_subprocess_envs_start_single_threaded(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """What the environment holds when ``agents.train`` starts its SubprocVecEnv workers (the
    workers themselves replaced by in-process ones, so the test stays fast)."""
    pytest.importorskip("torch")
    import agents
    import agents.training as training
    from stable_baselines3.common.vec_env import DummyVecEnv

    for name in SINGLE_THREAD_ENV:
        monkeypatch.delenv(name, raising=False)
    seen: list[dict[str, str | None]] = []

    def recording(env_fns, start_method=None):
        seen.append({k: os.environ.get(k) for k in SINGLE_THREAD_ENV})
        return DummyVecEnv(env_fns)

    monkeypatch.setattr(training, "SubprocVecEnv", recording)
    agents.train("ppo", timesteps=32, n_envs=2, out=tmp_path / "run", env_kwargs={"max_time": 1.0}, eval_episodes=0,
                 policy_kwargs={"net_arch": [8]}, algo_kwargs={"n_steps": 16, "batch_size": 16, "n_epochs": 1},
                 progress=False)
    assert seen == [dict(SINGLE_THREAD_ENV)]
    assert all(name not in os.environ for name in SINGLE_THREAD_ENV)
