"""Hierarchies: which blocks of the MPC go into which priority level (paper §VI).

A hierarchy is an ordered tuple of levels, each a tuple of block names of
:meth:`baselines.mpc.model.MPCModel.blocks`: ``"walking"``, ``"stop"``, ``"collision@k"``
(``k = 1..N``), ``"collision"`` (shorthand for all of them) and ``"objectives"``. New hierarchies are
a few lines, e.g. ``Hierarchy("mine", (("walking", "stop", "collision@1"), ("objectives",)))``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from ttd_gym.errors import ConfigError

__all__ = ["Hierarchy", "passive_safety", "passive_safety_rest", "time_to_danger", "HIERARCHIES"]

_BASE_BLOCKS = ("walking", "stop", "rest", "objectives", "collision")


@dataclass(frozen=True)
class Hierarchy:
    """A named, ordered tuple of priority levels (index 0 = highest)."""

    name: str
    levels: tuple[tuple[str, ...], ...]

    def expand(self, horizon: int) -> tuple[tuple[str, ...], ...]:
        """The levels with ``"collision"`` expanded to ``collision@1 .. collision@N``; validated."""
        out = []
        seen: set[str] = set()
        for i, level in enumerate(self.levels):
            names: list[str] = []
            for block in level:
                if block == "collision":
                    names.extend(f"collision@{k}" for k in range(1, horizon + 1))
                elif block.startswith("collision@"):
                    try:
                        k = int(block.split("@", 1)[1])
                    except ValueError:
                        k = -1
                    if not 1 <= k <= horizon:
                        raise ConfigError(
                            f"hierarchy {self.name!r} level {i}: block {block!r} must be collision@k "
                            f"with 1 <= k <= {horizon}"
                        )
                    names.append(block)
                elif block in _BASE_BLOCKS:
                    names.append(block)
                else:
                    raise ConfigError(
                        f"hierarchy {self.name!r} level {i}: unknown block {block!r} "
                        f"(known: walking, stop, rest, objectives, collision, collision@k)"
                    )
            for name in names:
                if name in seen:
                    raise ConfigError(f"hierarchy {self.name!r}: block {name!r} appears twice")
                seen.add(name)
            out.append(tuple(names))
        if "walking" not in out[0]:
            raise ConfigError(f"hierarchy {self.name!r}: the walking constraints must be in level 0")
        return tuple(out)

    def level_names(self, horizon: int) -> tuple[str, ...]:
        """A readable name per level (e.g. ``"walking+collision+stop"``, ``"collision@3"``)."""
        names = []
        for level, expanded in zip(self.levels, self.expand(horizon), strict=True):
            names.append("+".join(level) if len(expanded) > 1 or level != expanded else expanded[0])
        return tuple(names)


def passive_safety(horizon: int) -> Hierarchy:
    """Hierarchy 1 (MPC_PS): level 1 = (W) + (C) at every instant + (S); level 2 = objectives."""
    return Hierarchy("mpc_ps", (("walking", "collision", "stop"), ("objectives",)))


def passive_safety_rest(horizon: int) -> Hierarchy:
    """Hierarchy 1 with ``c_dot_N = 0`` ("rest") as a level of its own before the objectives.

    (S) alone, ``xi_dot_N = 0``, leaves a LIPM's CoM moving towards its capture point at ``t_N``:
    a robot that follows its last passively safe plan to its end can be touched then while its CoM
    still moves (0.21 m/s in the ``fine`` head-on test case). This variant picks, among the passively
    safe plans, one at rest at its end when one exists (0.065 m/s in that case), at a cost in
    tracking: 0.465 m/s instead of 0.51 m/s in free walking (``fine``), since every plan must then
    come to a full stop within 1.6 s.
    """
    return Hierarchy("mpc_ps_rest", (("walking", "collision", "stop"), ("rest",), ("objectives",)))


def time_to_danger(horizon: int) -> Hierarchy:
    """Hierarchy 2 (MPC_TTD): (W) + (S); then (C) at t_{i+1}, ..., t_{i+N}; then objectives."""
    collisions = tuple((f"collision@{k}",) for k in range(1, horizon + 1))
    return Hierarchy("mpc_ttd", (("walking", "stop"),) + collisions + (("objectives",),))


HIERARCHIES: dict[str, Callable[[int], Hierarchy]] = {
    "mpc_ps": passive_safety,
    "mpc_ttd": time_to_danger,
    "mpc_ps_rest": passive_safety_rest,
}
