"""One evaluation episode: a policy on a scenario, reduced to one row of ``episodes.csv``.

Policy specifications (``policy_spec``) accepted everywhere in :mod:`evaluation`:

* a name in ``baselines.names()`` (the strategy registry: ``"mpc_ps"``, ``"mpc_ttd"``, ...), or
  ``"<name>@<speed>"`` for that strategy at another reference speed: ``baselines.make(name)``;
* a path to a saved model, a ``.zip`` file or a directory: ``agents.load(path)`` (safe: nothing
  is unpickled); :class:`TrustedModel` ``(path)`` loads it with ``trust=True`` (full unpickling,
  ``ttd-gym evaluate --trust-model``);
* a policy object meeting :class:`ttd_gym.policy.Policy`: ``predict(observation, state=None,
  episode_start=None, deterministic=False) -> (action, state)`` (SB3's ``PolicyPredictor``),
  optionally ``name``, ``controller``, ``preset`` and ``reset(seed=None)``; checked by
  :func:`ttd_gym.policy.check_policy` (a clear error naming what is missing). It must be
  picklable to run in worker processes.

A policy runs on the env controller named by its ``controller`` attribute; an object without one
runs on ``controller`` (the argument), ``"mpc_ttd"`` by default.
"""

from __future__ import annotations

import difflib
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from evaluation.scenarios import Scenario
from ttd_gym.errors import ConfigError
from ttd_gym.policy import check_policy

__all__ = [
    "DEFAULT_CONTROLLER",
    "TrustedModel",
    "trusted_model_specs",
    "ENV_ID",
    "merged_env_kwargs",
    "policy_name",
    "policy_env_kwargs",
    "resolve_policy",
    "run_episode",
]

ENV_ID = "ttd_gym/CrowdWalk-v0"
DEFAULT_CONTROLLER = "mpc_ttd"

# Resolved policies per worker process, keyed by their string specification (a baseline name or a
# model path), so that a worker loads a model once and not once per episode.
_CACHE: dict[str, Any] = {}


@dataclass(frozen=True)
class TrustedModel:
    """A saved model to load with ``agents.load(path, trust=True)``: SB3 unpickles its archive.

    Only for files whose origin you trust: unpickling runs any code the file holds.
    """

    path: str


def trusted_model_specs(specs: Sequence[Any]) -> list[Any]:
    """``specs`` with every saved-model path wrapped in :class:`TrustedModel` (baselines kept)."""
    return [
        TrustedModel(os.fspath(s)) if isinstance(s, (str, os.PathLike)) and not _is_baseline(os.fspath(s)) else s
        for s in specs
    ]


def _baseline_names() -> list[str]:
    import baselines

    return list(baselines.names())


def _is_baseline(spec: str) -> bool:
    from baselines.policies import is_baseline

    return is_baseline(spec)


def policy_env_kwargs(policy: Any) -> dict[str, Any]:
    """The environment arguments a policy brings (``policy.env_kwargs``, e.g. a baseline at its own
    reference speed); {} if none."""
    own = getattr(policy, "env_kwargs", None)
    if own is None:
        return {}
    if not isinstance(own, Mapping):
        raise ConfigError(f"policy {policy_name(policy)!r}: its env_kwargs must be a dict, got {own!r}")
    return dict(own)


def merged_env_kwargs(policy: Any, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """``env_kwargs`` with the policy's own environment arguments; a clash raises ConfigError."""
    merged = dict(env_kwargs or {})
    for key, value in policy_env_kwargs(policy).items():
        if key in merged:
            raise ConfigError(
                f"policy {policy_name(policy)!r} sets the env argument {key!r} itself; do not pass it in env_kwargs"
            )
        merged[key] = value
    return merged


def resolve_policy(spec: Any) -> Any:
    """The policy object a specification stands for (see the module docstring)."""
    if isinstance(spec, TrustedModel):
        key = f"trusted:{spec.path}"
        if key not in _CACHE:
            if not Path(spec.path).exists():
                raise ConfigError(f"policy {spec.path!r}: no saved model at that path")
            import agents

            _CACHE[key] = agents.load(spec.path, trust=True)
        return _CACHE[key]
    if isinstance(spec, os.PathLike):
        spec = os.fspath(spec)
    if isinstance(spec, str):
        if spec in _CACHE:
            return _CACHE[spec]
        names = _baseline_names()
        if _is_baseline(spec):
            import baselines

            policy = baselines.make(spec)
        elif spec.endswith(".zip") or Path(spec).is_dir():
            if not Path(spec).exists():
                raise ConfigError(f"policy {spec!r}: no saved model at that path")
            import agents

            policy = agents.load(spec)
        else:
            close = difflib.get_close_matches(spec, names, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(
                f"unknown policy {spec!r}: expected one of {names}, a saved model (.zip or "
                f"directory) or a policy object{hint}"
            )
        _CACHE[spec] = policy
        return policy
    return check_policy(spec)


def policy_name(policy: Any) -> str:
    """The name a resolved policy is recorded under (its ``name``, else its class name)."""
    name = getattr(policy, "name", None)
    if not isinstance(name, str) or not name:
        name = type(policy).__name__
    return name


def _controller_of(policy: Any, controller: str | None) -> str:
    own = getattr(policy, "controller", None)
    if isinstance(own, str) and own:
        return own
    return controller if controller is not None else DEFAULT_CONTROLLER


def _check_preset(policy: Any, preset: str) -> None:
    own = getattr(policy, "preset", None)
    if own is not None and own != preset:
        raise ConfigError(
            f"policy {policy_name(policy)!r} was made for preset {own!r}, asked to run on "
            f"{preset!r}: evaluate it with preset={own!r}"
        )


def _horizon_time(preset: str) -> float:
    import ttd_gym

    return float(ttd_gym.preset(preset).horizon_time)


def run_episode(
    policy_spec: Any,
    scenario: Scenario,
    preset: str = "fine",
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    controller: str | None = None,
    name: str | None = None,
    frame_sink: Callable[[np.ndarray], Any] | None = None,
    trajectory_path: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Run ``policy_spec`` on ``scenario`` until the first collision or the time limit.

    With ``env_kwargs={"continue_after_collision": True}`` (``evaluate(after_contact="continue")``)
    the episode runs to the time limit through every contact; the first contact still gives the
    ``collided``/``collision_time``/... columns, and ``contact_count``, ``contact_time`` and
    ``worst_closing_speed`` sum up every contact (from the environment's ``contacts_begun``,
    ``contact_time`` and ``max_closing_speed``). In the default stop mode ``contact_count`` is 0
    or 1, ``worst_closing_speed`` the first contact's closing speed and ``contact_time`` nan (not
    measured: the episode ends at the contact).

    Returns one row with the columns of :data:`evaluation.results.COLUMNS`. ``env_kwargs`` are
    extra keyword arguments of the environment (e.g. ``max_time``); ``name`` overrides the
    policy's recorded name; ``frame_sink``, if given, receives the ``rgb_array`` frame after the
    reset and after every step; ``trajectory_path``, if given, is where the episode's trajectory is
    saved (:mod:`evaluation.trajectories`). The TTD statistics cap every step's TTD (``inf`` included) at the MPC
    horizon ``N T`` of the preset, the longest TTD a plan can certify. ``duration`` ends at the
    first contact (``collision_time``) or at the last step; ``distance_walked`` is the CoM path
    sampled every step (up to the end of the step in which the contact happened). The people's
    burden columns are the world's :class:`~ttd_gym.world.PeopleBurden` at the end of the episode
    (the end of the colliding step after a collision); all zero for the blind crowd.
    """
    import gymnasium

    import ttd_gym  # noqa: F401  (registers the environment)

    if not isinstance(scenario, Scenario):
        raise ConfigError(f"scenario must be an evaluation.scenarios.Scenario, got {scenario!r}")
    policy = resolve_policy(policy_spec)
    _check_preset(policy, preset)
    kwargs = merged_env_kwargs(policy, env_kwargs)
    for reserved in ("controller", "preset", "crowd_size", "position_error", "velocity_error"):
        if reserved in kwargs:
            raise ConfigError(
                f"env_kwargs must not set {reserved!r}: the harness sets it from the policy, the "
                "preset argument and the scenario"
            )
    after_contact = "continue" if kwargs.get("continue_after_collision", False) is True else "stop"
    start = time.perf_counter()
    env = gymnasium.make(
        ENV_ID,
        controller=_controller_of(policy, controller),
        preset=preset,
        crowd_size=scenario.crowd_size,
        position_error=scenario.position_error,
        velocity_error=scenario.velocity_error,
        **kwargs,
        **({"render_mode": "rgb_array"} if frame_sink is not None else {}),
    )
    try:
        horizon = float(getattr(env.unwrapped, "horizon_time", _horizon_time(preset)))
        reset = getattr(policy, "reset", None)
        if callable(reset):
            reset(seed=scenario.seed)
        obs, info = env.reset(seed=scenario.seed)
        recorder = None
        if trajectory_path is not None:
            from evaluation.trajectories import TrajectoryRecorder

            recorder = TrajectoryRecorder({
                "policy": name if name is not None else policy_name(policy), "scenario": scenario.id,
                "preset": preset, "horizon_time": horizon,
            })
            recorder.record(env.unwrapped, info, None)
        if frame_sink is not None:
            frame_sink(env.render())
        t0 = float(info.get("time", 0.0))
        previous = np.asarray(info["com"], dtype=float) if "com" in info else None
        x0 = float(previous[0]) if previous is not None else math.nan
        distance = 0.0
        clearance = math.inf
        ttds: list[float] = []
        fallbacks = 0
        failures = 0
        retries = 0
        steps = 0
        first: dict[str, Any] | None = None  # the info of the step with the first contact
        contacts = 0
        contact_time = 0.0
        worst_closing = math.nan
        state = None
        episode_start = np.ones((1,), dtype=bool)
        while True:
            action, state = policy.predict(
                obs, state=state, episode_start=episode_start, deterministic=True
            )
            episode_start = np.zeros((1,), dtype=bool)
            obs, _reward, terminated, truncated, info = env.step(action)
            steps += 1
            if recorder is not None:
                recorder.record(env.unwrapped, info, action)
            if frame_sink is not None:
                frame_sink(env.render())
            com = np.asarray(info["com"], dtype=float)
            if previous is not None:
                distance += float(np.linalg.norm(com - previous))
            previous = com
            clearance = min(clearance, float(info["clearance"]))
            ttd = float(info["ttd"])
            ttds.append(min(ttd, horizon) if not math.isnan(ttd) else math.nan)
            fallbacks += bool(info["fallback"])
            # ("stopped": the solver ended after a first level the controller cannot accept, a
            # fallback step, not a failure)
            failures += info["solver_status"] not in ("optimal", "stopped")
            retries += bool(info.get("solver_retried", False))
            if first is None and info.get("collision", False):
                first = info
            if after_contact == "continue":
                contacts += int(info["contacts_begun"])
                contact_time += float(info["contact_time"])
                if info["contacts_begun"]:
                    worst_closing = float(np.fmax(worst_closing, float(info["max_closing_speed"])))
            if terminated or truncated:
                break
    finally:
        env.close()
        crowd_model = str(getattr(env.unwrapped, "crowd_model", "blind"))
        burden = env.unwrapped.people_burden() if hasattr(env.unwrapped, "people_burden") else None
    if recorder is not None:
        recorder.save(trajectory_path)  # type: ignore[arg-type]
    if after_contact == "stop":
        collided = bool(info.get("collision", False))
        # The episode stops at the first contact; without one, at the end of the last step.
        duration = (float(info["collision_time"]) if collided else float(info["time"])) - t0
        contacts = int(collided)
        worst_closing = float(info["normal_speed"]) if collided else math.nan
        contact_time = math.nan
    else:  # the whole episode; the first contact's columns from its step
        duration = float(info["time"]) - t0
        collided = first is not None
        info = first if first is not None else info
    nan = math.nan
    ttd_array = np.asarray(ttds, dtype=float)
    return {
        "policy": name if name is not None else policy_name(policy),
        "preset": preset,
        "scenario": scenario.id,
        "crowd_size": scenario.crowd_size,
        "position_error": scenario.position_error,
        "velocity_error": scenario.velocity_error,
        "crowd_index": scenario.crowd_index,
        "seed": scenario.seed,
        "collided": collided,
        "collision_time": float(info["collision_time"]) if collided else nan,
        "relative_velocity": float(info["relative_velocity"]) if collided else nan,
        "robot_speed": float(info["robot_speed"]) if collided else nan,
        "normal_speed": float(info["normal_speed"]) if collided else nan,
        "min_distance": clearance,
        "distance_walked": distance,
        "mean_speed": distance / duration if duration > 0 else nan,
        "progress_speed": (float(previous[0]) - x0) / duration if duration > 0 and previous is not None else nan,
        "mean_ttd": float(np.nanmean(ttd_array)) if np.isfinite(ttd_array).any() else nan,
        "min_ttd": float(np.nanmin(ttd_array)) if np.isfinite(ttd_array).any() else nan,
        "fallbacks": int(fallbacks),
        "solver_failures": int(failures),
        "solver_retries": float(retries),
        "episode_length": int(steps),
        "duration": duration,
        "wall_time": time.perf_counter() - start,
        "crowd_model": crowd_model,
        "people_mean_deviation": burden.mean_max_deviation if burden is not None else 0.0,
        "people_max_deviation": burden.max_deviation if burden is not None else 0.0,
        "people_mean_delay": burden.mean_delay if burden is not None else 0.0,
        "people_affected": burden.affected if burden is not None else 0,
        "after_contact": after_contact,
        "contact_count": float(contacts),
        "contact_time": float(contact_time),
        "worst_closing_speed": float(worst_closing),
    }
