"""Summarise results/reactive from its saved results only: ``python results/reactive/summarise.py``.

For each crowd model directory (``orca/``, ``social_force/``) and for the blind crowd (the committed
``results/fine`` rows of the *same scenarios*, same seeds), prints a Markdown table: episodes,
collision rates of MPC_PS and MPC_TTD, MPC_TTD's relative reduction vs MPC_PS with its paired
bootstrap 95 % interval and the exact McNemar p, collision velocities (median and share above the
people's 0.5 m/s), and the people's burden. Writes it to ``results/reactive/summary.md``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from evaluation.metrics import mcnemar, relative_reduction
from evaluation.results import load_results

HERE = Path(__file__).resolve().parent
FINE = HERE.parent / "fine" / "episodes.csv"


def _row(label: str, df: pd.DataFrame) -> dict:
    red = relative_reduction(df, "mpc_ps", "mpc_ttd")
    test = mcnemar(df, "mpc_ps", "mpc_ttd")
    out = {"crowd": label, "crowds": test.pairs}
    for policy in ("mpc_ps", "mpc_ttd"):
        d = df[df["policy"] == policy]
        hit = d[d["collided"]]
        out[f"{policy} collisions [%]"] = f"{100 * d['collided'].mean():.1f}"
        v = hit["relative_velocity"].to_numpy()
        out[f"{policy} median v_rel [m/s]"] = f"{np.median(v):.2f}" if v.size else "–"
        out[f"{policy} v_rel > 0.5 [% of coll.]"] = f"{100 * np.mean(v > 0.5):.0f}" if v.size else "–"
        out[f"{policy} median t_coll [s]"] = f"{hit['collision_time'].median():.1f}" if len(hit) else "–"
    out["TTD reduction vs PS [%] (95 % CI)"] = f"{red.reduction:.1f} ({red.ci_low:.1f} to {red.ci_high:.1f})"
    out["McNemar p"] = f"{test.p_value:.2g} ({test.only_a} PS-only, {test.only_b} TTD-only)"
    return out


def _burden(label: str, df: pd.DataFrame) -> list[dict]:
    rows = []
    for policy in ("mpc_ps", "mpc_ttd"):
        d = df[df["policy"] == policy]
        rows.append({
            "crowd": label, "policy": policy,
            "mean deviation [m]": f"{d['people_mean_deviation'].mean():.3f}",
            "max deviation [m] (mean over episodes)": f"{d['people_max_deviation'].mean():.2f}",
            "mean delay [s]": f"{d['people_mean_delay'].mean():.3f}",
            "people affected (mean)": f"{d['people_affected'].mean():.1f}",
        })
    return rows


def _table(records: list[dict]) -> str:
    frame = pd.DataFrame.from_records(records)
    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "|".join("---" for _ in frame.columns) + "|"]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join(lines)


def main() -> None:
    outcome, burden = [], []
    scenarios: set[str] = set()
    for model in ("orca", "social_force"):
        path = HERE / model / "episodes.csv"
        if not path.exists():
            continue
        df = load_results(path)
        paired = df.groupby("scenario")["policy"].nunique()
        df = df[df["scenario"].isin(paired[paired == 2].index)]
        scenarios |= set(df["scenario"])
        outcome.append(_row(f"`{model}`", df))
        burden += _burden(f"`{model}`", df)
    if FINE.exists() and scenarios:
        blind = load_results(FINE)
        blind = blind[blind["scenario"].isin(scenarios)]
        outcome.insert(0, _row("`blind` (results/fine, same crowds)", blind))
        burden = _burden("`blind`", blind) + burden
    text = "\n".join([
        "# results/reactive: summary", "",
        "Written by `results/reactive/summarise.py` from the saved episodes only.", "",
        _table(outcome), "", "The people's burden (means over episodes):", "", _table(burden), "",
    ])
    (HERE / "summary.md").write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
