"""Summarise results/rl from its saved files only: ``python results/rl/summarise.py``.

Reads the held-out evaluation ``results/rl/heldout/episodes.csv`` (every learned policy, the
five MPC strategies and the reference-speed front on the same crowds) and each training run's
``model.json`` and ``monitor.csv`` (every directory of ``results/rl`` with a ``model.json``), and
writes ``results/rl/summary.md``:

1. every policy on the crowds all of them ran: collisions, fast collisions (relative velocity
   >= 0.55 m/s), median relative velocity, mean (walking) speed, progress speed;
2. each learned policy against each MPC strategy: exact McNemar, paired bootstrap reduction;
3. the issue's aim for each learned policy, condition by condition (significantly fewer
   collisions than MPC_TTD, an equal or higher mean speed, outside the speed-matched front, no
   more fast collisions than MPC_TTD), with Holm's correction over the learned policies' tests
   against MPC_TTD when there are several (each run is one try at the aim);
4. the learned policies against the front (``evaluation.metrics.front_comparison``);
5. the same comparison per crowd size and per perception-error condition (descriptive);
6. the compute spent on each training run (timesteps, wall time, steps/s; the Lagrange multiplier
   of a constrained run) and its training curve's start and end (collision rate over training
   episodes).

``--heldout DIR`` and ``--run DIR`` (repeatable) point elsewhere (e.g. at another experiment).
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import pandas as pd

from evaluation.metrics import (
    FAST_COLLISION_SPEED,
    common_scenarios,
    fast_collisions,
    front_comparison,
    holm,
    mcnemar,
    relative_reduction,
    speed_front,
)
from evaluation.report import markdown_table
from evaluation.results import load_results

HERE = Path(__file__).resolve().parent
BASELINES = ("mpc_ttd", "mpc_ps", "mpc_ttd_curb", "mpc_ttd_gentle", "mpc_pfs")


def _table(frame: pd.DataFrame) -> str:
    return markdown_table(frame, index=False)


def learned_policies(df: pd.DataFrame) -> tuple[str, ...]:
    return tuple(p for p in dict.fromkeys(df["policy"]) if p not in BASELINES and "@" not in p)


def policy_table(df: pd.DataFrame, policies: tuple[str, ...]) -> pd.DataFrame:
    records = []
    for policy in policies:
        d = df[df["policy"] == policy]
        hit = d[d["collided"]]
        n, c = len(d), int(d["collided"].sum())
        records.append({
            "policy": policy, "crowds": n, "collisions": c, "rate [%]": f"{100 * c / n:.1f}",
            f"fast (>= {FAST_COLLISION_SPEED:g} m/s)": fast_collisions(d),
            "median v_rel [m/s]": f"{hit['relative_velocity'].median():.3f}",
            "median t_coll [s]": f"{hit['collision_time'].median():.1f}",
            "mean speed [m/s]": f"{d['mean_speed'].mean():.3f}",
            "progress speed [m/s]": f"{d['progress_speed'].mean():.3f}",
        })
    return pd.DataFrame.from_records(records)


def pair_table(df: pd.DataFrame, learned: str) -> pd.DataFrame:
    records = []
    for base in BASELINES:
        if base not in set(df["policy"]):
            continue
        test = mcnemar(df, base, learned)
        red = relative_reduction(df, base, learned, n_boot=2000)
        records.append({
            "baseline": base, "pairs": test.pairs, "only the baseline collided": test.only_a,
            "only the learned policy collided": test.only_b, "McNemar p": f"{test.p_value:.2g}",
            "reduction vs baseline [%] (95 % CI)": f"{red.reduction:.1f} ({red.ci_low:.1f} to {red.ci_high:.1f})",
        })
    return pd.DataFrame.from_records(records)


def aim(df: pd.DataFrame, learned: str, p_adjusted: float | None = None) -> list[str]:
    rl, ttd = df[df["policy"] == learned], df[df["policy"] == "mpc_ttd"]
    test = mcnemar(df, "mpc_ttd", learned)
    p = test.p_value if p_adjusted is None else p_adjusted
    fewer = p < 0.05 and test.only_a > test.only_b
    adjusted = "" if p_adjusted is None else f" (Holm-adjusted over the learned policies: {p_adjusted:.2g})"
    speed_rl, speed_ttd = rl["mean_speed"].mean(), ttd["mean_speed"].mean()
    prog_rl, prog_ttd = rl["progress_speed"].mean(), ttd["progress_speed"].mean()
    comp = front_comparison(df[df["policy"].isin((learned,)) | df["policy"].str.contains("@")])
    verdict = str(comp.loc[learned, "verdict"]) if learned in comp.index else "no front in the file"
    f_rl, f_ttd = fast_collisions(rl), fast_collisions(ttd)
    checks = [
        (f"significantly fewer collisions than MPC_TTD (McNemar p < 0.05): {int(rl['collided'].sum())} vs "
         f"{int(ttd['collided'].sum())}, {test.only_b} crowds only the learned policy collided, {test.only_a} only "
         f"MPC_TTD, p = {test.p_value:.2g}{adjusted}", fewer),
        (f"an equal or higher mean speed, both walking and progress (the stricter reading): walking {speed_rl:.3f} vs "
         f"{speed_ttd:.3f} m/s, progress {prog_rl:.3f} vs {prog_ttd:.3f} m/s", speed_rl >= speed_ttd and prog_rl >= prog_ttd),
        (f"outside the baselines' speed-matched front: {verdict}", verdict == "outside the front"),
        (f"no more fast collisions (>= {FAST_COLLISION_SPEED:g} m/s) than MPC_TTD: {f_rl} vs {f_ttd}", f_rl <= f_ttd),
    ]
    lines = [f"* [{'x' if ok else ' '}] {text}" for text, ok in checks]
    met = all(ok for _, ok in checks)
    lines.append(f"\n**The aim is {'reached' if met else 'not reached'}** ({sum(ok for _, ok in checks)} of 4 conditions hold).")
    return lines


def front_tables(df: pd.DataFrame, learned: tuple[str, ...]) -> tuple[pd.DataFrame, pd.DataFrame]:
    front = speed_front(df).reset_index()
    if front.empty:
        return front, front
    front = front[["policy", "episodes", "progress speed [m/s]", "rate [%]", "95 % low", "95 % high"]]
    comp = front_comparison(df[df["policy"].isin(learned + BASELINES) | df["policy"].str.contains("@")]).reset_index()
    for frame in (front, comp):
        for col in frame.columns:
            if "speed" in col:
                frame[col] = frame[col].map(lambda v: f"{v:.3f}")
            elif "rate" in col or "95 %" in col:
                frame[col] = frame[col].map(lambda v: f"{v:.1f}")
    comp["McNemar p"] = comp["McNemar p"].map(lambda v: f"{v:.2g}")
    return front, comp


def headroom(df: pd.DataFrame) -> list[str]:
    """What a layer that picks one constant reference speed per crowd could do with hindsight.

    MPC_TTD at its nominal 0.5 m/s and at each reference speed of the front ran on the same crowds;
    a crowd counts as avoidable when at least one of those speeds avoids it. No policy can know
    which speed that is in advance: this is an upper bound on what speed selection alone gains,
    not a target."""
    family = [p for p in dict.fromkeys(df["policy"]) if p == "mpc_ttd" or p.startswith("mpc_ttd@")]
    if len(family) < 2:
        return []
    sub = common_scenarios(df, tuple(family))
    table = sub.pivot_table(index="scenario", columns="policy", values="collided", aggfunc="first").astype(bool)
    ttd = int(table["mpc_ttd"].sum())
    oracle = int(table.all(axis=1).sum())
    speeds = ", ".join(p.split("@")[1] for p in family if "@" in p)
    return [
        f"* On {len(table)} crowds, MPC_TTD collides on {ttd}. With hindsight, choosing per crowd the best of "
        f"its nominal 0.5 m/s and the reference speeds {speeds} m/s, it would collide on {oracle} "
        f"({100 * (ttd - oracle) / ttd:.0f} % fewer). No policy knows that choice in advance: this bounds what "
        "constant speed selection could gain, it is not a target.",
    ]


def breakdown(df: pd.DataFrame, learned: str, key: str) -> pd.DataFrame:
    records = []
    for value, sub in df.groupby(key):
        rl, ttd = sub[sub["policy"] == learned], sub[sub["policy"] == "mpc_ttd"]
        test = mcnemar(sub, "mpc_ttd", learned)
        records.append({
            key: value, "crowds": len(rl),
            "learned collisions": int(rl["collided"].sum()), "MPC_TTD collisions": int(ttd["collided"].sum()),
            "only learned / only MPC_TTD": f"{test.only_b} / {test.only_a}", "McNemar p": f"{test.p_value:.2g}",
            "learned / MPC_TTD mean speed [m/s]": f"{rl['mean_speed'].mean():.3f} / {ttd['mean_speed'].mean():.3f}",
            "learned / MPC_TTD fast": f"{fast_collisions(rl)} / {fast_collisions(ttd)}",
        })
    return pd.DataFrame.from_records(records)


def training(run: Path) -> list[str]:
    meta = json.loads((run / "model.json").read_text(encoding="utf-8"))
    info = meta["training"]
    monitor = pd.read_csv(run / "monitor.csv", comment="#")
    seconds = info.get("seconds")
    compute = (f"{seconds / 3600:.2f} h of wall time on this project's 2-core machine "
               f"({meta['num_timesteps'] / seconds:.0f} steps/s overall" if seconds else "(wall time not recorded yet")
    lines = [
        f"* `{run.name}`: {meta['algo']} on {meta['controller']} (`{meta['preset']}`), grid {meta['grid']}, "
        f"reward weights {dict(meta['env_kwargs']).get('reward_weights', 'default')}, seed {meta['seed']}, "
        f"{meta['n_envs']} envs, net {meta['policy_kwargs']}, algorithm arguments {meta['algo_kwargs']}.",
        f"* Compute: **{meta['num_timesteps']:,} timesteps** ({len(monitor):,} training episodes) in "
        f"{compute}; status: {info['status']}).",
    ]
    if meta["algo"] == "ppo_lagrangian":
        args = meta["algo_kwargs"]
        lines.append(
            f"* Constraint: expected collisions per episode <= {args.get('cost_limit')} (dual step "
            f"{args.get('lambda_lr')}, initial multiplier {args.get('lambda_init', 0)}); multiplier at the end: "
            f"{info.get('lagrange_multiplier', float('nan')):.2f}."
        )
    if len(monitor) >= 200:
        head, tail = monitor.head(500), monitor.tail(500)
        lines.append(
            f"* Training episodes (training crowds, the whole grid): collision rate {100 * head['collision'].mean():.1f} % "
            f"over the first {len(head)}, {100 * tail['collision'].mean():.1f} % over the last {len(tail)}; "
            f"mean speed {head['mean_speed'].mean():.3f} -> {tail['mean_speed'].mean():.3f} m/s."
        )
    return lines


def runs_of(paths: list[str] | None) -> list[Path]:
    if paths:
        return [Path(p) for p in paths]
    return sorted(p.parent for p in HERE.glob("*/model.json"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--heldout", default=str(HERE / "heldout"))
    parser.add_argument("--run", action="append", help="a training run directory (repeatable; default: every "
                        "directory of results/rl with a model.json)")
    parser.add_argument("--out", default=str(HERE / "summary.md"))
    args = parser.parse_args()
    df = load_results(Path(args.heldout) / "episodes.csv")
    learned = learned_policies(df)
    if not learned:
        raise SystemExit(f"no learned policy in {args.heldout}")
    present = tuple(p for p in learned + BASELINES if p in set(df["policy"]))
    points = tuple(p for p in dict.fromkeys(df["policy"]) if "@" in p)
    common = common_scenarios(df, present + points)
    strategies = common_scenarios(df, present)
    front, comp = front_tables(common, learned)
    several = len(learned) > 1
    adjusted = holm({name: mcnemar(common, "mpc_ttd", name).p_value for name in learned}) if several else {}
    parts = [
        "# results/rl: summary", "",
        "Written by `results/rl/summarise.py` from the saved files only. Held-out crowds: the evaluation "
        "grid of seed 0 (no training or validation crowd, `agents.seeds`), `fine` preset, blind crowd, 20 s "
        "episodes ending at the first contact. Mean (walking) speed = walked distance / time; progress "
        "speed = progress along +x / time (the front's axis).", "",
        "## Training", "",
    ]
    for run in runs_of(args.run):
        parts += [*training(run), ""]
    parts += [
        f"## Every policy on the same {strategies['scenario'].nunique()} held-out crowds", "",
        _table(policy_table(strategies, present)), "",
    ]
    for name in learned:
        parts += [
            f"## {name} against each MPC strategy (exact McNemar on the paired outcomes)", "",
            _table(pair_table(strategies, name)), "",
            "Reduction = 100 (C_baseline - C_learned) / C_baseline, paired bootstrap 95 % interval.", "",
        ]
    if several:
        parts += ["## The learned policies against each other", ""]
        for a, b in itertools.combinations(learned, 2):
            test = mcnemar(strategies, a, b)
            parts.append(f"* {a} vs {b}: {test.pairs} pairs, only {a} collided on {test.only_a}, only {b} on "
                         f"{test.only_b}, McNemar p = {test.p_value:.2g}.")
        parts.append("")
    for name in learned:
        parts += [f"## The aim: {name}", "", *aim(common, name, adjusted.get(name)), ""]
    if not front.empty:
        parts += [
            f"## The speed-matched front (on the {common['scenario'].nunique()} crowds every point ran)", "",
            _table(front), "", _table(comp), "",
        ]
        room = headroom(common)
        if room:
            parts += ["## Headroom of speed selection (hindsight, descriptive)", "", *room, ""]
    for name in learned:
        parts += [
            f"## {name} per crowd size (descriptive: 180 crowds each, no correction for multiple tests)", "",
            _table(breakdown(strategies, name, "crowd_size")), "",
            f"## {name} per perception error [m] (position)", "",
            _table(breakdown(strategies, name, "position_error")), "",
        ]
    text = "\n".join(parts)
    Path(args.out).write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
