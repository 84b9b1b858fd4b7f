"""Metrics of the paper's protocol (§VII-B), pure functions over a results table.

Every function takes the DataFrame of :func:`evaluation.harness.evaluate` or
:func:`evaluation.results.load_results` (columns of :data:`evaluation.results.COLUMNS`) and
returns a new DataFrame or a small frozen dataclass; nothing is read from or written to disk.
Percentages are in % (0-100).

* (a) :func:`collision_rate`: % of episodes with a collision, with a 95 % Wilson interval;
* (b) :func:`collision_time_curve`: cumulative % of *all* episodes collided by time t (Fig. 4);
* (c) :func:`collision_velocity_curve`: cumulative % of all episodes whose collision had a
  relative velocity <= v (Fig. 5);
* :func:`by_condition`: (a) broken down by crowd size and/or perception errors;
* :func:`mcnemar`: exact McNemar test on the per-scenario collided flags of two policies;
* :func:`relative_reduction`: relative reduction of the collision count of one policy vs another,
  with a paired bootstrap interval.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy import stats

from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_finite, check_int, check_nonnegative

__all__ = [
    "CONDITION_COLUMNS",
    "McNemarResult",
    "Reduction",
    "wilson_interval",
    "collision_rate",
    "collision_time_curve",
    "collision_velocity_curve",
    "by_condition",
    "paired_flags",
    "mcnemar",
    "relative_reduction",
    "holm",
    "FAST_COLLISION_SPEED",
    "fast_collisions",
    "common_scenarios",
    "contact_summary",
    "speed_front",
    "front_comparison",
]

CONDITION_COLUMNS: tuple[str, ...] = ("crowd_size", "position_error", "velocity_error")


def _check_frame(df: pd.DataFrame, columns: Sequence[str]) -> None:
    if not isinstance(df, pd.DataFrame):
        raise ConfigError(f"expected a results DataFrame, got {type(df).__name__}")
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ConfigError(f"the results table lacks columns {missing}")


def _policies(df: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(df["policy"]))


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion, as fractions in [0, 1].

    ``(nan, nan)`` when ``trials == 0``.
    """
    successes = check_int("successes", successes, minimum=0)
    trials = check_int("trials", trials, minimum=0)
    if successes > trials:
        raise ConfigError(f"successes ({successes}) must not exceed trials ({trials})")
    if not 0.0 < confidence < 1.0:
        raise ConfigError(f"confidence must be in (0, 1), got {confidence!r}")
    if trials == 0:
        return (math.nan, math.nan)
    z = float(stats.norm.ppf(0.5 + confidence / 2.0))
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


def _rate_row(collided: pd.Series, confidence: float) -> dict[str, float]:
    n = int(len(collided))
    k = int(collided.sum())
    low, high = wilson_interval(k, n, confidence)
    return {
        "episodes": n,
        "collisions": k,
        "rate": 100.0 * k / n if n else math.nan,
        "ci_low": 100.0 * low,
        "ci_high": 100.0 * high,
    }


def collision_rate(df: pd.DataFrame, confidence: float = 0.95) -> pd.DataFrame:
    """(a) Collision count per policy: episodes, collisions, rate [%] and its Wilson interval [%].

    Indexed by policy (in order of first appearance).
    """
    _check_frame(df, ("policy", "collided"))
    rows = {p: _rate_row(df.loc[df["policy"] == p, "collided"], confidence) for p in _policies(df)}
    table = pd.DataFrame.from_dict(rows, orient="index")
    table.index.name = "policy"
    return table.astype({"episodes": int, "collisions": int}) if len(table) else table


def _cumulative(df: pd.DataFrame, column: str, grid: Sequence[float]) -> pd.DataFrame:
    _check_frame(df, ("policy", "collided", column))
    grid = np.asarray(grid, dtype=float)
    if grid.ndim != 1:
        raise ConfigError(f"the grid of {column} values must be one-dimensional")
    curves = {}
    for policy in _policies(df):
        sub = df[df["policy"] == policy]
        values = np.sort(sub.loc[sub["collided"], column].to_numpy(dtype=float))
        counts = np.searchsorted(values, grid, side="right")
        curves[policy] = 100.0 * counts / len(sub)
    table = pd.DataFrame(curves, index=pd.Index(grid, name=column))
    return table


def collision_time_curve(df: pd.DataFrame, times: Sequence[float]) -> pd.DataFrame:
    """(b) % of all episodes of each policy collided at or before each time [s] (paper Fig. 4).

    Index: ``times``; one column per policy.
    """
    return _cumulative(df, "collision_time", times)


def collision_velocity_curve(df: pd.DataFrame, velocities: Sequence[float]) -> pd.DataFrame:
    """(c) % of all episodes of each policy collided with relative velocity <= v [m/s] (Fig. 5).

    Index: ``velocities``; one column per policy.
    """
    return _cumulative(df, "relative_velocity", velocities)


def by_condition(
    df: pd.DataFrame, by: Sequence[str] = CONDITION_COLUMNS, confidence: float = 0.95
) -> pd.DataFrame:
    """Collision rate per policy and condition (the columns ``by``), with Wilson intervals.

    Also the median collision time [s] and median relative collision velocity [m/s] of the
    collided episodes (nan where none). Indexed by (policy, *by).
    """
    if isinstance(by, str):
        by = (by,)
    by = tuple(by)
    _check_frame(df, ("policy", "collided", "collision_time", "relative_velocity", *by))
    records = []
    for keys, sub in df.groupby(["policy", *by], sort=True):
        hit = sub[sub["collided"]]
        records.append(
            {
                **dict(zip(("policy", *by), keys, strict=True)),
                **_rate_row(sub["collided"], confidence),
                "median_collision_time": float(hit["collision_time"].median()) if len(hit) else math.nan,
                "median_relative_velocity": (
                    float(hit["relative_velocity"].median()) if len(hit) else math.nan
                ),
            }
        )
    return pd.DataFrame.from_records(records).set_index(["policy", *by])


def paired_flags(df: pd.DataFrame, policy_a: str, policy_b: str) -> pd.DataFrame:
    """Collided flags of two policies on the scenarios both ran (same preset and scenario id).

    Columns ``a`` and ``b`` (bool), indexed by (preset, scenario).
    """
    _check_frame(df, ("policy", "preset", "scenario", "collided"))
    for p in (policy_a, policy_b):
        if p not in set(df["policy"]):
            raise ConfigError(f"policy {p!r} is not in the results (it has {_policies(df)})")
    if policy_a == policy_b:
        raise ConfigError("a paired comparison needs two different policies")

    def flags(p: str) -> pd.Series:
        sub = df[df["policy"] == p]
        return sub.set_index(["preset", "scenario"])["collided"].astype(bool)

    pairs = pd.concat({"a": flags(policy_a), "b": flags(policy_b)}, axis=1, join="inner")
    if pairs.empty:
        raise ConfigError(f"{policy_a!r} and {policy_b!r} share no scenario: nothing to pair")
    return pairs


@dataclass(frozen=True)
class McNemarResult:
    """Exact McNemar test of two policies' collided flags on paired scenarios."""

    policy_a: str
    policy_b: str
    pairs: int  # scenarios both policies ran
    both: int  # both collided
    only_a: int  # a collided, b did not
    only_b: int  # b collided, a did not
    neither: int
    p_value: float  # exact two-sided: binomial test of only_a among the discordant pairs, p = 1/2

    @property
    def discordant(self) -> int:
        """Pairs on which exactly one policy collided."""
        return self.only_a + self.only_b


def mcnemar(df: pd.DataFrame, policy_a: str, policy_b: str) -> McNemarResult:
    """Exact McNemar test: do ``policy_a`` and ``policy_b`` collide equally often, pair by pair?

    Under the null, each discordant pair is equally likely to be (a only) or (b only); the
    p-value is the two-sided exact binomial test of ``only_a`` out of the discordant pairs at 1/2
    (1.0 when there is no discordant pair).
    """
    pairs = paired_flags(df, policy_a, policy_b)
    a = pairs["a"].to_numpy()
    b = pairs["b"].to_numpy()
    only_a = int(np.sum(a & ~b))
    only_b = int(np.sum(~a & b))
    discordant = only_a + only_b
    p_value = float(stats.binomtest(only_a, discordant, 0.5).pvalue) if discordant else 1.0
    return McNemarResult(
        policy_a=policy_a,
        policy_b=policy_b,
        pairs=int(len(pairs)),
        both=int(np.sum(a & b)),
        only_a=only_a,
        only_b=only_b,
        neither=int(np.sum(~a & ~b)),
        p_value=p_value,
    )


@dataclass(frozen=True)
class Reduction:
    """Relative reduction of ``policy_b``'s collision count with respect to ``policy_a``'s."""

    policy_a: str
    policy_b: str
    pairs: int
    collisions_a: int
    collisions_b: int
    reduction: float  # [%] 100 (C_a - C_b) / C_a; nan if C_a = 0
    ci_low: float  # [%] paired percentile-bootstrap interval
    ci_high: float  # [%]
    confidence: float
    n_boot: int
    undefined_resamples: int  # resamples with C_a = 0, left out of the interval


def relative_reduction(
    df: pd.DataFrame,
    policy_a: str,
    policy_b: str,
    n_boot: int = 10_000,
    seed: int = 0,
    confidence: float = 0.95,
) -> Reduction:
    """How many fewer collisions ``policy_b`` has than ``policy_a``, relative: 100 (C_a - C_b) / C_a.

    Interval: percentile bootstrap over paired scenarios (a scenario's two flags are resampled
    together). Resampling n pairs with replacement amounts to a multinomial draw of the counts of
    the four pair types (both, a only, b only, neither), which is how it is computed.
    """
    n_boot = check_int("n_boot", n_boot, minimum=1)
    check_int("seed", seed, minimum=0)
    if not 0.0 < confidence < 1.0:
        raise ConfigError(f"confidence must be in (0, 1), got {confidence!r}")
    test = mcnemar(df, policy_a, policy_b)
    n = test.pairs
    c_a = test.both + test.only_a
    c_b = test.both + test.only_b
    reduction = 100.0 * (c_a - c_b) / c_a if c_a else math.nan
    probabilities = np.array([test.both, test.only_a, test.only_b, test.neither], dtype=float) / n
    draws = np.random.default_rng(seed).multinomial(n, probabilities, size=n_boot)
    boot_a = draws[:, 0] + draws[:, 1]
    boot_b = draws[:, 0] + draws[:, 2]
    defined = boot_a > 0
    values = 100.0 * (boot_a[defined] - boot_b[defined]) / boot_a[defined]
    if len(values):
        alpha = (1.0 - confidence) / 2.0
        low, high = (float(v) for v in np.quantile(values, [alpha, 1.0 - alpha]))
    else:
        low = high = math.nan
    return Reduction(
        policy_a=policy_a,
        policy_b=policy_b,
        pairs=n,
        collisions_a=c_a,
        collisions_b=c_b,
        reduction=reduction,
        ci_low=low,
        ci_high=high,
        confidence=confidence,
        n_boot=n_boot,
        undefined_resamples=int(n_boot - defined.sum()),
    )


#: [m/s] relative velocity from which a collision counts as fast: the people's 0.5 m/s plus 10 %
#: (the paper's Fig. 5 threshold; ``evaluation.findings.PEOPLE_SPEED_MARGIN``).
FAST_COLLISION_SPEED = 0.55


def fast_collisions(df: pd.DataFrame, threshold: float = FAST_COLLISION_SPEED) -> int:
    """Number of rows of ``df`` that collided at a relative velocity >= ``threshold`` [m/s]."""
    _check_frame(df, ("collided", "relative_velocity"))
    threshold = check_nonnegative("threshold [m/s]", threshold)
    return int((df["collided"].astype(bool) & (df["relative_velocity"] >= threshold)).sum())


def common_scenarios(df: pd.DataFrame, policies: Sequence[str]) -> pd.DataFrame:
    """The rows of ``policies`` on the scenarios that every one of them ran (for paired tables)."""
    _check_frame(df, ("policy", "scenario"))
    policies = tuple(dict.fromkeys(policies))
    missing = [name for name in policies if name not in set(df["policy"])]
    if missing:
        raise ConfigError(f"policies {missing} are not in the results; present: {_policies(df)}")
    sub = df[df["policy"].isin(policies)]
    counts = sub.groupby("scenario")["policy"].nunique()
    return sub[sub["scenario"].isin(counts[counts == len(policies)].index)]


def holm(p_values: dict[str, float]) -> dict[str, float]:
    """Holm's step-down adjustment of a family of p-values (strong family-wise error control).

    The ``i``-th smallest of ``m`` p-values is multiplied by ``m - i`` (``i`` from 0), the results made
    non-decreasing in that order and capped at 1. Rejecting where the adjusted value is below
    ``alpha`` controls the probability of any false rejection at ``alpha``. Use it when several
    policies are each tested against the same baseline (e.g. several learned layers against
    MPC_TTD). Returns the adjusted values under the same keys.
    """
    if not isinstance(p_values, dict) or not p_values:
        raise ConfigError(f"holm needs a non-empty dict of name -> p-value, got {p_values!r}")
    values = {name: check_finite(f"p-value of {name!r}", value) for name, value in p_values.items()}
    for name, value in values.items():
        if not 0.0 <= value <= 1.0:
            raise ConfigError(f"p-value of {name!r} must be in [0, 1], got {value!r}")
    adjusted: dict[str, float] = {}
    running = 0.0
    for i, name in enumerate(sorted(values, key=values.get)):
        running = max(running, min(1.0, (len(values) - i) * values[name]))
        adjusted[name] = running
    return {name: adjusted[name] for name in p_values}


def contact_summary(df: pd.DataFrame) -> pd.DataFrame:
    """Per policy, over its episodes run through every contact (``after_contact == "continue"``):
    episodes, % with a contact, mean contacts per episode, % with two or more, mean total contact
    time [s], and the median and largest of the episodes' worst closing speeds [m/s] (over those
    with a contact). Empty when no episode ran in continue mode."""
    _check_frame(df, ("policy", "after_contact", "contact_count", "contact_time", "worst_closing_speed"))
    rows = {}
    cont = df[df["after_contact"] == "continue"]
    for policy in _policies(cont):
        sub = cont[cont["policy"] == policy]
        n = len(sub)
        count = sub["contact_count"].to_numpy(dtype=float)
        worst = sub["worst_closing_speed"].dropna()
        rows[policy] = {
            "episodes": n,
            "with contact [%]": 100.0 * float(np.mean(count > 0)),
            "contacts / episode": float(np.mean(count)),
            ">= 2 contacts [%]": 100.0 * float(np.mean(count >= 2)),
            "contact time / episode [s]": float(sub["contact_time"].mean()),
            "worst closing, median [m/s]": float(worst.median()) if len(worst) else float("nan"),
            "worst closing, max [m/s]": float(worst.max()) if len(worst) else float("nan"),
        }
    return pd.DataFrame.from_dict(rows, orient="index")


def _reference_point(policy: str) -> tuple[str, float] | None:
    """``("mpc_ps", 0.3)`` for a reference-speed baseline ``"mpc_ps@0.3"``; None otherwise."""
    base, at, speed = policy.partition("@")
    if not at:
        return None
    try:
        return base, float(speed)
    except ValueError:
        return None


def _progress(sub: pd.DataFrame) -> float:
    column = "progress_speed" if "progress_speed" in sub and sub["progress_speed"].notna().all() else "mean_speed"
    return float(sub[column].mean())


def speed_front(df: pd.DataFrame) -> pd.DataFrame:
    """The reference-speed baselines (policies ``"<strategy>@<speed>"``): per point, its strategy,
    reference speed [m/s], mean progress speed [m/s] (``progress_speed``, else ``mean_speed`` for
    older files), episodes and collision rate [%] with its 95 % Wilson interval; sorted by strategy
    and speed. Empty when no such policy was evaluated."""
    _check_frame(df, ("policy", "collided", "mean_speed"))
    records = []
    for policy in _policies(df):
        point = _reference_point(policy)
        if point is None:
            continue
        sub = df[df["policy"] == policy]
        collided = sub["collided"].astype(bool)
        low, high = wilson_interval(int(collided.sum()), len(sub))
        records.append({
            "policy": policy, "strategy": point[0], "reference speed [m/s]": point[1],
            "progress speed [m/s]": _progress(sub), "episodes": len(sub),
            "rate [%]": 100.0 * float(collided.mean()), "95 % low": 100.0 * low, "95 % high": 100.0 * high,
        })
    if not records:
        return pd.DataFrame()
    return pd.DataFrame.from_records(records).sort_values(["strategy", "reference speed [m/s]"]).set_index("policy")


def front_comparison(df: pd.DataFrame, alpha: float = 0.05) -> pd.DataFrame:
    """Every other policy against the reference-speed front (:func:`speed_front`).

    For each policy that is not a reference point: its progress speed and collision rate, the
    *nearest* reference point (the one of closest mean progress speed), that point's speed and
    rate, the exact McNemar test of the two on their common scenarios (``only policy``, ``only
    point``, p-value) and a verdict (the policy's speed and rate are those of the crowds every
    reference point ran, when the front ran on fewer crowds than the policy): ``"outside the
    front"`` when the policy collides significantly less (p < ``alpha``) than the point while
    progressing at least as fast; ``"inside the front"``
    when it collides significantly more while progressing at most as fast; otherwise ``"on the
    front"`` (no significant difference, or faster and more collisions, or slower and fewer, which
    speed alone may explain). Empty without reference points.
    """
    front = speed_front(df)
    if front.empty:
        return pd.DataFrame()
    # a policy's speed and rate are taken on the crowds every reference point ran (the front may
    # run on fewer crowds than the policies: its first crowds of each condition), so that the
    # policy and its nearest point are compared on the same crowds
    covered = None
    for point in front.index:
        ids = set(df.loc[df["policy"] == point, "scenario"])
        covered = ids if covered is None else covered & ids
    records = []
    for policy in _policies(df):
        if _reference_point(policy) is not None:
            continue
        sub = df[df["policy"] == policy]
        if covered and sub["scenario"].isin(covered).any():
            sub = sub[sub["scenario"].isin(covered)]
        speed = _progress(sub)
        rate = 100.0 * float(sub["collided"].astype(bool).mean())
        nearest = (front["progress speed [m/s]"] - speed).abs().idxmin()
        point = front.loc[nearest]
        test = mcnemar(df, policy, nearest)
        faster = speed >= float(point["progress speed [m/s]"])
        if test.p_value < alpha and test.only_a < test.only_b and faster:
            verdict = "outside the front"
        elif test.p_value < alpha and test.only_a > test.only_b and not faster:
            verdict = "inside the front"
        else:
            verdict = "on the front"
        records.append({
            "policy": policy, "progress speed [m/s]": speed, "rate [%]": rate, "nearest point": nearest,
            "point speed [m/s]": float(point["progress speed [m/s]"]), "point rate [%]": float(point["rate [%]"]),
            "pairs": test.pairs, "only policy": test.only_a, "only point": test.only_b,
            "McNemar p": test.p_value, "verdict": verdict,
        })
    return pd.DataFrame.from_records(records).set_index("policy") if records else pd.DataFrame()
