"""Summarise results/strategies from its saved episodes only: ``python results/strategies/summarise.py``.

Reads ``results/strategies/episodes.csv`` (the five strategies on the `fine` grid, and the
reference-speed baselines ``mpc_ps@V``/``mpc_ttd@V`` on its first crowds) and writes
``results/strategies/summary.md``:

1. the five strategies on the crowds all five ran (the same crowds and perception errors):
   collisions, fast collisions (relative velocity >= 0.55 m/s, the paper's Fig. 5 threshold),
   severity (impact energy, share above ISO/TS 15066's chest limit), progress speed;
2. every pair of strategies: exact McNemar on the paired outcomes, relative reduction with its
   paired bootstrap interval;
3. the curb's target for each curbed strategy (MPC_TTD_CURB, MPC_TTD_GENTLE: fast collisions at
   least halved against MPC_TTD, collision count significantly below MPC_PS's) and the winner of
   each metric;
4. the reference-speed front and every strategy against it (``evaluation.metrics.front_comparison``:
   the nearest point by progress speed, McNemar on their common crowds).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from evaluation.metrics import (
    FAST_COLLISION_SPEED,
    common_scenarios,
    fast_collisions,
    front_comparison,
    mcnemar,
    relative_reduction,
    speed_front,
    wilson_interval,
)
from evaluation.report import markdown_table
from evaluation.results import load_results
from evaluation.severity import CHEST, impact_energy, permissible_speed

HERE = Path(__file__).resolve().parent
STRATEGIES = ("mpc_ps", "mpc_ttd", "mpc_pfs", "mpc_ttd_curb", "mpc_ttd_gentle")
CURBED = ("mpc_ttd_curb", "mpc_ttd_gentle")  # the strategies with the fast-collision target


def _table(frame: pd.DataFrame) -> str:
    return markdown_table(frame, index=False)


def strategy_table(df: pd.DataFrame) -> pd.DataFrame:
    limit = permissible_speed(CHEST)
    records = []
    for policy in STRATEGIES:
        d = df[df["policy"] == policy]
        hit = d[d["collided"]]
        n, c = len(d), int(d["collided"].sum())
        low, high = wilson_interval(c, n)
        energy = impact_energy(hit["normal_speed"].to_numpy())
        above = int((hit["normal_speed"] > limit).sum())
        records.append({
            "strategy": policy, "crowds": n, "collisions": c,
            "rate [%] (95 % CI)": f"{100 * c / n:.1f} ({100 * low:.1f}-{100 * high:.1f})",
            f"fast (v_rel >= {FAST_COLLISION_SPEED:g} m/s)": fast_collisions(d),
            "median v_rel [m/s]": f"{hit['relative_velocity'].median():.2f}",
            "mean energy [J]": f"{np.nanmean(energy):.2f}",
            f"closing > {limit:.2f} m/s [% of coll.]": f"{100 * above / max(c, 1):.1f}",
            "median t_coll [s]": f"{hit['collision_time'].median():.1f}",
            "progress speed [m/s]": f"{d['progress_speed'].mean():.3f}",
            "fallbacks / episode": f"{d['fallbacks'].mean():.1f}",
        })
    return pd.DataFrame.from_records(records)


def pair_table(df: pd.DataFrame) -> pd.DataFrame:
    records = []
    for i, a in enumerate(STRATEGIES):
        for b in STRATEGIES[i + 1:]:
            test = mcnemar(df, a, b)
            red = relative_reduction(df, a, b, n_boot=2000)
            da, db = df[df["policy"] == a], df[df["policy"] == b]
            records.append({
                "A": a, "B": b, "pairs": test.pairs, "only A collided": test.only_a,
                "only B collided": test.only_b, "McNemar p": f"{test.p_value:.2g}",
                "reduction B vs A [%] (95 % CI)": f"{red.reduction:.1f} ({red.ci_low:.1f} to {red.ci_high:.1f})",
                "fast A / B": f"{fast_collisions(da)} / {fast_collisions(db)}",
            })
    return pd.DataFrame.from_records(records)


def verdicts(df: pd.DataFrame) -> list[str]:
    ttd, ps = (df[df["policy"] == p] for p in ("mpc_ttd", "mpc_ps"))
    f_ttd = fast_collisions(ttd)
    lines = []
    for name in CURBED:
        curb = df[df["policy"] == name]
        f_curb = fast_collisions(curb)
        test = mcnemar(df, "mpc_ps", name)
        halved = f_curb <= 0.5 * f_ttd
        below = test.p_value < 0.05 and test.only_a > test.only_b
        lines.append(
            f"* **The curb's target for {name.upper()}** (fast collisions at least halved against MPC_TTD, "
            f"and significantly fewer collisions than MPC_PS): fast collisions {f_curb} vs MPC_TTD's {f_ttd} "
            f"({100 * f_curb / max(f_ttd, 1):.0f} %: {'halved' if halved else 'not halved'}); collisions "
            f"{int(curb['collided'].sum())} vs MPC_PS's {int(ps['collided'].sum())}, McNemar p = "
            f"{test.p_value:.2g} ({test.only_a} crowds only MPC_PS collided, {test.only_b} only {name.upper()}): "
            f"{'significantly below' if below else 'not significantly below'}. Target "
            f"**{'met' if halved and below else 'not met'}**.")
    limit = permissible_speed(CHEST)
    per = {}
    for p in STRATEGIES:
        d = df[df["policy"] == p]
        hit = d[d["collided"]]
        per[p] = {
            "fewest collisions": int(d["collided"].sum()),
            f"fewest fast collisions (v_rel >= {FAST_COLLISION_SPEED:g} m/s)": fast_collisions(d),
            "lowest mean impact energy": float(np.nanmean(impact_energy(hit["normal_speed"].to_numpy()))),
            f"fewest collisions closing above {limit:.2f} m/s": int((hit["normal_speed"] > limit).sum()),
            "latest median collision time": -float(hit["collision_time"].median()),
            "fastest progress": -float(d["progress_speed"].mean()),
        }
    for metric in next(iter(per.values())):
        ranked = sorted(STRATEGIES, key=lambda p: per[p][metric])
        best = per[ranked[0]][metric]
        tied = [p for p in ranked if per[p][metric] == best]
        rest = [p for p in ranked if p not in tied]

        def fmt(v: float) -> str:
            return f"{int(abs(v))}" if float(v).is_integer() else f"{abs(v):.3g}"

        lead = " and ".join(f"**{p}**" for p in tied) + (" (tied)" if len(tied) > 1 else "")
        nxt = f"; next {rest[0]}, {fmt(per[rest[0]][metric])}" if rest else ""
        lines.append(f"* {metric}: {lead} ({fmt(best)}{nxt})")
    return lines


def front_tables(df: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame]:
    """The front and the strategies against it, all on the crowds every reference point and every
    strategy ran (the front runs on the first crowds of each condition only: the strategies' rates
    and speeds are then those of the same crowds)."""
    points = tuple(p for p in dict.fromkeys(df["policy"]) if "@" in p)
    if not points:
        return pd.DataFrame(), pd.DataFrame()
    df = common_scenarios(df, points + STRATEGIES)
    front = speed_front(df)
    if front.empty:
        return front, front
    points = front.reset_index()[["policy", "episodes", "progress speed [m/s]", "rate [%]", "95 % low", "95 % high"]]
    for col in ("progress speed [m/s]",):
        points[col] = points[col].map(lambda v: f"{v:.3f}")
    for col in ("rate [%]", "95 % low", "95 % high"):
        points[col] = points[col].map(lambda v: f"{v:.1f}")
    comp = front_comparison(df[df["policy"].isin(STRATEGIES) | df["policy"].str.contains("@")])
    comp = comp.reset_index()
    for col in ("progress speed [m/s]", "point speed [m/s]"):
        comp[col] = comp[col].map(lambda v: f"{v:.3f}")
    for col in ("rate [%]", "point rate [%]"):
        comp[col] = comp[col].map(lambda v: f"{v:.1f}")
    comp["McNemar p"] = comp["McNemar p"].map(lambda v: f"{v:.2g}")
    return points, comp


def main() -> None:
    df = load_results(HERE / "episodes.csv")
    df = df[df["preset"] == "fine"]
    common = common_scenarios(df, STRATEGIES)
    parts = [
        "# results/strategies: summary", "",
        "Written by `results/strategies/summarise.py` from the saved episodes only. `fine` preset, "
        "blind crowd, 20 s episodes ending at the first contact. Collision rates are % of episodes "
        "(95 % Wilson interval); v_rel is the relative velocity at first contact; energy 0.5 mu v_n^2 "
        "from the closing (normal) speed, mu the reduced mass of HRP-2 (58 kg) and the chest's "
        f"effective mass ({CHEST.effective_mass:g} kg); progress speed = progress along +x / time.", "",
        f"## The {len(STRATEGIES)} strategies on the same {common['scenario'].nunique()} crowds", "",
        _table(strategy_table(common)), "",
        "## Pairwise comparisons (exact McNemar on the paired outcomes)", "",
        _table(pair_table(common)), "",
        "Reduction = 100 (C_A - C_B) / C_A, paired bootstrap 95 % interval (2000 resamples).", "",
        "## Verdicts", "",
        "Winners by the raw values on the same crowds; only the collision counts are tested (the "
        "pairwise table): a lead of a few collisions or a few hundredths of a joule is within noise.", "",
        *verdicts(common), "",
    ]
    points, comp = front_tables(df)
    if not points.empty:
        parts += [
            "## The reference-speed front (MPC_PS and MPC_TTD at other reference speeds)", "",
            f"On the {points['episodes'].min()} crowds every point and every strategy ran "
            "(the first crowds of each condition).", "",
            _table(points), "",
            "Each strategy against the nearest front point by progress speed, on their common crowds "
            "(*outside*: significantly fewer collisions at an equal or higher speed; *inside*: "
            "significantly more at an equal or lower speed; else *on the front*):", "",
            _table(comp), "",
        ]
    text = "\n".join(parts)
    (HERE / "summary.md").write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
