"""Evaluation scenarios: the paper's grid of crowd conditions and the crowd seeds (SPEC §7).

A :class:`Scenario` is one crowd condition (crowd size, perception errors) and one crowd of that
condition, identified by its index and its seed. The seed alone determines the crowd and the
perception-error stream drawn by the environment, so every policy evaluated on a scenario meets
exactly the same crowd: comparisons between policies are paired.

Seeds are derived with :class:`numpy.random.SeedSequence` from ``base_seed`` and a spawn key made
of the condition's *values* (crowd size, position error in micrometres, velocity error in
micrometres per second) and the crowd index. Consequences:

* a seed does not depend on the grid it belongs to: the crowd ``(Z=16, 0.15 m, 0.05 m/s, #7)``
  is the same in the paper grid and in any custom grid that contains that condition;
* a grid with ``K`` crowds per condition is a prefix, cell by cell, of the grid with more: a small
  sample is the first ``K`` crowds of the full 3600-episode protocol.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_int, check_nonnegative, check_value_list

__all__ = [
    "PAPER_CROWD_SIZES",
    "PAPER_POSITION_ERRORS",
    "PAPER_VELOCITY_ERRORS",
    "Scenario",
    "scenario_seed",
    "make_scenario",
    "grid",
    "paper_grid",
]

PAPER_CROWD_SIZES: tuple[int, ...] = (8, 16, 24, 32)  # [-] Z
PAPER_POSITION_ERRORS: tuple[float, ...] = (0.0, 0.15, 0.30)  # [m] |z~|
PAPER_VELOCITY_ERRORS: tuple[float, ...] = (0.0, 0.05, 0.10)  # [m/s] |z~dot|

_MICRO = 1_000_000  # errors enter the spawn key in micro-units (integers)


@dataclass(frozen=True)
class Scenario:
    """One crowd of one condition of the evaluation grid.

    ``id`` is a readable, unique and sortable name (zero-padded fields), e.g.
    ``"z16-p0.150-v0.050-k0007-s1a2b3c4d5e6f7a8b"``; it is the scenario's part of a result key.
    """

    crowd_size: int  # [-] number of people Z
    position_error: float  # [m] |z~|
    velocity_error: float  # [m/s] |z~dot|
    crowd_index: int  # [-] index of this crowd within its condition (0-based)
    seed: int  # [-] seed handed to env.reset; 0 <= seed < 2**63

    def __post_init__(self) -> None:
        check_int("Scenario.crowd_size", self.crowd_size, minimum=0)
        check_nonnegative("Scenario.position_error", self.position_error)
        check_nonnegative("Scenario.velocity_error", self.velocity_error)
        check_int("Scenario.crowd_index", self.crowd_index, minimum=0)
        check_int("Scenario.seed", self.seed, minimum=0, maximum=2**63 - 1)
        # Normalise numpy scalars so that equal scenarios compare and hash equal.
        object.__setattr__(self, "crowd_size", int(self.crowd_size))
        object.__setattr__(self, "position_error", float(self.position_error))
        object.__setattr__(self, "velocity_error", float(self.velocity_error))
        object.__setattr__(self, "crowd_index", int(self.crowd_index))
        object.__setattr__(self, "seed", int(self.seed))

    @property
    def id(self) -> str:
        """Unique, sortable identifier of the scenario."""
        return (
            f"z{self.crowd_size:02d}-p{self.position_error:.3f}-v{self.velocity_error:.3f}"
            f"-k{self.crowd_index:04d}-s{self.seed:016x}"
        )

    @property
    def condition(self) -> tuple[int, float, float]:
        """``(crowd_size, position_error, velocity_error)``."""
        return (self.crowd_size, self.position_error, self.velocity_error)


def _micro(name: str, value: float) -> int:
    value = check_nonnegative(name, value)
    return int(round(value * _MICRO))


def scenario_seed(
    crowd_size: int, position_error: float, velocity_error: float, crowd_index: int, base_seed: int = 0
) -> int:
    """The 63-bit seed of crowd ``crowd_index`` of a condition, derived from ``base_seed``.

    ``SeedSequence(entropy=base_seed, spawn_key=(Z, round(e_p * 1e6), round(e_v * 1e6), index))``
    generates one 64-bit word, of which the top 63 bits are kept (a non-negative int64).
    """
    key = (
        check_int("crowd_size", crowd_size, minimum=0),
        _micro("position_error", position_error),
        _micro("velocity_error", velocity_error),
        check_int("crowd_index", crowd_index, minimum=0),
    )
    entropy = check_int("base_seed", base_seed, minimum=0)
    word = np.random.SeedSequence(entropy=entropy, spawn_key=key).generate_state(1, dtype=np.uint64)[0]
    return int(word) >> 1


def make_scenario(
    crowd_size: int, position_error: float, velocity_error: float, crowd_index: int, base_seed: int = 0
) -> Scenario:
    """The scenario of crowd ``crowd_index`` of a condition, with its derived seed."""
    seed = scenario_seed(crowd_size, position_error, velocity_error, crowd_index, base_seed)
    return Scenario(crowd_size, position_error, velocity_error, crowd_index, seed)


def _values(name: str, values: Iterable[float], *, integer: bool) -> tuple:
    try:
        values = tuple(values)
    except TypeError:
        raise ConfigError(f"{name} must be a sequence of numbers, got {values!r}") from None
    return check_value_list(name, values, integer=integer)


def grid(
    crowd_sizes: Sequence[int],
    position_errors: Sequence[float],
    velocity_errors: Sequence[float],
    crowds_per_condition: int,
    base_seed: int = 0,
) -> list[Scenario]:
    """Every combination of the given conditions, ``crowds_per_condition`` crowds each.

    Ordered by crowd size, then position error, then velocity error (as given), then crowd index.
    """
    sizes = _values("crowd_sizes", crowd_sizes, integer=True)
    p_errors = _values("position_errors", position_errors, integer=False)
    v_errors = _values("velocity_errors", velocity_errors, integer=False)
    count = check_int("crowds_per_condition", crowds_per_condition, minimum=1)
    check_int("base_seed", base_seed, minimum=0)
    return [
        make_scenario(z, e_p, e_v, k, base_seed)
        for z in sizes
        for e_p in p_errors
        for e_v in v_errors
        for k in range(count)
    ]


def paper_grid(
    crowds_per_condition: int = 100,
    base_seed: int = 0,
    crowd_sizes: Sequence[int] = PAPER_CROWD_SIZES,
    position_errors: Sequence[float] = PAPER_POSITION_ERRORS,
    velocity_errors: Sequence[float] = PAPER_VELOCITY_ERRORS,
) -> list[Scenario]:
    """The paper's protocol (§VII-A): 4 x 3 x 3 conditions x 100 crowds = 3600 scenarios.

    A smaller ``crowds_per_condition`` keeps the first crowds of every condition.
    """
    return grid(crowd_sizes, position_errors, velocity_errors, crowds_per_condition, base_seed)
