"""Evaluation of locomotion policies on the paper's protocol (§VII): scenarios, harness, metrics.

* :mod:`evaluation.scenarios`: :class:`Scenario` and :func:`paper_grid` (4 x 3 x 3 x 100 crowds);
* :mod:`evaluation.episode`: :func:`run_episode`, one policy on one scenario -> one result row;
* :mod:`evaluation.harness`: :func:`evaluate`, every (policy, scenario), parallel and resumable;
* :mod:`evaluation.results`: the ``episodes.csv`` schema and store, :func:`load_results`;
* :mod:`evaluation.metrics`: collision rate, Fig. 4/5 curves, breakdowns, McNemar, reduction;
* :mod:`evaluation.findings`: the paper's four findings as criteria with verdicts;
* :mod:`evaluation.plots`, :mod:`evaluation.report`: figures and ``report.md`` from saved results;
* :mod:`evaluation.cli`: the ``ttd-gym`` command line.

Example::

    from evaluation import evaluate, paper_grid, write_report
    df = evaluate(["mpc_ps", "mpc_ttd"], paper_grid(crowds_per_condition=2), out="results")
    write_report("results")
"""

from __future__ import annotations

from evaluation.episode import run_episode
from evaluation.harness import EpisodeError, evaluate
from evaluation.metrics import (
    by_condition,
    collision_rate,
    collision_time_curve,
    collision_velocity_curve,
    mcnemar,
    relative_reduction,
    wilson_interval,
)
from evaluation.report import write_report
from evaluation.results import COLUMNS, load_results
from evaluation.scenarios import Scenario, grid, paper_grid

__all__ = [
    "COLUMNS",
    "EpisodeError",
    "Scenario",
    "by_condition",
    "collision_rate",
    "collision_time_curve",
    "collision_velocity_curve",
    "evaluate",
    "grid",
    "load_results",
    "mcnemar",
    "paper_grid",
    "relative_reduction",
    "run_episode",
    "wilson_interval",
    "write_report",
]
