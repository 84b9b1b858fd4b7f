"""Metrics and findings on hand-made result tables with known answers."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from evaluation import findings as F
from evaluation.metrics import (
    by_condition,
    collision_rate,
    collision_time_curve,
    collision_velocity_curve,
    mcnemar,
    relative_reduction,
    wilson_interval,
)
from ttd_gym.errors import ConfigError


def table(policy_rows: dict[str, list[tuple]]) -> pd.DataFrame:
    """Rows (collided, collision_time, relative_velocity[, crowd_size]) per policy, paired by index."""
    records = []
    for policy, rows in policy_rows.items():
        for i, row in enumerate(rows):
            collided, t, v = row[:3]
            z = row[3] if len(row) > 3 else 8
            records.append(
                {
                    "policy": policy,
                    "preset": "fine",
                    "scenario": f"s{i:03d}",
                    "crowd_size": z,
                    "position_error": 0.0,
                    "velocity_error": 0.0,
                    "collided": collided,
                    "collision_time": t if collided else math.nan,
                    "relative_velocity": v if collided else math.nan,
                    "duration": t if collided else 20.0,
                }
            )
    return pd.DataFrame.from_records(records)


def flags_table(both: int, only_a: int, only_b: int, neither: int) -> pd.DataFrame:
    a = [True] * both + [True] * only_a + [False] * only_b + [False] * neither
    b = [True] * both + [False] * only_a + [True] * only_b + [False] * neither
    return table({"A": [(x, 10.0, 0.3) for x in a], "B": [(x, 12.0, 0.4) for x in b]})


def test_wilson_interval_known_values():
    low, high = wilson_interval(2, 10)
    assert low == pytest.approx(0.05668, abs=1e-5) and high == pytest.approx(0.50984, abs=1e-5)
    low, high = wilson_interval(0, 20)
    assert low == 0.0 and high == pytest.approx(0.16113, abs=1e-5)
    assert wilson_interval(5, 5)[1] == 1.0
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ConfigError):
        wilson_interval(3, 2)


def test_collision_rate_per_policy():
    df = flags_table(3, 8, 2, 7)  # A: 11/20, B: 5/20
    rate = collision_rate(df)
    assert list(rate.index) == ["A", "B"]
    assert rate.loc["A", "collisions"] == 11 and rate.loc["A", "episodes"] == 20
    assert rate.loc["A", "rate"] == pytest.approx(55.0)
    assert rate.loc["B", "rate"] == pytest.approx(25.0)
    low, high = wilson_interval(5, 20)
    assert rate.loc["B", "ci_low"] == pytest.approx(100 * low)
    assert rate.loc["B", "ci_high"] == pytest.approx(100 * high)


def test_cumulative_curves_count_all_episodes_at_or_below_the_value():
    df = table(
        {
            "A": [(True, 6.0, 0.2), (True, 8.0, 0.5), (False, 0, 0), (True, 8.0, 0.9)],
            "B": [(False, 0, 0), (True, 15.0, 1.4), (False, 0, 0), (False, 0, 0)],
        }
    )
    times = collision_time_curve(df, [0.0, 5.99, 6.0, 7.9, 8.0, 20.0])
    assert times["A"].tolist() == [0.0, 0.0, 25.0, 25.0, 75.0, 75.0]
    assert times["B"].tolist() == [0.0, 0.0, 0.0, 0.0, 0.0, 25.0]
    speeds = collision_velocity_curve(df, [0.1, 0.5, 1.0, 2.0])
    assert speeds["A"].tolist() == [0.0, 50.0, 75.0, 75.0]
    assert speeds["B"].tolist() == [0.0, 0.0, 0.0, 25.0]


def test_by_condition_breaks_down_by_crowd_size():
    df = table({"A": [(True, 6.0, 0.2, 8), (False, 0, 0, 8), (True, 9.0, 0.6, 16), (True, 11.0, 0.4, 16)]})
    out = by_condition(df, by=("crowd_size",))
    assert out.loc[("A", 8), "rate"] == pytest.approx(50.0)
    assert out.loc[("A", 16), "rate"] == pytest.approx(100.0)
    assert out.loc[("A", 16), "median_collision_time"] == pytest.approx(10.0)
    assert out.loc[("A", 8), "median_relative_velocity"] == pytest.approx(0.2)


def test_mcnemar_exact_p_values_by_hand():
    result = mcnemar(flags_table(3, 8, 2, 7), "A", "B")
    assert (result.pairs, result.both, result.only_a, result.only_b, result.neither) == (20, 3, 8, 2, 7)
    # two-sided exact: 2 P(X <= 2), X ~ Bin(10, 1/2) = 2 (1 + 10 + 45) / 1024
    assert result.p_value == pytest.approx(112 / 1024, rel=1e-12)
    assert mcnemar(flags_table(0, 9, 1, 0), "A", "B").p_value == pytest.approx(22 / 1024, rel=1e-12)
    assert mcnemar(flags_table(4, 0, 0, 4), "A", "B").p_value == 1.0
    # symmetric in the policies
    assert mcnemar(flags_table(3, 8, 2, 7), "B", "A").p_value == pytest.approx(112 / 1024)


def test_mcnemar_pairs_only_shared_scenarios_and_checks_policies():
    df = flags_table(3, 8, 2, 7)
    df = df[~((df["policy"] == "B") & (df["scenario"] == "s000"))]  # drop a both-collided pair
    assert mcnemar(df, "A", "B").pairs == 19 and mcnemar(df, "A", "B").both == 2
    with pytest.raises(ConfigError, match="not in the results"):
        mcnemar(df, "A", "C")


def test_fast_collisions_and_common_scenarios():
    from evaluation.metrics import FAST_COLLISION_SPEED, common_scenarios, fast_collisions

    df = table({"A": [(True, 1.0, 0.2), (True, 2.0, 0.55), (True, 3.0, 0.9), (False, 0, 0)],
                "B": [(True, 1.0, 0.6), (False, 0, 0)]})
    assert FAST_COLLISION_SPEED == 0.55
    a = df[df["policy"] == "A"]
    assert fast_collisions(a) == 2  # 0.55 counts (>=); the non-collided row's NaN never does
    assert fast_collisions(a, threshold=0.1) == 3 and fast_collisions(df) == 3
    with pytest.raises(ConfigError, match="threshold"):
        fast_collisions(a, threshold=-1)
    with pytest.raises(ConfigError, match="lacks columns"):
        fast_collisions(a.drop(columns="relative_velocity"))
    common = common_scenarios(df, ("A", "B"))
    assert sorted(set(common["scenario"])) == ["s000", "s001"] and len(common) == 4
    assert len(common_scenarios(df, ("A", "A"))) == 4  # a repeated name counts once
    with pytest.raises(ConfigError, match="not in the results"):
        common_scenarios(df, ("A", "C"))


def test_holm_adjustment_by_hand_and_bad_input():
    from evaluation.metrics import holm

    # sorted 0.01, 0.03, 0.04 -> 3 * 0.01, max(0.03, 2 * 0.03), max(0.06, 1 * 0.04)
    assert holm({"a": 0.01, "b": 0.04, "c": 0.03}) == pytest.approx({"a": 0.03, "b": 0.06, "c": 0.06})
    assert list(holm({"b": 0.5, "a": 0.2})) == ["b", "a"]  # the caller's order is kept
    assert holm({"a": 0.6, "b": 0.7}) == {"a": 1.0, "b": 1.0}  # capped at 1
    assert holm({"only": 0.02}) == {"only": 0.02}
    for bad in ({}, {"a": 1.5}, {"a": float("nan")}, {"a": True}, [0.1]):
        with pytest.raises(ConfigError):
            holm(bad)


def test_relative_reduction_value_and_paired_bootstrap():
    df = flags_table(3, 8, 2, 7)
    red = relative_reduction(df, "A", "B", n_boot=20_000, seed=1)
    assert red.reduction == pytest.approx(100 * 6 / 11)
    assert red.ci_low < red.reduction < red.ci_high
    assert red == relative_reduction(df, "A", "B", n_boot=20_000, seed=1)  # seeded
    # the multinomial shortcut equals resampling pairs explicitly (same distribution)
    rng = np.random.default_rng(0)
    a = np.array([1] * 11 + [0] * 9)
    b = np.array([1] * 3 + [0] * 8 + [1] * 2 + [0] * 7)
    idx = rng.integers(0, 20, size=(20_000, 20))
    ca, cb = a[idx].sum(1), b[idx].sum(1)
    ok = ca > 0
    explicit = np.quantile(100 * (ca[ok] - cb[ok]) / ca[ok], [0.025, 0.975])
    assert red.ci_low == pytest.approx(explicit[0], abs=3.0)
    assert red.ci_high == pytest.approx(explicit[1], abs=3.0)
    # identical flags: no uncertainty about a zero reduction
    same = relative_reduction(flags_table(5, 0, 0, 5), "A", "B", n_boot=500)
    assert (same.reduction, same.ci_low, same.ci_high) == (0.0, 0.0, 0.0)
    assert math.isnan(relative_reduction(flags_table(0, 0, 3, 5), "A", "B", n_boot=100).reduction)


# --- findings ----------------------------------------------------------------------------------


def paper_like(n: int = 400, seed: int = 0) -> pd.DataFrame:
    """PS collides 40 % of the time at 6-14 s, slowly; TTD on the same scenarios, fewer, later."""
    rng = np.random.default_rng(seed)
    ps, ttd = [], []
    for _ in range(n):
        if rng.random() < 0.4:
            t = rng.uniform(6, 14)
            ps.append((True, t, rng.uniform(0.3, 0.52)))
            if rng.random() < 0.8:  # TTD collides on 80 % of them, later; half slow, some fast
                v = rng.uniform(0.05, 0.3) if rng.random() < 0.6 else rng.uniform(0.6, 1.5)
                ttd.append((True, t + rng.uniform(1, 4), v))
            else:
                ttd.append((False, 0, 0))
        else:
            ps.append((False, 0, 0))
            ttd.append((False, 0, 0))
    return table({"mpc_ps": ps, "mpc_ttd": ttd})


def test_findings_reproduced_on_a_paper_like_table():
    results = F.paper_findings(paper_like())
    assert [f.verdict for f in results] == [F.REPRODUCED] * 4
    assert results[2].numbers["mcnemar_p"] < 0.05


def test_findings_not_reproduced_when_the_claims_fail():
    df = paper_like()
    early = df.copy()
    early.loc[(early["policy"] == "mpc_ps") & early["collided"], "collision_time"] -= 4.0
    assert F.finding_1(early).verdict == F.NOT_REPRODUCED
    swapped = df.replace({"policy": {"mpc_ps": "mpc_ttd", "mpc_ttd": "mpc_ps"}})
    assert F.finding_2(swapped).verdict == F.NOT_REPRODUCED
    assert F.finding_3(swapped).verdict == F.NOT_REPRODUCED
    assert F.finding_4(swapped).verdict == F.NOT_REPRODUCED
    # equal collision counts: no reduction, not significant
    assert F.finding_3(flags_table(10, 0, 0, 10).replace({"policy": {"A": "mpc_ps", "B": "mpc_ttd"}})).verdict == (
        F.NOT_REPRODUCED
    )


def test_findings_not_applicable_without_data():
    df = paper_like()
    only_ps = df[df["policy"] == "mpc_ps"]
    assert {f.verdict for f in F.paper_findings(only_ps)} == {F.NOT_APPLICABLE}
    quiet = table({"mpc_ps": [(False, 0, 0)] * 10, "mpc_ttd": [(False, 0, 0)] * 10})
    verdicts = [f.verdict for f in F.paper_findings(quiet)]
    assert verdicts == [F.REPRODUCED, F.NOT_APPLICABLE, F.NOT_APPLICABLE, F.NOT_APPLICABLE]
