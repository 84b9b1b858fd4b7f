"""Training across the evaluation grid: a random crowd condition and a fresh crowd every episode.

:class:`TrainingGrid` is the set of crowd conditions (crowd sizes x position errors x velocity
errors; :meth:`TrainingGrid.paper` is the paper's 4 x 3 x 3 grid of
:mod:`evaluation.scenarios`). :class:`GridCrowdWalkEnv` (registered as
``ttd_gym/CrowdWalkGrid-v0``) is a Gymnasium env that, at every reset, draws episode ``e``'s
condition and crowd seed from the training seed stream of :mod:`agents.seeds` (disjoint from every
evaluation and validation seed) and runs one ``CrowdWalk-v0`` of that condition, made once per
condition and reused. No torch is imported here.

Its observation space is the union of the conditions' spaces (the bounds of the largest
perception errors); each condition's observations lie inside their own, narrower, bounds, so the
values are those ``CrowdWalk-v0`` gives the same crowd in the evaluation harness.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium
import numpy as np

from agents.seeds import training_draw
from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_int, check_value_list

__all__ = ["CONDITION_KEYS", "GRID_ENV_ID", "GridCrowdWalkEnv", "TrainingGrid"]

#: The id under which :class:`GridCrowdWalkEnv` is registered (by ``import ttd_gym``).
GRID_ENV_ID = "ttd_gym/CrowdWalkGrid-v0"
#: ``CrowdWalk-v0`` arguments that the grid sets per episode (not allowed in its ``env_kwargs``).
CONDITION_KEYS = ("crowd_size", "position_error", "velocity_error")


def _values(name: str, values: Any, *, integer: bool) -> tuple:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
        raise ConfigError(f"{name} must be a sequence of numbers, got {values!r}")
    return check_value_list(name, tuple(values), integer=integer)


@dataclass(frozen=True)
class TrainingGrid:
    """The crowd conditions a run trains on; every episode draws one uniformly at random."""

    crowd_sizes: tuple[int, ...] = (16,)  # [-] Z
    position_errors: tuple[float, ...] = (0.0,)  # [m] |z~|
    velocity_errors: tuple[float, ...] = (0.0,)  # [m/s] |z~dot|

    def __post_init__(self) -> None:
        object.__setattr__(self, "crowd_sizes", _values("crowd_sizes", self.crowd_sizes, integer=True))
        object.__setattr__(self, "position_errors", _values("position_errors", self.position_errors, integer=False))
        object.__setattr__(self, "velocity_errors", _values("velocity_errors", self.velocity_errors, integer=False))

    @classmethod
    def paper(cls) -> TrainingGrid:
        """The paper's grid: Z in 8/16/24/32, e_p in 0/0.15/0.30 m, e_v in 0/0.05/0.10 m/s."""
        from evaluation.scenarios import PAPER_CROWD_SIZES, PAPER_POSITION_ERRORS, PAPER_VELOCITY_ERRORS

        return cls(PAPER_CROWD_SIZES, PAPER_POSITION_ERRORS, PAPER_VELOCITY_ERRORS)

    @classmethod
    def single(cls, crowd_size: int = 16, position_error: float = 0.0, velocity_error: float = 0.0) -> TrainingGrid:
        """A grid of one condition."""
        return cls((crowd_size,), (position_error,), (velocity_error,))

    @classmethod
    def from_json(cls, value: Any) -> TrainingGrid:
        """The grid of a JSON dict ``{"crowd_sizes": [...], "position_errors": [...], "velocity_errors": [...]}``
        (missing keys: the single default condition's value), or the string ``"paper"``."""
        if value == "paper":
            return cls.paper()
        if isinstance(value, TrainingGrid):
            return value
        if not isinstance(value, Mapping):
            raise ConfigError(f"grid must be 'paper', a TrainingGrid or a dict of the three value lists, got {value!r}")
        unknown = sorted(set(value) - {"crowd_sizes", "position_errors", "velocity_errors"})
        if unknown:
            raise ConfigError(f"grid has unknown key(s) {unknown}; allowed: crowd_sizes, position_errors, velocity_errors")
        default = cls()
        return cls(
            tuple(value.get("crowd_sizes", default.crowd_sizes)),
            tuple(value.get("position_errors", default.position_errors)),
            tuple(value.get("velocity_errors", default.velocity_errors)),
        )

    def to_json(self) -> dict[str, list[float]]:
        """The JSON form stored in ``model.json`` under ``"grid"``."""
        return {
            "crowd_sizes": list(self.crowd_sizes),
            "position_errors": list(self.position_errors),
            "velocity_errors": list(self.velocity_errors),
        }

    @property
    def conditions(self) -> tuple[tuple[int, float, float], ...]:
        """Every ``(crowd_size, position_error, velocity_error)``, in the order of
        :func:`evaluation.scenarios.grid` (size, then position error, then velocity error)."""
        return tuple((z, p, v) for z in self.crowd_sizes for p in self.position_errors for v in self.velocity_errors)

    def condition_kwargs(self, index: int) -> dict[str, Any]:
        """``CrowdWalk-v0`` keyword arguments of condition ``index``."""
        z, p, v = self.conditions[index]
        return {"crowd_size": z, "position_error": p, "velocity_error": v}


class GridCrowdWalkEnv(gymnasium.Env):
    """``CrowdWalk-v0`` on a random condition of a :class:`TrainingGrid` and a fresh training crowd
    every episode.

    Arguments: ``grid`` (a :class:`TrainingGrid`, its JSON dict or ``"paper"``; default the paper's
    grid), ``seed`` (the run's seed, entropy of the training stream), ``worker`` (this env's index
    among the run's parallel envs: each worker has its own stream), ``controller``, ``preset`` and
    any other ``CrowdWalk-v0`` keyword argument except the condition's (``crowd_size``,
    ``position_error``, ``velocity_error``).

    ``reset()`` starts episode :attr:`episode` of the stream (then increments it); ``reset(seed=s)``
    restarts the stream with entropy ``s`` at episode 0 (what a seeded VecEnv does, e.g.
    rl-zoo3's). :meth:`stream_state` / :meth:`set_stream_state` save and restore the position, which
    is how :func:`agents.train` resumes a killed run. ``info`` also holds ``condition`` (its index),
    ``crowd_size``, ``position_error``, ``velocity_error``, ``crowd_seed``, ``training_episode`` and
    ``mean_speed`` (forward CoM displacement / time so far [m/s]).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(
        self,
        grid: TrainingGrid | Mapping[str, Any] | str = "paper",
        seed: int = 0,
        worker: int = 0,
        controller: str = "mpc_ttd",
        preset: str = "fine",
        render_mode: str | None = None,
        **env_kwargs: Any,
    ) -> None:
        super().__init__()
        self.grid = TrainingGrid.from_json(grid)
        self.stream_seed = check_int("seed", seed, minimum=0)
        self.worker = check_int("worker", worker, minimum=0)
        for key in CONDITION_KEYS:
            if key in env_kwargs:
                raise ConfigError(f"GridCrowdWalkEnv sets {key!r} per episode from its grid; give the values in grid instead")
        self._kwargs = {"controller": controller, "preset": preset, "render_mode": render_mode, **env_kwargs}
        self.render_mode = render_mode
        self._envs: dict[int, gymnasium.Env] = {}
        # The union of the spaces: bounds grow with the perception errors, not with the crowd size.
        widest = self._make(self.grid.crowd_sizes[0], max(self.grid.position_errors), max(self.grid.velocity_errors))
        try:
            self.observation_space = widest.observation_space
            self.action_space = widest.action_space
            self.metadata = dict(widest.metadata)
        finally:
            widest.close()
        self.episode = 0
        self._env: gymnasium.Env | None = None
        self._condition = -1
        self._crowd_seed = -1

    def _make(self, crowd_size: int, position_error: float, velocity_error: float) -> gymnasium.Env:
        import ttd_gym  # noqa: F401  (registers CrowdWalk-v0)

        return gymnasium.make(
            "ttd_gym/CrowdWalk-v0", crowd_size=crowd_size, position_error=position_error, velocity_error=velocity_error, **self._kwargs
        ).unwrapped

    def _env_of(self, condition: int) -> gymnasium.Env:
        if condition not in self._envs:
            self._envs[condition] = self._make(*self.grid.conditions[condition])
        return self._envs[condition]

    @property
    def current(self) -> gymnasium.Env | None:
        """The ``CrowdWalkEnv`` of the current episode (None before the first reset)."""
        return self._env

    def stream_state(self) -> dict[str, int]:
        """The training stream's position: ``{"seed", "worker", "episode"}`` (JSON)."""
        return {"seed": self.stream_seed, "worker": self.worker, "episode": self.episode}

    def set_stream_state(self, state: Mapping[str, Any]) -> None:
        """Continue the stream at ``state`` (from :meth:`stream_state`); the next reset plays its
        ``episode``. The worker index must match."""
        if not isinstance(state, Mapping) or set(state) != {"seed", "worker", "episode"}:
            raise ConfigError(f"stream state must be a dict with seed, worker and episode, got {state!r}")
        if int(state["worker"]) != self.worker:
            raise ConfigError(f"stream state of worker {state['worker']!r} handed to worker {self.worker}")
        self.stream_seed = check_int("stream state seed", state["seed"], minimum=0)
        self.episode = check_int("stream state episode", state["episode"], minimum=0)

    def _augment(self, info: dict[str, Any]) -> dict[str, Any]:
        z, p, v = self.grid.conditions[self._condition]
        time = float(info.get("time", 0.0))
        info.update(
            condition=self._condition,
            crowd_size=z,
            position_error=p,
            velocity_error=v,
            crowd_seed=self._crowd_seed,
            training_episode=self.episode - 1,
            mean_speed=float(info["com"][0]) / time if time > 0 else 0.0,
        )
        return info

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start the next episode of the training stream (``seed``: restart the stream)."""
        super().reset(seed=seed)
        if seed is not None:
            self.stream_seed = check_int("seed", seed, minimum=0)
            self.episode = 0
        crowd_seed, word = training_draw(self.stream_seed, self.worker, self.episode)
        self._condition = word % len(self.grid.conditions)
        self._crowd_seed = crowd_seed
        self.episode += 1
        self._env = self._env_of(self._condition)
        obs, info = self._env.reset(seed=crowd_seed, options=options)
        return obs, self._augment(info)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One step of the current episode's ``CrowdWalk-v0``."""
        if self._env is None:
            raise ConfigError("GridCrowdWalkEnv.step called before reset")
        obs, reward, terminated, truncated, info = self._env.step(action)
        return obs, reward, terminated, truncated, self._augment(info)

    def render(self) -> Any:
        """The current episode's frame."""
        return None if self._env is None else self._env.render()

    def close(self) -> None:
        """Close every condition's env."""
        for env in self._envs.values():
            env.close()
        self._envs.clear()
        self._env = None
        super().close()

    @property
    def n_conditions(self) -> int:
        """Number of conditions of the grid."""
        return len(self.grid.conditions)

    def __repr__(self) -> str:
        return f"GridCrowdWalkEnv({self.n_conditions} conditions, seed={self.stream_seed}, worker={self.worker}, episode={self.episode})"
