"""The observation layout of ``CrowdWalk-v0``: field names, shape and a layout id.

A learned policy is only meaningful on observations laid out exactly as during training. The
layout is the ordered list of field names (the 16 fixed fields of
:data:`ttd_gym.envs.observation.OBSERVATION_TABLE`, then ``zone{k}.{field}`` for each of the
``observed_zones`` slots and each of :data:`~ttd_gym.envs.observation.ZONE_TABLE`). Its id is
``"crowd_walk-v0/k{K}/{digest}"`` where ``digest`` is the first 12 hex digits of the SHA-256 of the
newline-joined field names: it changes whenever a field is added, removed, renamed or reordered.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_int

__all__ = ["ObservationLayout", "observation_layout", "layout_of_env"]

_DEFAULT_OBSERVED_ZONES = 8  # CrowdWalkEnv's default ``observed_zones``


@dataclass(frozen=True)
class ObservationLayout:
    """Ordered observation fields of one ``CrowdWalk-v0`` configuration."""

    fields: tuple[str, ...]  # names, in observation order
    observed_zones: int  # [-] K, number of zone slots

    @property
    def shape(self) -> tuple[int, ...]:
        """The observation shape, ``(len(fields),)``."""
        return (len(self.fields),)

    @property
    def layout_id(self) -> str:
        """``"crowd_walk-v0/k{K}/{sha256(fields)[:12]}"``."""
        digest = hashlib.sha256("\n".join(self.fields).encode()).hexdigest()[:12]
        return f"crowd_walk-v0/k{self.observed_zones}/{digest}"

    def describe(self) -> str:
        """A one-line description naming the id and the shape."""
        return f"{self.layout_id} (shape {self.shape}, observed_zones={self.observed_zones})"

    def to_json(self) -> dict[str, Any]:
        """The JSON form stored in ``model.json`` under ``"observation"``."""
        return {
            "shape": list(self.shape),
            "layout_id": self.layout_id,
            "observed_zones": self.observed_zones,
            "fields": list(self.fields),
        }


def observation_layout(observed_zones: int = _DEFAULT_OBSERVED_ZONES) -> ObservationLayout:
    """The layout the current ``CrowdWalk-v0`` code produces with ``observed_zones`` slots."""
    from ttd_gym.envs.observation import OBSERVATION_TABLE, ZONE_TABLE

    k = check_int("observed_zones", observed_zones, minimum=0)
    zones = tuple(f"zone{i}.{field.name}" for i in range(k) for field in ZONE_TABLE)
    return ObservationLayout(tuple(field.name for field in OBSERVATION_TABLE) + zones, k)


def layout_of_env(env_kwargs: Mapping[str, Any] | None = None) -> ObservationLayout:
    """The layout of ``CrowdWalk-v0`` made with ``env_kwargs`` (only ``observed_zones`` matters)."""
    kwargs = dict(env_kwargs or {})
    if not isinstance(kwargs.get("observed_zones", _DEFAULT_OBSERVED_ZONES), int):
        raise ConfigError(f"observed_zones must be an int, got {kwargs['observed_zones']!r}")
    return observation_layout(kwargs.get("observed_zones", _DEFAULT_OBSERVED_ZONES))
