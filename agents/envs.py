"""Picklable factories of the training and validation environments (no torch imported here)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium

__all__ = ["ENV_ID", "EnvFactory", "GridEnvFactory"]

#: The id used in worker processes: ``gymnasium.make`` imports ``ttd_gym`` itself.
ENV_ID = "ttd_gym:CrowdWalk-v0"


@dataclass(frozen=True)
class EnvFactory:
    """``EnvFactory(controller, preset, env_kwargs)()`` makes one ``CrowdWalk-v0``."""

    controller: str
    preset: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __call__(self) -> gymnasium.Env:
        """A new environment."""
        return gymnasium.make(ENV_ID, controller=self.controller, preset=self.preset, **dict(self.env_kwargs))


@dataclass(frozen=True)
class GridEnvFactory:
    """Makes the training env of worker ``worker``: a :class:`agents.grid.GridCrowdWalkEnv` over
    ``grid`` (its JSON dict) with the training seed stream ``(seed, worker)``."""

    controller: str
    preset: str
    grid: Mapping[str, Any]
    seed: int
    worker: int
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    def __call__(self) -> gymnasium.Env:
        """A new environment."""
        from agents.grid import GridCrowdWalkEnv

        return GridCrowdWalkEnv(
            grid=dict(self.grid), seed=self.seed, worker=self.worker, controller=self.controller, preset=self.preset, **dict(self.env_kwargs)
        )
