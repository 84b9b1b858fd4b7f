"""Summarise results/reactive from its saved results only: ``python results/reactive/summarise.py``.

For each crowd model directory (``orca/``, ``social_force/``) and for the blind crowd (the committed
``results/fine_daqp`` (the DAQP run, formerly ``results/fine``) rows of the *same scenarios*, same seeds), prints a Markdown table: episodes,
collision rates of MPC_PS and MPC_TTD, MPC_TTD's relative reduction vs MPC_PS with its paired
bootstrap 95 % interval and the exact McNemar p, collision velocities (median relative velocity and
robot speed at contact), and the people's burden. Writes it to ``results/reactive/summary.md``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from evaluation.metrics import mcnemar, relative_reduction
from evaluation.results import load_results

HERE = Path(__file__).resolve().parent
FINE = HERE.parent / "fine_daqp" / "episodes.csv"  # the DAQP run, as when this summary was made


def _row(label: str, df: pd.DataFrame) -> dict:
    red = relative_reduction(df, "mpc_ps", "mpc_ttd", n_boot=2000)
    test = mcnemar(df, "mpc_ps", "mpc_ttd")
    out = {"crowd": label, "crowds": test.pairs}
    for policy in ("mpc_ps", "mpc_ttd"):
        d = df[df["policy"] == policy]
        hit = d[d["collided"]]
        out[f"{policy} collisions [%]"] = f"{100 * d['collided'].mean():.1f}"
        v = hit["relative_velocity"].to_numpy()
        out[f"{policy} median v_rel [m/s]"] = f"{np.median(v):.2f}" if v.size else "–"
        out[f"{policy} median robot speed at contact [m/s]"] = f"{hit['robot_speed'].median():.2f}" if v.size else "–"
        out[f"{policy} median t_coll [s]"] = f"{hit['collision_time'].median():.1f}" if len(hit) else "–"
        out[f"{policy} mean speed [m/s]"] = f"{d['mean_speed'].mean():.2f}"
        out[f"{policy} fallbacks / episode"] = f"{d['fallbacks'].mean():.1f}"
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


def _paired(df: pd.DataFrame) -> pd.DataFrame:
    both = df.groupby("scenario")["policy"].nunique()
    return df[df["scenario"].isin(both[both == 2].index)]


def _load(name: str) -> pd.DataFrame | None:
    path = HERE / name / "episodes.csv"
    return _paired(load_results(path)) if path.exists() else None


def main() -> None:
    blind_all = load_results(FINE) if FINE.exists() else None
    outcome, burden = [], []
    for model in ("orca", "social_force"):
        df = _load(model)
        if df is None or df.empty:
            continue
        if blind_all is not None:  # the blind crowd on exactly these crowds (same seeds)
            blind = blind_all[blind_all["scenario"].isin(set(df["scenario"]))]
            outcome.append(_row(f"`blind` on the `{model}` crowds (results/fine_daqp)", blind))
            burden += _burden(f"`blind` on the `{model}` crowds", blind)
        outcome.append(_row(f"`{model}`, awareness 1", df))
        burden += _burden(f"`{model}`, awareness 1", df)
    # the awareness sweep: 0 (the blind crowd), 0.5, 1 on the crowds every point of the sweep ran
    sweep, sweep_burden = [], []
    for model in ("orca", "social_force"):
        points = {1.0: _load(model), 0.5: _load(f"{model}_awareness0.5")}
        if any(p is None or p.empty for p in points.values()) or blind_all is None:
            continue
        common = set(points[1.0]["scenario"]) & set(points[0.5]["scenario"])
        points[0.0] = blind_all
        for awareness in (0.0, 0.5, 1.0):
            df = points[awareness][points[awareness]["scenario"].isin(common)]
            label = f"`{model}`, awareness {awareness:g}" + (" (= blind)" if awareness == 0.0 else "")
            sweep.append(_row(label, df))
            sweep_burden += _burden(label, df)
    parts = [
        "# results/reactive: summary", "",
        "Written by `results/reactive/summarise.py` from the saved episodes only. Collision rates are % "
        "of episodes; TTD reduction = 100 (C_PS - C_TTD) / C_PS with a paired bootstrap 95 % interval "
        "(nan when MPC_PS has no collision); McNemar: exact two-sided test on the discordant pairs; "
        "v_rel: relative velocity at first contact.", "",
        "## Awareness 1 (every person reacts to the robot)", "",
        _table(outcome), "", "The people's burden (means over episodes):", "", _table(burden), "",
    ]
    if sweep:
        parts += ["## Awareness sweep (same crowds at every point)", "", _table(sweep), "",
                  _table(sweep_burden), ""]
    text = "\n".join(parts)
    (HERE / "summary.md").write_text(text, encoding="utf-8")
    print(text)


if __name__ == "__main__":
    main()
