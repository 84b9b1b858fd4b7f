"""The training curve of a run directory: a small CSV and a PNG from its saved records.

Reads only saved files (``monitor.csv`` and ``evaluations.csv`` written by :func:`agents.train`).
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from agents.errors import ModelLoadError

__all__ = ["training_curve", "write_training_curve"]


def training_curve(run_dir: str | os.PathLike, window: int = 50) -> pd.DataFrame:
    """One row per training episode: ``timesteps`` (cumulated lengths), ``reward``, ``length``,
    ``collision``, ``mean_speed`` [m/s] (forward CoM displacement / time, when the record has it)
    and their moving averages over ``window`` episodes (``*_avg``)."""
    path = Path(run_dir) / "monitor.csv"
    if not path.is_file():
        raise ModelLoadError(f"no training record at {os.fspath(path)!r}")
    monitor = pd.read_csv(path, skiprows=1)
    curve = pd.DataFrame(
        {
            "timesteps": monitor["l"].cumsum(),
            "reward": monitor["r"],
            "length": monitor["l"],
            "collision": monitor["collision"].astype(float),
        }
    )
    columns = ["reward", "length", "collision"]
    if "mean_speed" in monitor:
        curve["mean_speed"] = monitor["mean_speed"].astype(float)
        columns.append("mean_speed")
    rolling = curve[columns].rolling(window, min_periods=1).mean()
    return curve.join(rolling.add_suffix("_avg"))


def write_training_curve(run_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None, window: int = 50) -> tuple[Path, Path]:
    """Write ``training_curve.csv`` and ``training_curve.png`` (to ``out_dir``, default the run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    run = Path(run_dir)
    target = Path(out_dir) if out_dir is not None else run
    target.mkdir(parents=True, exist_ok=True)
    curve = training_curve(run, window)
    csv_path, png_path = target / "training_curve.csv", target / "training_curve.png"
    curve.to_csv(csv_path, index=False, float_format="%.6g")
    speed = "mean_speed" in curve
    fig, axes = plt.subplots(3 if speed else 2, 1, figsize=(7, 7 if speed else 5), sharex=True)
    top, bottom = axes[0], axes[1]
    top.plot(curve["timesteps"], curve["reward"], ".", alpha=0.2, label="episode")
    top.plot(curve["timesteps"], curve["reward_avg"], label=f"mean of {window}")
    bottom.plot(curve["timesteps"], curve["collision_avg"], label=f"collision rate ({window} episodes)")
    validation = run / "evaluations.csv"
    if validation.is_file():
        val = pd.read_csv(validation)
        if len(val):
            top.plot(val["timesteps"], val["mean_reward"], "o-", label="validation crowds")
            bottom.plot(val["timesteps"], val["collision_rate"], "o-", label="validation crowds")
    baselines = run / "validation_baselines.csv"  # results/rl/validation_baseline.py: zero action
    if baselines.is_file():
        for (_, row), style in zip(pd.read_csv(baselines).iterrows(), (":", "--", "-.")):
            bottom.axhline(row["collision_rate"], linestyle=style, color="gray", label=f"{row['strategy']} on the validation crowds")
    top.set_ylabel("episode reward")
    bottom.set_ylabel("collision rate")
    if speed:
        axes[2].plot(curve["timesteps"], curve["mean_speed_avg"], label=f"mean speed ({window} episodes)")
        axes[2].set_ylabel("forward speed [m/s]")
        axes[2].legend(fontsize=8)
    axes[-1].set_xlabel("timesteps")
    top.legend(fontsize=8)
    bottom.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png_path, dpi=90)
    plt.close(fig)
    return csv_path, png_path
