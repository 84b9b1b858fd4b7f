"""The paper's four findings (SPEC §7), each turned into a measurable criterion with a verdict.

Verdicts: ``"reproduced"``, ``"not reproduced"``, or ``"not applicable"`` (a policy is missing,
or there are too few collisions to judge). Criteria, with ``PS = mpc_ps`` and ``TTD = mpc_ttd``:

1. *No collision in the first 5 s, for either strategy*: no collided episode of either policy has
   ``collision_time < 5 s``. Not applicable if no episode lasted 5 s.
2. *MPC_TTD's collision-time curve is MPC_PS's shifted later*: (i) the median collision time of
   TTD's collided episodes is later than PS's, and its first and third quartiles are not earlier;
   and (ii) TTD's cumulative curve (Fig. 4) is nowhere above PS's. Needs >= 5 collisions each.
3. *About 8 % fewer collisions (relative), statistically significant*: the relative reduction
   ``100 (C_PS - C_TTD) / C_PS`` is > 0 and the exact McNemar test on the paired flags gives
   p < 0.05. Whether 8 % lies inside the bootstrap interval is reported, not required. Needs
   collisions of PS.
4. *PS's relative collision velocity almost never above the people's speed (0.5 m/s); TTD's
   reaching much higher, yet more than half of TTD's collisions slower than PS's*: (i) >= 95 % of
   PS's collisions below 0.55 m/s; (ii) TTD's fastest collision faster than PS's fastest and more
   than 5 % of TTD's collisions at >= 0.55 m/s; (iii) more than half of TTD's collisions slower
   than the median of PS's. Needs >= 5 collisions each.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from evaluation.metrics import FAST_COLLISION_SPEED, mcnemar, relative_reduction

__all__ = [
    "Finding",
    "REPRODUCED",
    "NOT_REPRODUCED",
    "NOT_APPLICABLE",
    "MIN_COLLISIONS",
    "finding_1",
    "finding_2",
    "finding_3",
    "finding_4",
    "paper_findings",
]

REPRODUCED = "reproduced"
NOT_REPRODUCED = "not reproduced"
NOT_APPLICABLE = "not applicable"

MIN_COLLISIONS = 5  # [-] collisions per policy below which findings 2 and 4 are not judged
EARLY_TIME = 5.0  # [s] finding 1
PEOPLE_SPEED_MARGIN = FAST_COLLISION_SPEED  # [m/s] the people's 0.5 m/s plus a 10 % margin (finding 4)
SIGNIFICANCE = 0.05  # finding 3
PAPER_REDUCTION = 8.0  # [%] finding 3


@dataclass(frozen=True)
class Finding:
    """One finding's verdict, with the numbers it rests on and a sentence saying why."""

    number: int
    claim: str
    verdict: str
    explanation: str
    numbers: dict[str, Any] = field(default_factory=dict)


def _collided(df: pd.DataFrame, policy: str, column: str) -> np.ndarray:
    sub = df[(df["policy"] == policy) & df["collided"]]
    return np.sort(sub[column].to_numpy(dtype=float))


def _collided_pair(
    df: pd.DataFrame, ps: str, ttd: str, column: str, number: int, claim: str
) -> tuple[np.ndarray, np.ndarray, dict[str, Any], Finding | None]:
    """``column`` over each policy's collisions, their counts, and the not-applicable Finding
    when either policy has fewer than ``MIN_COLLISIONS`` collisions (else None)."""
    a, b = _collided(df, ps, column), _collided(df, ttd, column)
    numbers: dict[str, Any] = {f"{ps}_collisions": int(len(a)), f"{ttd}_collisions": int(len(b))}
    too_few = None
    if min(len(a), len(b)) < MIN_COLLISIONS:
        too_few = Finding(number, claim, NOT_APPLICABLE, f"fewer than {MIN_COLLISIONS} collisions for a policy", numbers)
    return a, b, numbers, too_few


def _missing(df: pd.DataFrame, number: int, claim: str, policies: tuple[str, ...]) -> Finding | None:
    absent = [p for p in policies if p not in set(df["policy"])]
    if absent:
        return Finding(number, claim, NOT_APPLICABLE, f"no results for {', '.join(absent)}")
    return None


def finding_1(df: pd.DataFrame, ps: str = "mpc_ps", ttd: str = "mpc_ttd") -> Finding:
    """No collision in the first 5 s, for either strategy."""
    claim = "No collision in the first 5 s, for either strategy."
    missing = _missing(df, 1, claim, (ps, ttd))
    if missing:
        return missing
    numbers: dict[str, Any] = {}
    early_total = 0
    for p in (ps, ttd):
        times = _collided(df, p, "collision_time")
        early = int(np.sum(times < EARLY_TIME))
        early_total += early
        numbers[f"{p}_collisions"] = int(len(times))
        numbers[f"{p}_before_5s"] = early
        numbers[f"{p}_first_collision_s"] = float(times[0]) if len(times) else None
    longest = float(df.loc[df["policy"].isin([ps, ttd]), "duration"].max())
    numbers["longest_episode_s"] = longest
    if longest < EARLY_TIME:
        return Finding(1, claim, NOT_APPLICABLE, f"no episode lasted {EARLY_TIME:g} s", numbers)
    if early_total == 0:
        firsts = [numbers[f"{p}_first_collision_s"] for p in (ps, ttd)]
        text = ", ".join(
            f"{p}: first at {t:.2f} s" if t is not None else f"{p}: none" for p, t in zip((ps, ttd), firsts, strict=True)
        )
        return Finding(1, claim, REPRODUCED, f"no collision before {EARLY_TIME:g} s ({text})", numbers)
    return Finding(
        1,
        claim,
        NOT_REPRODUCED,
        f"{numbers[f'{ps}_before_5s']} ({ps}) and {numbers[f'{ttd}_before_5s']} ({ttd}) collisions "
        f"before {EARLY_TIME:g} s",
        numbers,
    )


def finding_2(df: pd.DataFrame, ps: str = "mpc_ps", ttd: str = "mpc_ttd") -> Finding:
    """MPC_TTD's collision-time curve is MPC_PS's shifted later."""
    claim = "MPC_TTD's collision-time curve is MPC_PS's shifted later in time."
    missing = _missing(df, 2, claim, (ps, ttd))
    if missing:
        return missing
    t_ps, t_ttd, numbers, too_few = _collided_pair(df, ps, ttd, "collision_time", 2, claim)
    if too_few:
        return too_few
    q_ps = np.quantile(t_ps, [0.25, 0.5, 0.75])
    q_ttd = np.quantile(t_ttd, [0.25, 0.5, 0.75])
    numbers[f"{ps}_quartiles_s"] = [round(float(v), 4) for v in q_ps]
    numbers[f"{ttd}_quartiles_s"] = [round(float(v), 4) for v in q_ttd]
    n_ps = int((df["policy"] == ps).sum())
    n_ttd = int((df["policy"] == ttd).sum())
    events = np.union1d(t_ps, t_ttd)
    curve_ps = 100.0 * np.searchsorted(t_ps, events, side="right") / n_ps
    curve_ttd = 100.0 * np.searchsorted(t_ttd, events, side="right") / n_ttd
    excess = curve_ttd - curve_ps
    worst = int(np.argmax(excess))
    numbers["max_excess_pp"] = round(float(excess[worst]), 4)
    numbers["max_excess_at_s"] = round(float(events[worst]), 4)
    later = bool(q_ttd[1] > q_ps[1] and q_ttd[0] >= q_ps[0] and q_ttd[2] >= q_ps[2])
    below = bool(excess[worst] <= 0.0)
    text = (
        f"collision-time quartiles {ttd} {q_ttd[0]:.2f}/{q_ttd[1]:.2f}/{q_ttd[2]:.2f} s vs {ps} "
        f"{q_ps[0]:.2f}/{q_ps[1]:.2f}/{q_ps[2]:.2f} s ({'later' if later else 'not all later'}); "
    )
    if below:
        text += f"the {ttd} curve is nowhere above the {ps} curve"
    else:
        text += (
            f"the {ttd} curve rises above the {ps} curve by up to {excess[worst]:.2f} percentage "
            f"points (at {events[worst]:.2f} s)"
        )
    return Finding(2, claim, REPRODUCED if later and below else NOT_REPRODUCED, text, numbers)


def finding_3(
    df: pd.DataFrame, ps: str = "mpc_ps", ttd: str = "mpc_ttd", n_boot: int = 10_000, seed: int = 0
) -> Finding:
    """About 8 % fewer collisions (relative) with MPC_TTD, statistically significant."""
    claim = "MPC_TTD has about 8 % fewer collisions (relative) than MPC_PS, statistically significant."
    missing = _missing(df, 3, claim, (ps, ttd))
    if missing:
        return missing
    test = mcnemar(df, ps, ttd)
    red = relative_reduction(df, ps, ttd, n_boot=n_boot, seed=seed)
    numbers = {
        "pairs": test.pairs,
        f"{ps}_collisions": red.collisions_a,
        f"{ttd}_collisions": red.collisions_b,
        f"only_{ps}": test.only_a,
        f"only_{ttd}": test.only_b,
        "mcnemar_p": test.p_value,
        "reduction_pct": red.reduction,
        "reduction_ci_pct": [red.ci_low, red.ci_high],
    }
    if red.collisions_a == 0:
        return Finding(3, claim, NOT_APPLICABLE, f"{ps} has no collision: no relative reduction", numbers)
    inside = red.ci_low <= PAPER_REDUCTION <= red.ci_high
    numbers["paper_8pct_in_ci"] = bool(inside)
    text = (
        f"{red.collisions_b} vs {red.collisions_a} collisions over {test.pairs} paired scenarios: "
        f"{red.reduction:+.1f} % relative reduction (95 % bootstrap CI {red.ci_low:+.1f} to "
        f"{red.ci_high:+.1f} %; the paper's 8 % is {'inside' if inside else 'outside'} it); "
        f"exact McNemar p = {test.p_value:.3g} ({test.only_a} scenarios where only {ps} collided, "
        f"{test.only_b} where only {ttd} did)"
    )
    ok = red.reduction > 0 and test.p_value < SIGNIFICANCE
    return Finding(3, claim, REPRODUCED if ok else NOT_REPRODUCED, text, numbers)


def finding_4(df: pd.DataFrame, ps: str = "mpc_ps", ttd: str = "mpc_ttd") -> Finding:
    """PS collides (almost) never faster than the people; TTD much faster, yet mostly slower."""
    claim = (
        "MPC_PS's relative collision velocity is almost never above the people's 0.5 m/s; "
        "MPC_TTD's reaches much higher, yet more than half of its collisions are slower than MPC_PS's."
    )
    missing = _missing(df, 4, claim, (ps, ttd))
    if missing:
        return missing
    v_ps, v_ttd, numbers, too_few = _collided_pair(df, ps, ttd, "relative_velocity", 4, claim)
    if too_few:
        return too_few
    ps_below = float(np.mean(v_ps < PEOPLE_SPEED_MARGIN))
    ttd_above = float(np.mean(v_ttd >= PEOPLE_SPEED_MARGIN))
    median_ps = float(np.median(v_ps))
    ttd_slower = float(np.mean(v_ttd < median_ps))
    numbers.update(
        {
            f"{ps}_share_below_0.55": ps_below,
            f"{ttd}_share_at_or_above_0.55": ttd_above,
            f"{ps}_max": float(v_ps[-1]),
            f"{ttd}_max": float(v_ttd[-1]),
            f"{ps}_median": median_ps,
            f"{ttd}_share_below_{ps}_median": ttd_slower,
        }
    )
    parts = [
        ps_below >= 0.95,
        v_ttd[-1] > v_ps[-1] and ttd_above > 0.05,
        ttd_slower > 0.5,
    ]
    text = (
        f"{100 * ps_below:.1f} % of {ps}'s collisions below {PEOPLE_SPEED_MARGIN} m/s (needs >= 95 %); "
        f"{ttd}'s fastest {v_ttd[-1]:.2f} m/s vs {ps}'s {v_ps[-1]:.2f} m/s, {100 * ttd_above:.1f} % of "
        f"{ttd}'s at >= {PEOPLE_SPEED_MARGIN} m/s (needs > 5 %); {100 * ttd_slower:.1f} % of {ttd}'s "
        f"collisions slower than {ps}'s median {median_ps:.2f} m/s (needs > 50 %)"
    )
    return Finding(4, claim, REPRODUCED if all(parts) else NOT_REPRODUCED, text, numbers)


def paper_findings(df: pd.DataFrame, ps: str = "mpc_ps", ttd: str = "mpc_ttd") -> list[Finding]:
    """The four findings, in order, on one preset's results."""
    return [finding_1(df, ps, ttd), finding_2(df, ps, ttd), finding_3(df, ps, ttd), finding_4(df, ps, ttd)]
