"""The built-in policies: the registered MPC strategies (:mod:`baselines.registry`), by name.

A policy meets :class:`ttd_gym.policy.Policy` (stable-baselines3's ``PolicyPredictor`` protocol,
``predict(observation, state, episode_start, deterministic) -> (action, state)``) so the evaluation
harness treats built-in and learned policies alike. The MPC is the robot's walking controller and
runs inside the environment; a policy only chooses the reference-velocity adjustment, which is
zero for the baselines. ``policy.controller`` names the controller the environment must run.
"""

from __future__ import annotations

import difflib
import math
from typing import Any

import numpy as np

from baselines.registry import strategy, strategy_names
from ttd_gym.errors import ConfigError

__all__ = ["MAX_REFERENCE_SPEED", "MPCPolicy", "is_baseline", "make", "names"]


class MPCPolicy:
    """A baseline: the plain MPC strategy ``controller``, with a zero reference adjustment.

    With ``reference_speed`` the environment runs it at the reference velocity
    ``(reference_speed, 0)`` instead of its default 0.5 m/s (``env_kwargs``, applied by the
    evaluation harness); the policy is then named ``"<strategy>@<speed>"``, e.g. ``"mpc_ps@0.3"``
    (the speed-matched front, docs/evaluation.md).
    """

    action_shape = (2,)

    def __init__(self, name: str, reference_speed: float | None = None) -> None:
        self.description = strategy(name).description
        self.controller = name
        self.preset: str | None = None
        self.reference_speed = None if reference_speed is None else _check_speed(name, reference_speed)
        self.name = name if self.reference_speed is None else f"{name}@{self.reference_speed:g}"
        if self.reference_speed is not None:
            self.description += f", at the reference speed {self.reference_speed:g} m/s"

    @property
    def env_kwargs(self) -> dict[str, Any]:
        """Environment arguments this policy needs (the reference velocity, if it has its own)."""
        if self.reference_speed is None:
            return {}
        return {"reference_velocity": (self.reference_speed, 0.0)}

    def __repr__(self) -> str:
        return f"MPCPolicy({self.name!r})"

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset (the baselines are deterministic)."""

    def predict(
        self,
        observation: np.ndarray | dict[str, Any],
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The zero action (one row per observation when given a batch)."""
        obs = np.asarray(observation)
        if obs.ndim >= 2:
            return np.zeros((obs.shape[0], 2), dtype=np.float32), state
        return np.zeros(2, dtype=np.float32), state


def names() -> list[str]:
    """Names of the built-in policies: the registered strategies."""
    return strategy_names()


def _check_speed(name: str, speed: Any) -> float:
    try:
        value = float(speed)
    except (TypeError, ValueError):
        raise ConfigError(f"policy {name!r}: the reference speed must be a number [m/s], got {speed!r}") from None
    if not math.isfinite(value) or not 0.0 < value <= MAX_REFERENCE_SPEED:
        raise ConfigError(f"policy {name!r}: the reference speed must be in (0, {MAX_REFERENCE_SPEED:g}] m/s, "
                          f"got {speed!r}")
    return value


#: Largest reference speed of a ``"<strategy>@<speed>"`` policy [m/s].
MAX_REFERENCE_SPEED = 1.0


def is_baseline(spec: Any) -> bool:
    """Whether ``spec`` is a built-in policy's name: a strategy, or ``"<strategy>@<speed>"``."""
    return isinstance(spec, str) and spec.partition("@")[0] in names()


def make(name: str) -> MPCPolicy:
    """The built-in policy ``name`` (see :func:`names`), or ``"<name>@<speed>"`` for the strategy at
    the reference speed ``speed`` [m/s] (e.g. ``"mpc_ps@0.3"``); an unknown name raises ConfigError."""
    base, at, speed = name.partition("@") if isinstance(name, str) else (name, "", "")
    if not isinstance(base, str) or base not in names():
        close = difflib.get_close_matches(str(base), names(), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown policy {name!r}{hint} (known: {', '.join(names())}, or <name>@<speed>)")
    return MPCPolicy(base, speed if at else None)
