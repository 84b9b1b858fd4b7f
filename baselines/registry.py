"""The strategy registry: every MPC strategy by name, the one source of the names.

A :class:`Strategy` is a hierarchy of the MPC's blocks (:mod:`baselines.mpc.hierarchy`), a
description and the model options it needs (keyword arguments of
:class:`~baselines.mpc.controller.MPCController`). The registry is what :func:`baselines.make`,
:func:`baselines.names`, the environment's ``controller=`` names (through the ``ttd_gym.controllers``
entry-point group declared in ``pyproject.toml``, see :mod:`ttd_gym.control`) and
:func:`hierarchies` read. A new strategy is one block method of
:class:`~baselines.mpc.model.MPCModel` (if it needs new rows) and one :func:`register_strategy`
call; see docs/mpc.md.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from baselines.mpc.controller import MPCController
from baselines.mpc.hierarchy import (
    Hierarchy,
    passive_friendly_safety,
    passive_safety,
    time_to_danger,
    time_to_danger_curb,
    time_to_danger_gentle,
)
from ttd_gym.errors import ConfigError
from ttd_gym.validation import unknown_key_error

__all__ = [
    "Strategy",
    "controller_factories",
    "hierarchies",
    "make_controller",
    "register_strategy",
    "strategy",
    "strategy_names",
]


def _controller_options() -> tuple[str, ...]:
    import inspect

    parameters = inspect.signature(MPCController.__init__).parameters
    return tuple(n for n, p in parameters.items() if p.kind is inspect.Parameter.KEYWORD_ONLY)


@dataclass(frozen=True)
class Strategy:
    """One MPC strategy: its hierarchy, what it is, and the model options it runs with."""

    name: str  # registry name: the policy, the env controller and the episodes.csv policy name
    hierarchy: Callable[[int], Hierarchy]  # horizon N -> the hierarchy of levels
    description: str  # one line, for reports and --help
    options: Mapping[str, Any] = field(default_factory=dict)  # MPCController keyword arguments

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ConfigError(f"a strategy name must be an identifier, got {self.name!r}")
        if not callable(self.hierarchy):
            raise ConfigError(f"strategy {self.name!r}: hierarchy must be a callable horizon -> Hierarchy, "
                              f"got {self.hierarchy!r}")
        if not isinstance(self.description, str) or not self.description:
            raise ConfigError(f"strategy {self.name!r}: description must be a non-empty string")
        if not isinstance(self.options, Mapping):
            raise ConfigError(f"strategy {self.name!r}: options must be a dict, got {self.options!r}")
        known = _controller_options()
        for key in self.options:
            if key not in known:
                raise unknown_key_error(f"strategy {self.name!r} option", str(key), known)
        built = self.hierarchy(1)
        if not isinstance(built, Hierarchy) or built.name != self.name:
            raise ConfigError(f"strategy {self.name!r}: its hierarchy must be a Hierarchy named {self.name!r}, "
                              f"got {built!r}")
        object.__setattr__(self, "options", MappingProxyType(dict(self.options)))

    def controller(self, **kwargs: Any) -> MPCController:
        """A fresh controller of this strategy; ``kwargs`` override its model options."""
        return MPCController(self.hierarchy, **{**self.options, **kwargs})


_STRATEGIES: dict[str, Strategy] = {}


def register_strategy(entry: Strategy, *, replace: bool = False) -> Strategy:
    """Add ``entry`` to the registry (a name already there raises unless ``replace``)."""
    if not isinstance(entry, Strategy):
        raise ConfigError(f"register_strategy needs a Strategy, got {entry!r}")
    if entry.name in _STRATEGIES and not replace:
        raise ConfigError(f"a strategy named {entry.name!r} is already registered (replace=True to override)")
    _STRATEGIES[entry.name] = entry
    return entry


def strategy_names() -> list[str]:
    """Names of the registered strategies, in registration order."""
    return list(_STRATEGIES)


def strategy(name: str) -> Strategy:
    """The registered strategy ``name``; an unknown name raises with a suggestion."""
    if not isinstance(name, str) or name not in _STRATEGIES:
        close = difflib.get_close_matches(str(name), strategy_names(), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown strategy {name!r}{hint} (known: {', '.join(strategy_names())})")
    return _STRATEGIES[name]


def make_controller(name: str, **kwargs: Any) -> MPCController:
    """A controller of the registered strategy ``name`` (``kwargs`` override its options)."""
    return strategy(name).controller(**kwargs)


def hierarchies() -> dict[str, Callable[[int], Hierarchy]]:
    """``{name: hierarchy}`` of every registered strategy."""
    return {name: s.hierarchy for name, s in _STRATEGIES.items()}


def _factory(name: str) -> Callable[..., MPCController]:
    def factory(**kwargs: Any) -> MPCController:
        return make_controller(name, **kwargs)

    factory.__name__ = factory.__qualname__ = name
    factory.__doc__ = strategy(name).description
    return factory


def controller_factories() -> dict[str, Callable[..., MPCController]]:
    """``{name: factory(**kwargs) -> controller}`` of every registered strategy: the object of the
    ``ttd_gym.controllers`` entry point ``baselines`` (how the environment finds them)."""
    return {name: _factory(name) for name in _STRATEGIES}


register_strategy(Strategy(
    "mpc_ps", passive_safety, "MPC_PS: passive safety (Hierarchy 1 of the paper)"))
register_strategy(Strategy(
    "mpc_ttd", time_to_danger, "MPC_TTD: time-to-danger maximisation (Hierarchy 2 of the paper)"))
register_strategy(Strategy(
    "mpc_pfs", passive_friendly_safety,
    "MPC_PFS: passive friendly safety (MPC_PS, at rest where each person could have stopped)"))
register_strategy(Strategy(
    "mpc_ttd_curb", time_to_danger_curb,
    "MPC_TTD_CURB: MPC_TTD with the CoM's speed curbed at the instants where a collision row is unmet",
    {"curb_mode": "speed", "curb_speed": 0.1}))
register_strategy(Strategy(
    "mpc_ttd_gentle", time_to_danger_gentle,
    "MPC_TTD_GENTLE: MPC_TTD whose CoM moves at most 0.4 m/s relative to each person it is planned to "
    "collide with (above every collision level)",
    {"curb_mode": "relative", "curb_speed": 0.4}))
