"""Hierarchies: which blocks of the MPC go into which priority level (paper §VI).

A hierarchy is an ordered tuple of levels, each a tuple of block names of
:meth:`baselines.mpc.model.MPCModel.blocks` (the block methods registered with
:func:`baselines.mpc.model.block`): ``"walking"``, ``"stop"``, ``"rest"``, ``"settle"``,
``"friendly"``, ``"objectives"``, and the per-instant blocks ``"collision@k"`` / ``"curb@k"``
(``k = 1..N``; ``"collision"`` is shorthand for all of them). New hierarchies are a few lines, e.g.
``Hierarchy("mine", (("walking", "stop", "collision@1"), ("objectives",)))``. The strategies that
use them are registered in :mod:`baselines.registry`.
"""

from __future__ import annotations

from dataclasses import dataclass

from baselines.mpc.model import block_names, per_instant_blocks
from ttd_gym.errors import ConfigError

__all__ = ["Hierarchy", "passive_safety", "passive_safety_literal", "passive_friendly_safety",
           "time_to_danger", "time_to_danger_curb", "time_to_danger_gentle"]


@dataclass(frozen=True)
class Hierarchy:
    """A named, ordered tuple of priority levels (index 0 = highest)."""

    name: str
    levels: tuple[tuple[str, ...], ...]

    def expand(self, horizon: int) -> tuple[tuple[str, ...], ...]:
        """The levels with ``"collision"`` expanded to ``collision@1 .. collision@N``; validated."""
        out = []
        seen: set[str] = set()
        per_instant = per_instant_blocks()
        known = block_names()
        for i, level in enumerate(self.levels):
            names: list[str] = []
            for block in level:
                base, at, index = block.partition("@")
                if base in per_instant and not at:
                    names.extend(f"{base}@{k}" for k in range(1, horizon + 1))
                elif base in per_instant:
                    try:
                        k = int(index)
                    except ValueError:
                        k = -1
                    if not 1 <= k <= horizon:
                        raise ConfigError(
                            f"hierarchy {self.name!r} level {i}: block {block!r} must be {base}@k "
                            f"with 1 <= k <= {horizon}"
                        )
                    names.append(block)
                elif block in known:
                    names.append(block)
                else:
                    listed = [n for n in known if n not in per_instant] + [
                        f"{n}, {n}@k" for n in known if n in per_instant]
                    raise ConfigError(
                        f"hierarchy {self.name!r} level {i}: unknown block {block!r} "
                        f"(known: {', '.join(listed)})"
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
    """Hierarchy 1 (MPC_PS): level 1 = (W) + (C) at every instant + (S); level 2 = objectives.

    "Every instant" includes the settling tail after ``t_N`` (block ``"settle"``): (S),
    ``xi_dot_N = 0``, leaves a LIPM's CoM still moving towards its capture point at ``t_N`` (up to
    ~0.2 m/s in ``fine``, where ``exp(-w T N)`` is not small), so a plan collision-free only up to
    ``t_N`` lets a robot that follows it to its end be touched while moving. With the tail the
    plan stays collision-free until the CoM's speed is certainly below ``rest_speed`` (0.05 m/s):
    passive safety's "at rest if a collision is inevitable" (paper eq. 18, "stops before entering
    the danger zone and stays put thereafter"). No effect without people (free walking
    unchanged). :func:`passive_safety_literal` is the hierarchy without the tail.
    """
    return Hierarchy("mpc_ps", (("walking", "collision", "settle", "stop"), ("objectives",)))


def passive_safety_literal(horizon: int) -> Hierarchy:
    """Hierarchy 1 with (C) at the horizon's instants only (no settling tail)."""
    return Hierarchy("mpc_ps_literal", (("walking", "collision", "stop"), ("objectives",)))


def passive_friendly_safety(horizon: int) -> Hierarchy:
    """MPC_PFS (SPEC 8): MPC_PS with the rest instants' collision rows grown for friendliness.

    Level 1 = (W) + (C) at ``t_1 .. t_{N-1}`` + ``"friendly"`` (C at ``t_N`` and at the settling
    tail with each zone grown by ``d_b(s) = s tau_h + s^2 / (2 b_h)``, ``s`` the zone's largest
    speed) + (S); level 2 = objectives. The robot is at rest before any collision, and so far from
    every zone that each person, had they reacted after ``tau_h`` and braked at ``b_h``, could have
    stopped before reaching it. The grown rows at ``t_N`` imply MPC_PS's (C) there.
    """
    collisions = tuple(f"collision@{k}" for k in range(1, horizon))
    return Hierarchy("mpc_pfs", (("walking",) + collisions + ("friendly", "stop"), ("objectives",)))


def time_to_danger(horizon: int) -> Hierarchy:
    """Hierarchy 2 (MPC_TTD): (W) + (S); then (C) at t_{i+1}, ..., t_{i+N}; then objectives."""
    collisions = tuple((f"collision@{k}",) for k in range(1, horizon + 1))
    return Hierarchy("mpc_ttd", (("walking", "stop"),) + collisions + (("objectives",),))


def time_to_danger_curb(horizon: int) -> Hierarchy:
    """MPC_TTD_CURB: MPC_TTD with, right below each instant's collision level, the curb of that
    instant (block ``"curb@k"``, present only where the followed plan violates a collision row
    there: the CoM's velocity bounded by ``curb_speed``, see ``MPCModel.block_curb``).

    (W) + (S); (C) at t_{i+1}; curb at t_{i+1}; ...; (C) at t_{i+N}; curb at t_{i+N}; objectives.
    Where the followed plan meets every collision row the curb has no row and the hierarchy is
    MPC_TTD's; where it does not, a slower approach at instant k takes priority over the collision
    levels of the later instants (the paper's §VIII direction: fewer fast collisions).
    """
    levels: tuple[tuple[str, ...], ...] = (("walking", "stop"),)
    for k in range(1, horizon + 1):
        levels += ((f"collision@{k}",), (f"curb@{k}",))
    return Hierarchy("mpc_ttd_curb", levels + (("objectives",),))


def time_to_danger_gentle(horizon: int) -> Hierarchy:
    """MPC_TTD_GENTLE: MPC_TTD with the curb of every instant in one level right below the walking
    constraints, above every collision level (block ``"curb"``: the registered strategy bounds
    the CoM's velocity relative to each person whose collision row the followed plan violates,
    at those instants, see ``MPCModel.block_curb``).

    (W) + (S); curb at t_{i+1} .. t_{i+N}; (C) at t_{i+1}; ...; (C) at t_{i+N}; objectives. A
    gentle contact is preferred to a fast avoidance: a dodge (or an approach) faster than the curb
    allows relative to a nearby person is never traded for time to danger. Far from everyone the
    curb has no row and the hierarchy is MPC_TTD's.
    """
    collisions = tuple((f"collision@{k}",) for k in range(1, horizon + 1))
    return Hierarchy("mpc_ttd_gentle", (("walking", "stop"), ("curb",)) + collisions + (("objectives",),))
