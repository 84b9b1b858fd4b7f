"""``report.md`` of an evaluation directory, from its saved results only.

:func:`write_report` reads ``episodes.csv`` and ``run.json``, draws the figures into
``figures/`` and writes ``report.md``: the run's metadata, the collision rates, breakdowns by
condition, the paired tests, and the paper's four findings with their verdicts
(:mod:`evaluation.findings`). With several presets in one file, each gets its own section.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pandas as pd

from evaluation.findings import paper_findings
from evaluation.metrics import (
    by_condition,
    collision_rate,
    contact_summary,
    front_comparison,
    mcnemar,
    relative_reduction,
    speed_front,
)
from evaluation.plots import plot_all, plot_speed_front
from evaluation.results import load_results
from evaluation.severity import CHEST, HRP2_MASS, permissible_speed, severity_table

__all__ = ["write_report", "markdown_table"]


def _cell(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "–"
        return f"{value:.3g}" if abs(value) < 1e-2 and value != 0 else f"{value:.2f}"
    return str(value)


def markdown_table(frame: pd.DataFrame, index: bool = True) -> str:
    """A GitHub-flavoured Markdown table of ``frame`` (floats with 2 decimals)."""
    frame = frame.reset_index() if index else frame
    header = "| " + " | ".join(str(c) for c in frame.columns) + " |"
    rule = "|" + "|".join("---" for _ in frame.columns) + "|"
    rows = ["| " + " | ".join(_cell(v) for v in row) + " |" for row in frame.itertuples(index=False)]
    return "\n".join([header, rule, *rows])


def _metadata(out: Path, df: pd.DataFrame) -> list[str]:
    path = out / "run.json"
    run: dict[str, Any] = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    lines = ["## Run", ""]
    if not run:
        lines.append("No `run.json`: the results were not written by `evaluation.evaluate`.")
    commit = run.get("commit")
    if commit:
        lines.append(f"- commit: `{commit}`" + (" (with uncommitted changes)" if run.get("dirty") else ""))
    if run:
        sessions = run.get("sessions", [])
        lines.append(
            f"- wall time: {float(run.get('elapsed_s', 0.0)):.1f} s over {len(sessions)} session(s); "
            f"status of the last: {run.get('status', '?')}"
        )
        lines.append(f"- executor: {run.get('executor')} with {run.get('workers')} worker(s)")
        grid = ", ".join(
            f"{k} = {run[k]}" for k in ("crowds_per_condition", "base_seed") if k in run
        )
        lines.append(
            f"- last session: preset {run.get('preset')}, {run.get('n_scenarios')} scenarios x "
            f"{len(run.get('policies', []))} policies" + (f" ({grid})" if grid else "")
        )
        if run.get("env_kwargs"):
            lines.append(f"- environment arguments: `{run['env_kwargs']}`")
    counts = df.groupby(["preset", "policy"]).size()
    lines.append(
        "- episodes in `episodes.csv`: "
        + ", ".join(f"{n} ({preset}, {policy})" for (preset, policy), n in counts.items())
    )
    wall = df["wall_time"].to_numpy(dtype=float)
    steps = df["episode_length"].to_numpy(dtype=float)
    if len(df) and wall.sum() > 0:
        lines.append(
            f"- simulation cost: {wall.mean():.2f} s per episode, "
            f"{1000 * wall.sum() / max(steps.sum(), 1):.1f} ms per step (one process)"
        )
    lines.append("")
    return lines


def _paired(df: pd.DataFrame, policies: Sequence[str]) -> list[str]:
    lines = ["### Paired comparisons", ""]
    records = []
    for a, b in itertools.combinations(policies, 2):
        try:
            test = mcnemar(df, a, b)
            red = relative_reduction(df, a, b)
        except ValueError as error:
            lines.append(f"- {a} vs {b}: {error}")
            continue
        records.append(
            {
                "A": a,
                "B": b,
                "pairs": test.pairs,
                "collisions A": red.collisions_a,
                "collisions B": red.collisions_b,
                "only A": test.only_a,
                "only B": test.only_b,
                "McNemar p": test.p_value,
                "reduction B vs A [%]": red.reduction,
                "95 % CI [%]": f"{_cell(red.ci_low)} to {_cell(red.ci_high)}",
            }
        )
    if records:
        lines.append(markdown_table(pd.DataFrame.from_records(records), index=False))
        lines += [
            "",
            "McNemar: exact two-sided binomial test on the discordant pairs. Reduction: "
            "100 (C_A − C_B) / C_A, interval from a paired bootstrap (10 000 resamples, seed 0).",
        ]
    lines.append("")
    return lines


def _findings(df: pd.DataFrame) -> list[str]:
    lines = ["### The paper's findings", ""]
    for finding in paper_findings(df):
        lines.append(f"{finding.number}. **{finding.verdict}** — {finding.claim}  ")
        lines.append(f"   {finding.explanation}.")
    n = int(df.groupby("policy").size().min())
    lines += [
        "",
        "Criteria: see `evaluation/findings.py` and docs/evaluation.md. The paper ran 3600 crowds "
        f"per strategy; this section rests on {n} per policy"
        + (", too few for the paper's effect sizes to be resolved: read the verdicts as provisional." if n < 1000 else "."),
        "",
    ]
    return lines


def _preset_section(out: Path, df: pd.DataFrame, preset: str) -> list[str]:
    policies = list(dict.fromkeys(df["policy"]))
    figures = plot_all(df, out / "figures", prefix=f"{preset}_")
    rel = {name: os.path.relpath(path, out) for name, path in figures.items()}
    summary = (
        df.groupby("policy", sort=False)[
            ["fallbacks", "solver_failures", "solver_retries", "mean_speed", "min_distance", "mean_ttd",
             "episode_length"]
        ]
        .mean()
        .rename(columns=lambda c: f"mean {c}")
    )
    models = sorted(set(df["crowd_model"])) if "crowd_model" in df else ["blind"]
    burden = (
        df.groupby("policy", sort=False)[
            ["people_mean_deviation", "people_max_deviation", "people_mean_delay", "people_affected"]
        ]
        .mean()
        .rename(columns={
            "people_mean_deviation": "mean deviation [m]",
            "people_max_deviation": "max deviation [m]",
            "people_mean_delay": "mean delay [s]",
            "people_affected": "people affected",
        })
    )
    lines = [
        f"## Preset `{preset}`",
        "",
        "### Collision count",
        "",
        markdown_table(collision_rate(df).rename(columns={"rate": "rate [%]", "ci_low": "95 % low", "ci_high": "95 % high"})),
        "",
        "Rates are % of all episodes; the interval is the 95 % Wilson score interval.",
        "",
        f"![collision time]({rel['collision_time']})",
        "",
        f"![collision velocity]({rel['collision_velocity']})",
        "",
        "### By condition",
        "",
        markdown_table(by_condition(df, by=("crowd_size",))),
        "",
        markdown_table(by_condition(df, by=("position_error", "velocity_error"))),
        "",
        f"![rate by crowd size]({rel['rate_by_crowd_size']})",
        "",
        f"![rate by error]({rel['rate_by_error']})",
        "",
        "### Episode statistics",
        "",
        markdown_table(summary),
        "",
        "TTD statistics cap each step's TTD at the MPC horizon N T; min_distance < 0 is the "
        "penetration reached by the end of the colliding step.",
        "",
        _retries_line(df),
        "",
        "### The people's burden",
        "",
        f"Crowd model(s): {', '.join(f'`{m}`' for m in models)}.",
        "",
        markdown_table(burden),
        "",
        "Per episode, against each person's free (blind) motion: deviation = distance from the free "
        "position (each person's largest, averaged over the crowd; and the largest of anyone), delay = "
        "lost progress along the preferred direction / preferred speed at the end (averaged over the "
        "crowd), people affected = people who left their free motion; the table averages episodes. "
        "All zero for the blind crowd.",
        "",
    ]
    lines += _severity(df)
    lines += _contacts(df)
    lines += _front(out, df, preset)
    # the reference-speed points are tested in the front's section (each policy against its
    # nearest point), not pair by pair with everything
    points = set(speed_front(df).index)
    paired = [p for p in policies if p not in points]
    if len(paired) > 1:
        lines += _paired(df, paired)
    lines += _findings(df)
    return lines


def _severity(df: pd.DataFrame) -> list[str]:
    limit = permissible_speed(CHEST)
    return [
        "### Severity",
        "",
        markdown_table(severity_table(df)),
        "",
        f"Impact energy 0.5 mu v_n^2 from the closing (normal) speed at the first contact, mu the "
        f"reduced mass of HRP-2 ({HRP2_MASS:g} kg) and the chest's effective mass "
        f"({CHEST.effective_mass:g} kg); the share of collisions closing faster than ISO/TS 15066's "
        f"permissible transient-contact speed for the chest, F_T / sqrt(mu k) = {limit:.2f} m/s "
        "(F_T 280 N, k 25 N/mm), with its 95 % Wilson interval (docs/evaluation.md).",
        "",
    ]


def _front(out: Path, df: pd.DataFrame, preset: str) -> list[str]:
    """The speed-matched comparison (only when reference-speed baselines were evaluated)."""
    front = speed_front(df)
    if front.empty:
        return []
    path = plot_speed_front(df, out / "figures" / f"{preset}_speed_front.png")
    comparison = front_comparison(df)
    speed_note = ("" if "progress_speed" in df and df["progress_speed"].notna().all() else
                  " Some episodes lack `progress_speed` (older files): their mean CoM path speed is used.")
    lines = [
        "### Speed-matched comparison",
        "",
        "The reference-speed baselines (`<strategy>@<speed>`: the strategy with the reference velocity "
        "(speed, 0)) trace a front of collision rate against mean progress speed (progress along +x / "
        "duration, averaged over episodes)." + speed_note,
        "",
        markdown_table(front),
        "",
        f"![speed front]({os.path.relpath(path, out)})",
        "",
    ]
    if not comparison.empty:
        lines += [
            markdown_table(comparison),
            "",
            "Each policy against the reference point of nearest progress speed, paired on the same crowds "
            "(exact McNemar). *Outside the front*: significantly fewer collisions (p < 0.05) at an equal or "
            "higher speed; *inside*: significantly more at an equal or lower speed; otherwise *on the front*.",
            "",
        ]
    return lines


def _contacts(df: pd.DataFrame) -> list[str]:
    """The continue-after-contact section (only when some episodes ran through their contacts)."""
    if "after_contact" not in df or not (df["after_contact"] == "continue").any():
        return []
    stopped = int((df["after_contact"] != "continue").sum())
    return [
        "### Every contact (`--after-contact continue`)",
        "",
        markdown_table(contact_summary(df)),
        "",
        "These episodes ran the full time limit through their contacts (the people of a blind crowd "
        "walk on through the robot). A contact begins when the robot's disc enters a person's not "
        "touching it (certified search); contact time is the time touching anyone (10 ms grid); the "
        "worst closing speed is the largest closing speed along the line of centres at the beginning "
        "of any of the episode's contacts. The collision count, time and velocity above use each "
        "episode's first contact." + (f" {stopped} episode(s) of this preset stopped at their first "
                                      "contact and are not in this table." if stopped else ""),
        "",
    ]


def _retries_line(df: pd.DataFrame) -> str:
    """How often the MPC's solver safety net (its retry backend) ran, where it was recorded."""
    recorded = df[df["solver_retries"].notna()] if "solver_retries" in df else df.iloc[:0]
    missing = len(df) - len(recorded)
    if recorded.empty:
        return ("solver_retries: not recorded in these results (written before the column existed).")
    steps = int(recorded["episode_length"].sum())
    retries = int(recorded["solver_retries"].sum())
    text = (f"The solver's safety net (retry backend) ran on {retries} of {steps} steps "
            f"({100.0 * retries / steps if steps else 0.0:.2f} %)")
    return text + (f"; not recorded for {missing} older episodes." if missing else ".")


def write_report(out_dir: str | os.PathLike) -> Path:
    """Draw the figures and write ``out_dir/report.md`` from ``out_dir/episodes.csv``; its path."""
    out = Path(out_dir)
    df = load_results(out)
    lines = ["# ttd-gym evaluation report", ""]
    lines += _metadata(out, df)
    if df.empty:
        lines.append("No episode recorded yet.")
    for preset in sorted(set(df["preset"])):
        lines += _preset_section(out, df[df["preset"] == preset], preset)
    path = out / "report.md"
    path.write_text("\n".join(lines).rstrip() + "\n", encoding="utf-8")
    return path
