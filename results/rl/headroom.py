"""How much a reference-velocity layer could change, crowd by crowd: ``python results/rl/headroom.py RUN``.

A learned layer on top of MPC_TTD only chooses the MPC's reference velocity
(``v_ref = (0.5, 0) + 0.3 clip(a, -1, 1)`` m/s). This script runs MPC_TTD with each of the nine
constant actions ``a`` in ``{-1, 0, 1}^2`` (forward reference 0.2 / 0.5 / 0.8 m/s, lateral
-0.3 / 0 / 0.3 m/s; ``a = (0, 0)`` is MPC_TTD itself) on the run's validation crowds (seeds
``agents.seeds.validation_seeds``, crowd ``i`` on condition ``i % 36``: never a held-out crowd) and
writes one row per (action, crowd) to ``RUN/headroom.csv``. It prints:

* each constant action as a policy: its collision rate and mean progress;
* the hindsight oracle: the share of crowds on which *some* constant action avoids the collision.
  Hindsight picks the lucky alternative as well as the skilful one, so this is generous to the
  layer; a crowd on which all nine collide is one where no constant choice of the layer helps.

``--crowds N`` runs the first ``N`` validation crowds instead of the run's validation count (at
most 100: only the first 100 validation seeds are reserved from training); ``--summary`` prints
the summary of an existing ``RUN/headroom.csv`` without running anything. Deterministic (seeded
crowds, constant actions).

    python results/rl/headroom.py RUN [--crowds N] [--summary]
"""

from __future__ import annotations

import argparse
import csv
import itertools
from pathlib import Path

import numpy as np

from agents.callbacks import validation_episodes
from agents.policy import read_metadata
from agents.seeds import validation_seeds
from agents.training import condition_factories

ACTIONS = [(float(f), float(s)) for f, s in itertools.product((-1.0, 0.0, 1.0), repeat=2)]
COLUMNS = ["forward", "lateral", "crowd", "seed", "crowd_size", "position_error", "velocity_error",
           "collision", "distance", "length", "relative_speed"]


class Constant:
    """The layer that always answers ``action``."""

    def __init__(self, action: tuple[float, float]) -> None:
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return self.action, state


def run_action(action: tuple[float, float], factories: list, seeds: list[int]) -> list[dict]:
    """One episode per validation seed with the constant ``action``; a row per crowd."""
    rows = []
    episodes = validation_episodes(Constant(action), factories, seeds)
    for i, (seed, (k, _total, steps, info)) in enumerate(zip(seeds, episodes, strict=True)):
        collided = bool(info["collision"])
        rel = float(info["relative_velocity"]) if collided else float("nan")
        kw = factories[k].env_kwargs
        rows.append({"forward": action[0], "lateral": action[1], "crowd": i, "seed": seed,
                     "crowd_size": int(kw["crowd_size"]), "position_error": float(kw["position_error"]),
                     "velocity_error": float(kw["velocity_error"]), "collision": int(collided),
                     "distance": float(info["com"][0]), "length": steps, "relative_speed": rel})
    return rows


def summarise(rows: list[dict], dt: float) -> None:
    """Print each constant action's collision rate and progress, then the hindsight oracle."""
    crowds = sorted({r["crowd"] for r in rows})
    print(f"{'forward':>8} {'lateral':>8} {'collision rate':>15} {'progress m/s':>13}")
    for action in ACTIONS:
        mine = [r for r in rows if (r["forward"], r["lateral"]) == action]
        rate = np.mean([r["collision"] for r in mine])
        progress = np.mean([r["distance"] / (r["length"] * dt) for r in mine])
        print(f"{action[0]:>8.0f} {action[1]:>8.0f} {rate:>15.3f} {progress:>13.3f}")
    by_crowd = {c: [r for r in rows if r["crowd"] == c] for c in crowds}
    base = {c: next(r for r in by_crowd[c] if (r["forward"], r["lateral"]) == (0.0, 0.0)) for c in crowds}
    saved = [c for c in crowds if base[c]["collision"] and any(not r["collision"] for r in by_crowd[c])]
    all_collide = [c for c in crowds if all(r["collision"] for r in by_crowd[c])]
    print(f"crowds: {len(crowds)}; MPC_TTD (a = 0) collides on {sum(base[c]['collision'] for c in crowds)}")
    print(f"hindsight oracle over the nine constants collides on {len(all_collide)} "
          f"(some constant avoids the collision on {len(saved)} of MPC_TTD's)")
    print(f"{'people':>6} {'crowds':>6} {'MPC_TTD':>8} {'best constant':>14} {'oracle':>7}")
    for size in sorted({r["crowd_size"] for r in rows}):
        mine = [c for c in crowds if base[c]["crowd_size"] == size]
        best = min(sum(r["collision"] for r in rows if r["crowd"] in mine and (r["forward"], r["lateral"]) == a)
                   for a in ACTIONS)
        print(f"{size:>6} {len(mine):>6} {sum(base[c]['collision'] for c in mine):>8} {best:>14} "
              f"{sum(c in all_collide for c in mine):>7}")


def read_rows(path: Path) -> list[dict]:
    """The rows of a headroom.csv, typed."""
    with open(path, newline="", encoding="utf-8") as handle:
        return [{"forward": float(r["forward"]), "lateral": float(r["lateral"]), "crowd": int(r["crowd"]),
                 "seed": int(r["seed"]), "crowd_size": int(r["crowd_size"]),
                 "position_error": float(r["position_error"]), "velocity_error": float(r["velocity_error"]),
                 "collision": int(r["collision"]), "distance": float(r["distance"]),
                 "length": int(r["length"]), "relative_speed": float(r["relative_speed"])}
                for r in csv.DictReader(handle)]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a training run's directory (its model.json gives the grid)")
    parser.add_argument("--crowds", type=int, default=None, help="validation crowds to run (1-100)")
    parser.add_argument("--summary", action="store_true", help="summarise RUN/headroom.csv only")
    args = parser.parse_args(argv)
    meta = read_metadata(args.run / "model.json")
    factories = condition_factories("mpc_ttd", meta["preset"], meta.get("grid"), meta.get("env_kwargs") or {})
    env = factories[0]()
    dt = float(env.unwrapped.period)
    env.close()
    out = args.run / "headroom.csv"
    if args.summary:
        summarise(read_rows(out), dt)
        return
    crowds = int(meta["validation"]["episodes"]) if args.crowds is None else args.crowds
    if not 1 <= crowds <= 100:
        parser.error(f"--crowds must be between 1 and 100 (the validation seeds reserved from training), got {crowds}")
    seeds = validation_seeds(crowds)
    rows: list[dict] = []
    for action in ACTIONS:
        rows.extend(run_action(action, factories, seeds))
        print("done", action, flush=True)
    with open(out, "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    summarise(rows, dt)


if __name__ == "__main__":
    main()
