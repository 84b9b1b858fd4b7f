"""``train`` / ``resume``: PPO, SAC, RecurrentPPO or Lagrangian PPO choosing an MPC's reference adjustment.

The learned policy acts on ``CrowdWalk-v0``'s action, an adjustment of the walking MPC's reference
velocity, so it inherits the MPC's balance guarantees; the zero action is the plain baseline.

Every run trains on :class:`agents.grid.GridCrowdWalkEnv` workers: one crowd condition (the
``crowd_size`` / ``position_error`` / ``velocity_error`` of ``env_kwargs``) or a grid of them
(``grid=``), a fresh crowd every episode from the training seed stream of :mod:`agents.seeds`
(never an evaluation or validation crowd). Checkpoints (:mod:`agents.checkpoints`) are written at
rollout boundaries; :func:`resume` continues a killed or stopped run from the latest one.
"""

from __future__ import annotations

import importlib.util
import inspect
import json
import math
import os
import platform
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger, make_output_format
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

import ttd_gym
from agents import checkpoints as ckpt
from agents.callbacks import EpisodeStats, RunCheckpoint, TqdmProgress, ValidationCallback, WallTimeLimit
from agents.envs import ENV_ID, EnvFactory, GridEnvFactory
from agents.errors import ResumeError
from agents.grid import CONDITION_KEYS, TrainingGrid
from agents.layout import layout_of_env
from agents.policy import (
    ALGOS,
    FORMAT,
    ON_POLICY,
    POLICIES,
    LearnedPolicy,
    _safe_objects,
    algo_class,
    read_metadata,
)
from agents.seeds import TRAINING_SPAWN_KEY, VALIDATION_SPAWN_KEY
from ttd_gym.errors import ConfigError
from ttd_gym.threads import single_threaded_children
from ttd_gym.validation import check_choice, check_int, check_positive

__all__ = ["MONITOR_KEYWORDS", "TrainedPolicy", "resume", "train"]

_RESERVED = ("controller", "preset", "render_mode")
#: Info keys recorded per training episode in ``monitor.csv`` (besides ``r``, ``l``, ``t``).
MONITOR_KEYWORDS = ("collision", "mean_speed", "crowd_size", "position_error", "velocity_error")
#: Settings of a run that ``resume`` checks against the recorded ones (``timesteps`` may grow).
_SETTINGS = (
    "algo", "controller", "preset", "seed", "n_envs", "env_kwargs", "grid", "policy_kwargs", "algo_kwargs",
    "eval_every", "eval_episodes", "checkpoint_every", "deterministic", "name",
)


class TrainedPolicy(LearnedPolicy):
    """The result of :func:`train`: a :class:`LearnedPolicy` plus the run's records.

    ``out`` (the run directory), ``validation`` (rows of ``evaluations.csv``), ``num_timesteps``,
    ``seconds`` (training wall time, all segments of a resumed run) and ``steps_per_second``.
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
    if algo in ON_POLICY:
        n_steps = max(8, min(2048, (timesteps // n_envs) // 8 * 8))
        rollout = n_steps * n_envs
        batch = next(b for b in (64, 32, 16, 8) if rollout % b == 0)
        return {"n_steps": n_steps, "batch_size": batch}
    return {"buffer_size": min(1_000_000, max(timesteps, 1000)), "learning_starts": min(100, max(1, timesteps // 4))}


def _accepted_kwargs(cls: Any) -> list[str]:
    """Keyword arguments of ``cls.__init__`` and of its bases' (a subclass passing ``**kwargs`` on)."""
    skip = {"self", "policy", "env", "seed", "device", "tensorboard_log", "policy_kwargs", "verbose", "_init_setup_model", "args", "kwargs"}
    names: set[str] = set()
    for klass in cls.__mro__:
        if "__init__" in vars(klass):
            names.update(p for p in inspect.signature(klass.__init__).parameters if p not in skip)
    return sorted(names)


def _versions() -> dict[str, str]:
    versions = {
        "ttd_gym": ttd_gym.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
        "gymnasium": gymnasium.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
    }
    if importlib.util.find_spec("sb3_contrib") is not None:
        import sb3_contrib

        versions["sb3_contrib"] = sb3_contrib.__version__
    return versions


def _environment() -> dict[str, Any]:
    from evaluation.environment import describe

    return describe()


def _cpu_count() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _grid_of(grid: Any, env_kw: dict[str, Any]) -> tuple[TrainingGrid, dict[str, Any] | None]:
    """The training grid and its JSON record (None for a single condition given by env_kwargs)."""
    if grid is None:
        return TrainingGrid.single(
            env_kw.get("crowd_size", 16), env_kw.get("position_error", 0.0), env_kw.get("velocity_error", 0.0)
        ), None
    conflicting = [k for k in CONDITION_KEYS if k in env_kw]
    if conflicting:
        raise ConfigError(f"env_kwargs must not set {conflicting} when training on a grid: give the values in grid")
    resolved = TrainingGrid.from_json(grid)
    return resolved, resolved.to_json()


def condition_factories(controller: str, preset: str, grid: Any, env_kwargs: Mapping[str, Any]) -> list[EnvFactory]:
    """One env factory per condition of a run (its grid's, or the one condition of ``env_kwargs``),
    in the grid's order: what validation crowd ``i`` runs on is ``factories[i % len(factories)]``."""
    env_kw = dict(env_kwargs)
    training_grid, _ = _grid_of(grid, env_kw if grid is None else {})
    base_kw = {k: v for k, v in env_kw.items() if k not in CONDITION_KEYS}
    return [EnvFactory(controller, preset, {**base_kw, **training_grid.condition_kwargs(i)}) for i in range(len(training_grid.conditions))]


def _settings(
    algo: Any, controller: Any, preset: Any, timesteps: Any, seed: Any, n_envs: Any, env_kwargs: Any, policy_kwargs: Any,
    eval_every: Any, eval_episodes: Any, algo_kwargs: Any, checkpoint_every: Any, deterministic: Any, name: Any,
    grid: Any, cost_limit: Any, lambda_lr: Any,
) -> dict[str, Any]:
    """Validate train's arguments; the run's settings as recorded in model.json."""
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
    _, grid_json = _grid_of(grid, env_kw)
    pol_kw = _json_kwargs("policy_kwargs", policy_kwargs)
    given = _json_kwargs("algo_kwargs", algo_kwargs)
    if algo == "ppo_lagrangian":
        from agents.lagrangian import check_cost_limit

        for key, value in (("cost_limit", cost_limit), ("lambda_lr", lambda_lr)):
            if value is not None:
                if key in given:
                    raise ConfigError(f"{key} is given twice (as an argument and in algo_kwargs)")
                given[key] = check_cost_limit(key, value)
        given.setdefault("cost_limit", 0.05)
    else:
        for key, value in (("cost_limit", cost_limit), ("lambda_lr", lambda_lr)):
            if value is not None:
                raise ConfigError(f"{key} applies only to algo 'ppo_lagrangian', got algo {algo!r}")
    alg_kw = {**_default_algo_kwargs(algo, timesteps, n_envs), **given}
    for key in ("seed", "env", "policy", "device", "tensorboard_log"):
        if key in alg_kw:
            raise ConfigError(f"algo_kwargs must not set {key!r}: train sets it")
    accepted = _accepted_kwargs(algo_class(algo))
    unknown = sorted(k for k in alg_kw if k not in accepted)
    if unknown:
        raise ConfigError(f"algo_kwargs has unknown argument(s) {unknown} for {ALGOS[algo]}; allowed: {accepted}")
    eval_every = max(timesteps // 5, 1) if eval_every is None else check_int("eval_every", eval_every, minimum=0)
    eval_episodes = check_int("eval_episodes", eval_episodes, minimum=0)
    checkpoint_every = max(timesteps // 4, 1) if checkpoint_every is None else check_int("checkpoint_every", checkpoint_every, minimum=1)
    if not isinstance(deterministic, bool):
        raise ConfigError(f"deterministic must be True or False, got {deterministic!r}")
    return {
        "algo": algo, "controller": controller, "preset": preset, "timesteps": timesteps, "seed": seed, "n_envs": n_envs,
        "env_kwargs": env_kw, "grid": grid_json, "policy_kwargs": pol_kw, "algo_kwargs": alg_kw, "eval_every": eval_every,
        "eval_episodes": eval_episodes, "checkpoint_every": checkpoint_every, "deterministic": deterministic,
        "name": name or f"{algo}_{controller}",
    }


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
    grid: TrainingGrid | Mapping[str, Any] | str | None = None,
    cost_limit: float | None = None,
    lambda_lr: float | None = None,
) -> TrainedPolicy:
    """Train ``algo`` on top of ``controller`` and save it to ``out``.

    Writes ``out/model.zip``, ``out/model.json`` (metadata, see :mod:`agents.policy`),
    ``out/monitor.csv`` (every training episode: reward ``r``, length ``l``, wall time ``t``
    since the segment's start, ``collision``, ``mean_speed``, the condition), ``out/evaluations.csv``
    (validation curve), ``out/tb`` (TensorBoard events, with ``rollout/collision_rate`` and
    ``rollout/mean_speed``, and SB3's ``progress.csv``) and ``out/checkpoints/step_<N>/``
    (resumable checkpoints, :mod:`agents.checkpoints`).

    Arguments: ``algo`` (``ppo``, ``sac``, ``recurrent_ppo``, ``ppo_lagrangian``); ``timesteps``
    (total env steps, all workers together); ``n_envs`` workers (default: all cores;
    SubprocVecEnv when > 1, DummyVecEnv for 1); ``grid``: ``None`` trains on the one condition of
    ``env_kwargs``, ``"paper"`` (or a :class:`~agents.grid.TrainingGrid` or its JSON dict) draws a
    condition of that grid every episode; crowds come from the training seed stream ``(seed,
    worker, episode)`` (:mod:`agents.seeds`); ``env_kwargs`` for ``CrowdWalk-v0`` (not
    ``controller``/``preset``, and not the condition with a grid; JSON values); ``policy_kwargs`` /
    ``algo_kwargs`` for SB3 (defaults sized to ``timesteps``: on-policy ``n_steps`` and
    ``batch_size``, SAC ``buffer_size`` and ``learning_starts``); ``cost_limit`` / ``lambda_lr``:
    the budget on the expected episode cost and the dual step size of ``ppo_lagrangian``
    (:mod:`agents.lagrangian`); ``eval_every`` timesteps between validations (default
    ``timesteps // 5``; 0: only at the end) on ``eval_episodes`` validation crowds (spread over the
    grid's conditions); ``checkpoint_every`` timesteps (default ``timesteps // 4``; a checkpoint is
    also written at the end); ``max_seconds``: stop early after this wall time (resumable);
    ``deterministic``: ``torch.set_num_threads(1)`` during training so that a run with ``n_envs=1``
    is reproducible bit for bit.
    """
    settings = _settings(
        algo, controller, preset, timesteps, seed, n_envs, env_kwargs, policy_kwargs, eval_every, eval_episodes,
        algo_kwargs, checkpoint_every, deterministic, name, grid, cost_limit, lambda_lr,
    )
    if max_seconds is not None:
        max_seconds = check_positive("max_seconds", max_seconds)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return _run(settings, out, None, max_seconds=max_seconds, progress=progress, verbose=verbose)


def _recorded_settings(meta: Mapping[str, Any]) -> dict[str, Any]:
    training = dict(meta.get("training") or {})
    recorded = {key: meta.get(key) for key in _SETTINGS if key in meta}
    recorded["eval_every"] = dict(meta.get("validation") or {}).get("every")
    recorded["eval_episodes"] = dict(meta.get("validation") or {}).get("episodes")
    recorded["checkpoint_every"] = training.get("checkpoint_every")
    recorded["deterministic"] = training.get("deterministic")
    return recorded


def resume(
    out: str | Path,
    timesteps: int | None = None,
    max_seconds: float | None = None,
    progress: bool = True,
    verbose: int = 0,
    **settings: Any,
) -> TrainedPolicy:
    """Continue the run in ``out`` from its latest checkpoint, up to ``timesteps`` (default: the
    recorded target; a larger value extends the run).

    Restored: the model (weights, optimiser, ``num_timesteps``, the Lagrange multiplier), SAC's
    replay buffer, torch's and NumPy's generators, and every worker's position in the training seed
    stream; ``monitor.csv`` and ``evaluations.csv`` are cut back to the rows written up to the
    checkpoint and continued. Episodes in flight at the checkpoint are not replayed (each worker
    starts its next crowd), so a resumed run is not bit-identical to an uninterrupted one.

    ``settings`` (any of ``algo``, ``controller``, ``preset``, ``seed``, ``n_envs``, ``env_kwargs``,
    ``grid``, ``policy_kwargs``, ``algo_kwargs``, ``eval_every``, ``eval_episodes``,
    ``checkpoint_every``, ``deterministic``, ``name``) may be given; each must equal the recorded
    value. Raises :class:`~agents.errors.ResumeError` if ``out`` is not a training run, has no
    checkpoint, is already complete at ``timesteps``, or a setting differs.
    """
    out = Path(out)
    if not (out / "model.json").is_file():
        raise ResumeError(f"{os.fspath(out)!r} is not a training run directory (no model.json written by agents.train)")
    try:
        meta = read_metadata(out / "model.json")
    except Exception as error:
        raise ResumeError(f"{os.fspath(out)!r} is not a training run directory: {error}") from None
    if "training" not in meta or "checkpoint_every" not in dict(meta["training"]):
        raise ResumeError(f"{os.fspath(out)!r} was written by an older ttd-gym without resumable checkpoints; train it again")
    unknown = sorted(set(settings) - set(_SETTINGS))
    if unknown:
        raise ConfigError(f"resume got unknown setting(s) {unknown}; allowed: {sorted(_SETTINGS)}")
    recorded = _recorded_settings(meta)
    if "grid" in settings and settings["grid"] is not None:
        settings["grid"] = TrainingGrid.from_json(settings["grid"]).to_json()
    for key, value in settings.items():
        if value is None:
            continue
        mine = recorded.get(key)
        if key == "algo_kwargs":
            value = {**{k: mine[k] for k in mine if k not in value}, **dict(value)} if isinstance(mine, dict) else value
        if key == "env_kwargs":
            value = dict(value)
        if json.dumps(value, sort_keys=True) != json.dumps(mine, sort_keys=True):
            raise ResumeError(f"cannot resume {os.fspath(out)!r} with {key}={value!r}: the run was trained with {key}={mine!r}")
    checkpoint = ckpt.latest_checkpoint(out)
    state = ckpt.read_state(checkpoint)
    done = int(state["num_timesteps"])
    target = int(meta["timesteps"]) if timesteps is None else check_int("timesteps", timesteps, minimum=1)
    if target <= done:
        raise ResumeError(
            f"run {os.fspath(out)!r} has already trained {done} of timesteps={target}; pass a larger timesteps to continue it"
        )
    if max_seconds is not None:
        max_seconds = check_positive("max_seconds", max_seconds)
    run_settings = {**recorded, "timesteps": target}
    return _run(run_settings, out, (checkpoint, state), max_seconds=max_seconds, progress=progress, verbose=verbose)


def _monitor_writer(path: Path, resume_rows: int | None) -> ResultsWriter:
    """``monitor.csv``'s writer; on resume, the file cut back to ``resume_rows`` episodes, appended to."""
    if resume_rows is not None and path.is_file():
        lines = path.read_text().splitlines(keepends=True)
        path.write_text("".join(lines[: 2 + resume_rows]))  # the JSON comment, the header, the rows
        return ResultsWriter(str(path), extra_keys=MONITOR_KEYWORDS, override_existing=False)
    return ResultsWriter(str(path), header={"t_start": time.time(), "env_id": ENV_ID}, extra_keys=MONITOR_KEYWORDS)


def _run(
    cfg: dict[str, Any], out: Path, resume_from: tuple[Path, dict[str, Any]] | None, *, max_seconds: float | None, progress: bool, verbose: int
) -> TrainedPolicy:
    algo, controller, preset, n_envs, seed = cfg["algo"], cfg["controller"], cfg["preset"], cfg["n_envs"], cfg["seed"]
    env_kw: dict[str, Any] = dict(cfg["env_kwargs"])
    training_grid, grid_json = _grid_of(cfg["grid"], env_kw if cfg["grid"] is None else {})
    base_kw = {k: v for k, v in env_kw.items() if k not in CONDITION_KEYS}
    conditions = condition_factories(controller, preset, cfg["grid"], env_kw)
    workers = [GridEnvFactory(controller, preset, training_grid.to_json(), seed, i, base_kw) for i in range(n_envs)]

    from baselines import warm_up

    warm_up(parallel=True)  # the workers load numba's cache (on a fresh installation the solver
    # compiles in a second process meanwhile, as in the evaluation harness)
    probe = conditions[0]()  # validates env_kwargs here, with the env's own messages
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

    state = resume_from[1] if resume_from is not None else {}
    done_before = int(state.get("num_timesteps", 0))
    seconds_before = float(state.get("seconds", 0.0))
    meta: dict[str, Any] = {
        "format": FORMAT,
        "name": cfg["name"],
        "algo": algo,
        "controller": controller,
        "preset": preset,
        "env_id": ENV_ID,
        "env_kwargs": env_kw,
        "grid": grid_json,
        "observation": layout.to_json(),
        "action_space": {"shape": list(action_space.shape), "low": action_space.low.tolist(), "high": action_space.high.tolist()},
        "policy_kwargs": cfg["policy_kwargs"],
        "algo_kwargs": cfg["algo_kwargs"],
        "seed": seed,
        "timesteps": cfg["timesteps"],
        "num_timesteps": done_before,
        "n_envs": n_envs,
        "training_crowds": {"spawn_key": [TRAINING_SPAWN_KEY, "worker", "episode"], "entropy": "seed (SB3 seeds worker i's stream with seed + i)"},
        "validation": {"spawn_key": [VALIDATION_SPAWN_KEY, "index"], "base_seed": 0, "episodes": cfg["eval_episodes"], "every": cfg["eval_every"]},
        "training": {"status": "running", "deterministic": cfg["deterministic"], "checkpoint_every": cfg["checkpoint_every"], "resumed_from": done_before or None},
        "versions": _versions(),
        # the machine and library stack (evaluation.environment): training is deterministic on
        # one stack, and a model trained on another may differ in its weights' last bits
        "environment": _environment(),
    }
    (out / "model.json").write_text(json.dumps(meta, indent=2))  # checkpoints are loadable meanwhile

    threads = torch.get_num_threads()
    if cfg["deterministic"]:
        torch.set_num_threads(1)
    vec_env: Any = None
    logger: Any = None
    monitor: Any = None
    cls = algo_class(algo)
    off_policy = algo not in ON_POLICY
    try:
        set_random_seed(seed)
        vec_cls = DummyVecEnv if n_envs == 1 else SubprocVecEnv
        vec_kwargs = {} if n_envs == 1 else {"start_method": "spawn"}
        # the workers use the cores: single-threaded BLAS in each (the same bits; no nested
        # threads when the machine is shared; the main process's own libraries, which run the
        # policy and validation, are unaffected)
        with single_threaded_children():
            vec_env = VecMonitor(vec_cls(list(workers), **vec_kwargs), info_keywords=MONITOR_KEYWORDS)
        monitor = vec_env.results_writer = _monitor_writer(out / "monitor.csv", state.get("monitor_rows") if resume_from else None)
        if resume_from is None:
            model = cls(POLICIES[algo], vec_env, seed=seed, device="cpu", policy_kwargs=cfg["policy_kwargs"] or None, verbose=verbose, **cfg["algo_kwargs"])
        else:
            checkpoint = resume_from[0]
            zip_path = checkpoint / "model.zip"
            model = cls.load(os.fspath(zip_path), env=vec_env, device="cpu", custom_objects=_safe_objects(zip_path, meta, cls))
            model.verbose = verbose
            if off_policy:
                replay = checkpoint / "replay.npz"
                if not replay.is_file():
                    raise ResumeError(f"checkpoint {os.fspath(checkpoint)!r} lacks replay.npz (the replay buffer of {algo})")
                ckpt.load_replay_buffer(model.replay_buffer, replay)
            streams = state.get("streams") or []
            if len(streams) != n_envs:
                raise ResumeError(f"checkpoint {os.fspath(checkpoint)!r} has {len(streams)} worker streams, the run {n_envs} workers")
            for i, stream in enumerate(streams):
                vec_env.env_method("set_stream_state", stream, indices=[i])
            vec_env.venv._reset_seeds()  # load's _setup_model seeded the envs: keep the restored streams
            ckpt.restore_rng(checkpoint, state)
        suffix = "" if resume_from is None else f"_from_{done_before}"
        tb = out / "tb"
        logger = Logger(str(tb), [make_output_format("tensorboard", str(tb)), make_output_format("csv", str(tb), suffix)])
        model.set_logger(logger)

        validation = ValidationCallback(
            conditions, cfg["eval_every"], cfg["eval_episodes"], out / "evaluations.csv",
            resume_rows=state.get("validation_rows") if resume_from else None, next_at=state.get("next_validation"),
        )
        stats = EpisodeStats(episodes=int(state.get("monitor_rows", 0)))
        segment_start = time.perf_counter()

        def write(m: Any) -> None:
            snapshot = {
                "streams": vec_env.env_method("stream_state"),
                "monitor_rows": stats.episodes,
                "validation_rows": len(validation.rows),
                "next_validation": validation.next_at,
                "next_checkpoint": checkpointer.next_at,
                "seconds": seconds_before + time.perf_counter() - segment_start,
                "numpy_rng": ckpt.numpy_rng_state(),
            }
            status = {**meta["training"], "status": "checkpoint"}
            ckpt.write_checkpoint(out / "checkpoints", m, {**meta, "training": status}, snapshot, replay=off_policy)

        checkpointer = RunCheckpoint(cfg["checkpoint_every"], write, next_at=state.get("next_checkpoint"))
        callbacks: list[BaseCallback] = [stats, checkpointer, validation]
        limit = WallTimeLimit(max_seconds) if max_seconds is not None else None
        if limit is not None:
            callbacks.append(limit)
        rich = importlib.util.find_spec("rich") is not None and importlib.util.find_spec("tqdm") is not None
        if progress and not rich:
            callbacks.append(TqdmProgress(cfg["timesteps"], initial=done_before))
        model.learn(
            total_timesteps=cfg["timesteps"] - done_before,
            callback=CallbackList(callbacks),
            progress_bar=progress and rich,
            reset_num_timesteps=resume_from is None,
        )
        seconds = time.perf_counter() - segment_start
        if int(model.num_timesteps) > done_before:
            write(model)  # the final checkpoint: a stopped run resumes, a complete one extends
        model.save(out / "model.zip")
    finally:
        if logger is not None:
            logger.close()  # its progress.csv and TensorBoard files
        if vec_env is not None:
            vec_env.close()
        if monitor is not None:
            monitor.close()
        torch.set_num_threads(threads)

    trained = int(model.num_timesteps) - done_before
    meta["num_timesteps"] = int(model.num_timesteps)
    meta["training"] = {
        "status": "stopped at max_seconds" if limit is not None and limit.stopped else "complete",
        "deterministic": cfg["deterministic"],
        "checkpoint_every": cfg["checkpoint_every"],
        "resumed_from": done_before or None,
        "seconds": seconds_before + seconds,
        "steps_per_second": trained / seconds if seconds > 0 else math.nan,
        "max_seconds": max_seconds,
        "final_validation": validation.rows[-1] if validation.rows else None,
    }
    if algo == "ppo_lagrangian":
        meta["training"]["lagrange_multiplier"] = float(model.lagrange_multiplier)
    (out / "model.json").write_text(json.dumps(meta, indent=2))
    return TrainedPolicy(model, meta, out / "model.zip", out, validation.rows)
