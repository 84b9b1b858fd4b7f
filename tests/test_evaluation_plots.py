"""Figures from results where a condition's collision rate is 0 % or 100 %."""

from __future__ import annotations

import math

import pandas as pd

from evaluation.plots import plot_all
from evaluation.results import COLUMNS


def test_rates_of_0_and_100_percent_plot(tmp_path):
    rows = []
    for policy, collided in (("a", True), ("b", False)):
        for size in (8, 16):
            for k in range(27):  # 27/27: the Wilson upper bound rounds to 0.9999999999999999
                row = {name: 0.0 for name in COLUMNS}
                row.update({
                    "policy": policy, "preset": "fine", "scenario": f"z{size}-k{k}", "crowd_size": size,
                    "position_error": 0.0, "velocity_error": 0.0, "crowd_index": k, "seed": k,
                    "collided": collided, "collision_time": 7.0 if collided else math.nan,
                    "relative_velocity": 0.4 if collided else math.nan, "duration": 7.0 if collided else 20.0,
                })
                rows.append(row)
    paths = plot_all(pd.DataFrame(rows), tmp_path)
    assert all(p.exists() and p.stat().st_size > 0 for p in paths.values())
