"""The plain MPC strategies on a run's validation crowds: ``python results/rl/validation_baseline.py RUN``.

A learned layer's validation curve (``evaluations.csv``: collision rate and reward on the
validation crowds, seeds ``agents.seeds.validation_seeds``, crowd ``i`` on condition ``i % 36``)
needs a reference: the same crowds run with the zero action, i.e. MPC_TTD (the controller the
layer adjusts) and MPC_PS, with the run's own reward weights. Writes
``RUN/validation_baselines.csv`` (one row per strategy, the columns of ``evaluations.csv`` without
``timesteps``) and prints it. Deterministic (seeded crowds, zero action).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from agents.callbacks import VALIDATION_COLUMNS, run_validation
from agents.policy import read_metadata
from agents.seeds import validation_seeds
from agents.training import condition_factories


class ZeroAction:
    """The plain strategy: the nominal reference velocity at every step."""

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros(2, dtype=np.float32), state


def main(run: Path) -> None:
    meta = read_metadata(run / "model.json")
    episodes = int(meta["validation"]["episodes"])
    rows = []
    for controller in ("mpc_ttd", "mpc_ps"):
        factories = condition_factories(controller, meta["preset"], meta.get("grid"), meta.get("env_kwargs") or {})
        stats = run_validation(ZeroAction(), factories, validation_seeds(episodes))
        rows.append({"strategy": controller, **stats})
        print(controller, stats, flush=True)
    with open(run / "validation_baselines.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=["strategy", *VALIDATION_COLUMNS[1:]], lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit("usage: python results/rl/validation_baseline.py RUN_DIR")
    main(Path(sys.argv[1]))
