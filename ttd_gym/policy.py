"""What a policy acting on ``CrowdWalk-v0`` must provide: :class:`Policy`.

The method is stable-baselines3's ``PolicyPredictor``
(``predict(observation, state=None, episode_start=None, deterministic=False) -> (action, state)``),
so an SB3 model, the built-in MPC baselines (:func:`baselines.make`) and learned agents
(:func:`agents.load`) are all policies. Optional attributes the evaluation harness reads when
present: ``name`` (str), ``controller`` (the env controller to run on), ``preset`` (the one it was
made for) and ``reset(seed=None)``.

:func:`check_policy` checks an object against the protocol and raises
:class:`~ttd_gym.errors.ConfigError` naming what is missing, instead of failing deep inside an
episode.
"""

from __future__ import annotations

import inspect
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ttd_gym.errors import ConfigError

__all__ = ["Policy", "PREDICT_PARAMETERS", "check_policy"]

#: The parameters of ``predict`` after the observation, passed by keyword.
PREDICT_PARAMETERS: tuple[str, ...] = ("state", "episode_start", "deterministic")


@runtime_checkable
class Policy(Protocol):
    """A policy: stable-baselines3's ``predict`` signature."""

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """The action for ``observation`` and the next recurrent ``state`` (None if stateless)."""


def check_policy(policy: Any) -> Policy:
    """``policy`` if it meets :class:`Policy`; else ConfigError naming what it lacks.

    Checks that ``predict`` exists and is callable, that it takes the observation positionally
    and ``state``, ``episode_start`` and ``deterministic`` by keyword, that ``reset`` (if any) is
    callable and that ``name``, ``controller`` and ``preset`` (if any) are strings (``preset``
    may be None).
    """
    what = f"policy {policy!r}"
    predict = getattr(policy, "predict", None)
    if predict is None:
        raise ConfigError(
            f"{what} does not meet the Policy protocol: it has no predict(observation, state=None, "
            "episode_start=None, deterministic=False) -> (action, state) method (stable-baselines3's "
            "PolicyPredictor); pass a baseline name, a saved model path or an object with that method"
        )
    if not callable(predict):
        raise ConfigError(f"{what} does not meet the Policy protocol: its predict is a "
                          f"{type(predict).__name__}, not a method")
    try:
        signature = inspect.signature(predict)
    except (TypeError, ValueError):  # a builtin without a signature: trusted as is
        signature = None
    if signature is not None:
        params = signature.parameters
        var_keyword = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
        positional = [p for p in params.values()
                      if p.kind in (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)]
        var_positional = any(p.kind is inspect.Parameter.VAR_POSITIONAL for p in params.values())
        if not positional and not var_positional:
            raise ConfigError(f"{what} does not meet the Policy protocol: predict{signature} takes no "
                              "observation argument")
        missing = [name for name in PREDICT_PARAMETERS
                   if not var_keyword and (name not in params
                                           or params[name].kind is inspect.Parameter.POSITIONAL_ONLY)]
        if missing:
            raise ConfigError(
                f"{what} does not meet the Policy protocol: predict{signature} lacks the keyword "
                f"parameter(s) {', '.join(repr(m) for m in missing)}; the signature is "
                "predict(observation, state=None, episode_start=None, deterministic=False)"
            )
    reset = getattr(policy, "reset", None)
    if reset is not None and not callable(reset):
        raise ConfigError(f"{what}: its reset attribute must be a method reset(seed=None), got {reset!r}")
    for attribute in ("name", "controller"):
        value = getattr(policy, attribute, None)
        if value is not None and not isinstance(value, str):
            raise ConfigError(f"{what}: its {attribute} attribute must be a string, got {value!r}")
    preset = getattr(policy, "preset", None)
    if preset is not None and not isinstance(preset, str):
        raise ConfigError(f"{what}: its preset attribute must be a preset name or None, got {preset!r}")
    return policy  # type: ignore[no-any-return]
