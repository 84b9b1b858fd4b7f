"""Figures of the evaluation, drawn from saved results only (a DataFrame from ``episodes.csv``).

* :func:`plot_collision_time`: paper Fig. 4, cumulative % of all episodes collided by time t;
* :func:`plot_collision_velocity`: paper Fig. 5, cumulative % by relative collision velocity;
* :func:`plot_rate_by_crowd_size`, :func:`plot_rate_by_error`: collision rate per condition,
  with 95 % Wilson intervals;
* :func:`plot_speed_front`: collision rate against mean progress speed, the reference-speed
  baselines' front and every other policy (drawn by the report when there is a front).

Each function draws any number of policies, writes a PNG with matplotlib's Agg canvas (no
display, no global pyplot state) and returns the path.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from evaluation.metrics import (
    by_condition,
    collision_time_curve,
    collision_velocity_curve,
    front_comparison,
    speed_front,
)

__all__ = [
    "plot_collision_time",
    "plot_collision_velocity",
    "plot_rate_by_crowd_size",
    "plot_rate_by_error",
    "plot_speed_front",
    "plot_all",
]

_DPI = 120


def _figure(width: float = 6.4, height: float = 4.0) -> Figure:
    figure = Figure(figsize=(width, height), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def _save(figure: Figure, path: str | os.PathLike) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, format="png")
    return path


def _step_figure(curves: pd.DataFrame, xlabel: str, title: str, path: str | os.PathLike) -> Path:
    figure = _figure()
    ax = figure.add_subplot()
    for policy in curves.columns:
        ax.step(curves.index.to_numpy(), curves[policy].to_numpy(), where="post", label=policy)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("collisions [% of all episodes]")
    ax.set_title(title)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    if len(curves.columns):
        ax.legend()
    return _save(figure, path)


def plot_collision_time(df: pd.DataFrame, path: str | os.PathLike, max_time: float | None = None) -> Path:
    """Fig. 4: cumulative collision count along simulation time, % of all episodes per policy."""
    end = float(max_time if max_time is not None else max(df["duration"].max(), 1.0))
    events = np.sort(df.loc[df["collided"], "collision_time"].to_numpy(dtype=float))
    times = np.unique(np.concatenate([[0.0], events, [end]]))
    curves = collision_time_curve(df, times)
    return _step_figure(curves, "time [s]", f"Collision time ({len(df)} episodes)", path)


def plot_collision_velocity(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Fig. 5: cumulative collision count along relative collision velocity, % of all episodes."""
    events = np.sort(df.loc[df["collided"], "relative_velocity"].to_numpy(dtype=float))
    end = float(events[-1] * 1.05) if len(events) else 1.0
    velocities = np.unique(np.concatenate([[0.0], events, [end]]))
    curves = collision_velocity_curve(df, velocities)
    path = _step_figure(curves, "relative collision velocity [m/s]", "Relative collision velocity", path)
    return path


def _bars(table: pd.DataFrame, column: str, xlabel: str, ax) -> None:
    policies = list(dict.fromkeys(table.index.get_level_values("policy")))
    levels = sorted(set(table.index.get_level_values(column)))
    width = 0.8 / max(len(policies), 1)
    x = np.arange(len(levels))
    for i, policy in enumerate(policies):
        sub = table.xs(policy, level="policy").reindex(levels)
        rate = sub["rate"].to_numpy(dtype=float)
        err = np.vstack([rate - sub["ci_low"].to_numpy(dtype=float), sub["ci_high"].to_numpy(dtype=float) - rate])
        err = np.clip(err, 0.0, None)  # a 0 % or 100 % rate's interval end can round past the rate
        ax.bar(x + (i - (len(policies) - 1) / 2) * width, rate, width, yerr=err, capsize=3, label=policy)
    ax.set_xticks(x, [f"{v:g}" for v in levels])
    ax.set_xlabel(xlabel)
    ax.set_ylabel("collision rate [%]")
    ax.set_ylim(0.0, 100.0)
    ax.grid(True, axis="y", alpha=0.3)
    if policies:
        ax.legend()


def plot_rate_by_crowd_size(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Collision rate [%] per crowd size and policy, with 95 % Wilson intervals."""
    figure = _figure()
    _bars(by_condition(df, by=("crowd_size",)), "crowd_size", "crowd size Z", figure.add_subplot())
    return _save(figure, path)


def plot_rate_by_error(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Collision rate [%] per position error (left) and velocity error (right), per policy."""
    figure = _figure(width=10.0)
    left, right = figure.subplots(1, 2)
    _bars(by_condition(df, by=("position_error",)), "position_error", "position error [m]", left)
    _bars(by_condition(df, by=("velocity_error",)), "velocity_error", "velocity error [m/s]", right)
    return _save(figure, path)


def plot_all(df: pd.DataFrame, directory: str | os.PathLike, prefix: str = "") -> dict[str, Path]:
    """The four figures into ``directory`` (file names start with ``prefix``); name -> path."""
    directory = Path(directory)
    return {
        "collision_time": plot_collision_time(df, directory / f"{prefix}collision_time.png"),
        "collision_velocity": plot_collision_velocity(df, directory / f"{prefix}collision_velocity.png"),
        "rate_by_crowd_size": plot_rate_by_crowd_size(df, directory / f"{prefix}rate_by_crowd_size.png"),
        "rate_by_error": plot_rate_by_error(df, directory / f"{prefix}rate_by_error.png"),
    }


def plot_speed_front(df: pd.DataFrame, path: str | os.PathLike) -> Path:
    """Collision rate against mean progress speed: each reference-speed strategy's points joined
    (the front, with 95 % Wilson intervals), every other policy as a marker."""
    front = speed_front(df)
    others = front_comparison(df)
    figure = _figure()
    ax = figure.add_subplot()
    for strategy, points in front.groupby("strategy", sort=False):
        x = points["progress speed [m/s]"].to_numpy()
        y = points["rate [%]"].to_numpy()
        err = np.vstack([y - points["95 % low"].to_numpy(), points["95 % high"].to_numpy() - y])
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=f"{strategy} (reference speeds)")
        for speed, xi, yi in zip(points["reference speed [m/s]"], x, y, strict=True):
            ax.annotate(f"{speed:g}", (xi, yi), textcoords="offset points", xytext=(4, -10), fontsize=7)
    for policy, row in others.iterrows():
        ax.plot([row["progress speed [m/s]"]], [row["rate [%]"]], marker="*", markersize=11, linestyle="none",
                label=f"{policy} ({row['verdict']})")
    ax.set_xlabel("mean progress speed [m/s]")
    ax.set_ylabel("collisions [% of episodes]")
    ax.set_title("Collision rate against speed")
    ax.grid(True, alpha=0.3)
    if len(front) or len(others):
        ax.legend(fontsize=7)
    return _save(figure, path)
