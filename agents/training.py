"""``train``: PPO or SAC (stable-baselines3) choosing the reference adjustment of an MPC.

The learned policy acts on ``CrowdWalk-v0``'s action, an adjustment of the walking MPC's reference
velocity, so it inherits the MPC's balance guarantees; the zero action is the plain baseline.
"""

from __future__ import annotations

import importlib.util
import json
import math
import platform
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

import ttd_gym
from agents.callbacks import TqdmProgress, ValidationCallback, WallTimeLimit
from agents.envs import ENV_ID, EnvFactory
from agents.layout import layout_of_env
from agents.policy import ALGOS, FORMAT, LearnedPolicy, algo_class
from agents.seeds import VALIDATION_SPAWN_KEY
from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_choice, check_int, check_positive

__all__ = ["TrainedPolicy", "train"]

_RESERVED = ("controller", "preset", "render_mode")


class TrainedPolicy(LearnedPolicy):
    """The result of :func:`train`: a :class:`LearnedPolicy` plus the run's records.

    ``out`` (the run directory), ``validation`` (rows of ``evaluations.csv``), ``num_timesteps``,
    ``seconds`` (training wall time) and ``steps_per_second``.
    """

    def __init__(self, model: Any, metadata: Mapping[str, Any], path: Path, out: Path, validation: list[dict[str, float]]) -> None:
        super().__init__(model, metadata, path)
        self.out = out
        self.validation = validation
        self.num_timesteps = int(metadata["num_timesteps"])
        self.seconds = float(metadata["training"]["seconds"])
        self.steps_per_second = float(metadata["training"]["steps_per_second"])


def _json_kwargs(name: str, kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    if kwargs is None:
        return {}
    if not isinstance(kwargs, Mapping):
        raise ConfigError(f"{name} must be a dict or None, got {kwargs!r}")
    out = dict(kwargs)
    try:
        json.dumps(out)
    except TypeError as error:
        raise ConfigError(f"{name} must hold JSON values only (numbers, strings, lists, dicts) to be recorded in model.json: {error}") from None
    return out


def _default_algo_kwargs(algo: str, timesteps: int, n_envs: int) -> dict[str, Any]:
    if algo == "ppo":
        n_steps = max(8, min(2048, (timesteps // n_envs) // 8 * 8))
        rollout = n_steps * n_envs
        batch = next(b for b in (64, 32, 16, 8) if rollout % b == 0)
        return {"n_steps": n_steps, "batch_size": batch}
    return {"buffer_size": min(1_000_000, max(timesteps, 1000)), "learning_starts": min(100, max(1, timesteps // 4))}


def _versions() -> dict[str, str]:
    return {
        "ttd_gym": ttd_gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }


def _cpu_count() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def train(
    algo: str = "ppo",
    controller: str = "mpc_ttd",
    preset: str = "fine",
    timesteps: int = 100_000,
    seed: int = 0,
    n_envs: int | None = None,
    out: str | Path = "runs/ppo_mpc_ttd",
    env_kwargs: Mapping[str, Any] | None = None,
    policy_kwargs: Mapping[str, Any] | None = None,
    eval_every: int | None = None,
    eval_episodes: int = 5,
    progress: bool = True,
    *,
    algo_kwargs: Mapping[str, Any] | None = None,
    checkpoint_every: int | None = None,
    max_seconds: float | None = None,
    deterministic: bool = True,
    name: str | None = None,
    verbose: int = 0,
) -> TrainedPolicy:
    """Train ``algo`` on top of ``controller`` and save it to ``out``.

    Writes ``out/model.zip``, ``out/model.json`` (metadata, see :mod:`agents.policy`),
    ``out/monitor.csv`` (every training episode: reward ``r``, length ``l``, wall time ``t``,
    ``collision``), ``out/evaluations.csv`` (validation curve), ``out/tb`` (TensorBoard events and
    SB3's ``progress.csv``) and ``out/checkpoints/model_<steps>_steps.zip``.

    Arguments: ``timesteps`` (total env steps, all workers together); ``n_envs`` workers
    (default: all cores; SubprocVecEnv when > 1, DummyVecEnv for 1), worker ``i`` seeded with
    ``seed + i``; ``env_kwargs`` for ``CrowdWalk-v0`` (not ``controller``/``preset``; JSON values);
    ``policy_kwargs`` / ``algo_kwargs`` for SB3 (defaults sized to ``timesteps``: PPO ``n_steps``
    and ``batch_size``, SAC ``buffer_size`` and ``learning_starts``); ``eval_every`` timesteps
    between validations (default ``timesteps // 5``; 0: only at the end) on ``eval_episodes``
    validation crowds (:mod:`agents.seeds`, disjoint from the evaluation grid); ``checkpoint_every``
    timesteps (default ``timesteps // 4``); ``max_seconds``: stop early after this wall time;
    ``deterministic``: ``torch.set_num_threads(1)`` during training so that a run with
    ``n_envs=1`` is reproducible bit for bit.
    """
    algo = check_choice("algo", algo, tuple(ALGOS))
    import baselines

    controller = check_choice("controller", controller, tuple(baselines.names()))
    preset = check_choice("preset", preset, tuple(ttd_gym.preset_names()))
    timesteps = check_int("timesteps", timesteps, minimum=1)
    seed = check_int("seed", seed, minimum=0, maximum=2**32 - 1)
    n_envs = _cpu_count() if n_envs is None else check_int("n_envs", n_envs, minimum=1)
    env_kw = _json_kwargs("env_kwargs", env_kwargs)
    for key in _RESERVED:
        if key in env_kw:
            raise ConfigError(f"env_kwargs must not set {key!r}: pass it as train's own argument")
    pol_kw = _json_kwargs("policy_kwargs", policy_kwargs)
    alg_kw = {**_default_algo_kwargs(algo, timesteps, n_envs), **_json_kwargs("algo_kwargs", algo_kwargs)}
    for key in ("seed", "env", "policy", "device", "tensorboard_log"):
        if key in alg_kw:
            raise ConfigError(f"algo_kwargs must not set {key!r}: train sets it")
    import inspect

    accepted = sorted(p for p in inspect.signature(algo_class(algo).__init__).parameters if p not in ("self", "policy", "env", "seed", "device", "tensorboard_log", "policy_kwargs", "verbose", "_init_setup_model"))
    unknown = sorted(k for k in alg_kw if k not in accepted)
    if unknown:
        raise ConfigError(f"algo_kwargs has unknown argument(s) {unknown} for {ALGOS[algo]}; allowed: {accepted}")
    eval_every = max(timesteps // 5, 1) if eval_every is None else check_int("eval_every", eval_every, minimum=0)
    eval_episodes = check_int("eval_episodes", eval_episodes, minimum=0)
    checkpoint_every = max(timesteps // 4, 1) if checkpoint_every is None else check_int("checkpoint_every", checkpoint_every, minimum=1)
    if max_seconds is not None:
        max_seconds = check_positive("max_seconds", max_seconds)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)

    factory = EnvFactory(controller, preset, env_kw)
    probe = factory()  # validates env_kwargs here, with the env's own messages
    try:
        layout = layout_of_env(env_kw)
        if tuple(probe.observation_space.shape) != layout.shape:
            raise ConfigError(
                f"CrowdWalk-v0 produces observations of shape {probe.observation_space.shape}, but its "
                f"declared fields give {layout.describe()}: agents.layout is out of date"
            )
        action_space = probe.action_space
    finally:
        probe.close()

    threads = torch.get_num_threads()
    if deterministic:
        torch.set_num_threads(1)
    vec_env: Any = None
    logger: Any = None
    try:
        set_random_seed(seed)
        vec_cls = DummyVecEnv if n_envs == 1 else SubprocVecEnv
        vec_kwargs = {} if n_envs == 1 else {"start_method": "spawn"}
        vec_env = VecMonitor(vec_cls([factory] * n_envs, **vec_kwargs), filename=str(out / "monitor.csv"), info_keywords=("collision",))
        vec_env.seed(seed)
        model = algo_class(algo)("MlpPolicy", vec_env, seed=seed, device="cpu", policy_kwargs=pol_kw or None, verbose=verbose, **alg_kw)
        logger = configure(str(out / "tb"), ["tensorboard", "csv"])
        model.set_logger(logger)

        run_name = name or f"{algo}_{controller}"
        meta: dict[str, Any] = {
            "format": FORMAT,
            "name": run_name,
            "algo": algo,
            "controller": controller,
            "preset": preset,
            "env_id": ENV_ID,
            "env_kwargs": env_kw,
            "observation": layout.to_json(),
            "action_space": {
                "shape": list(action_space.shape),
                "low": action_space.low.tolist(),
                "high": action_space.high.tolist(),
            },
            "policy_kwargs": pol_kw,
            "algo_kwargs": alg_kw,
            "seed": seed,
            "timesteps": timesteps,
            "num_timesteps": 0,
            "n_envs": n_envs,
            "validation": {"spawn_key": [VALIDATION_SPAWN_KEY, "index"], "base_seed": 0, "episodes": eval_episodes, "every": eval_every},
            "training": {"status": "running", "deterministic": deterministic},
            "versions": _versions(),
        }
        (out / "model.json").write_text(json.dumps(meta, indent=2))  # checkpoints are loadable meanwhile

        validation = ValidationCallback(factory, eval_every, eval_episodes, out / "evaluations.csv")
        callbacks: list[BaseCallback] = [
            CheckpointCallback(max(checkpoint_every // n_envs, 1), str(out / "checkpoints"), name_prefix="model"),
            validation,
        ]
        limit = WallTimeLimit(max_seconds) if max_seconds is not None else None
        if limit is not None:
            callbacks.append(limit)
        rich = importlib.util.find_spec("rich") is not None
        if progress and not rich:
            callbacks.append(TqdmProgress(timesteps))
        start = time.perf_counter()
        model.learn(total_timesteps=timesteps, callback=CallbackList(callbacks), progress_bar=progress and rich)
        seconds = time.perf_counter() - start
        model.save(out / "model.zip")
    finally:
        if logger is not None:
            logger.close()  # its progress.csv and TensorBoard files
        if vec_env is not None:
            vec_env.close()
        torch.set_num_threads(threads)

    meta["num_timesteps"] = int(model.num_timesteps)
    meta["training"] = {
        "status": "stopped at max_seconds" if limit is not None and limit.stopped else "complete",
        "deterministic": deterministic,
        "seconds": seconds,
        "steps_per_second": model.num_timesteps / seconds if seconds > 0 else math.nan,
        "max_seconds": max_seconds,
        "final_validation": validation.rows[-1] if validation.rows else None,
    }
    (out / "model.json").write_text(json.dumps(meta, indent=2))
    return TrainedPolicy(model, meta, out / "model.zip", out, validation.rows)


