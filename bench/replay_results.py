"""Re-run committed result rows with the current code and compare them field by field.

Picks ``--count`` rows of ``DIR/episodes.csv`` (spread over the file, both policies, every
condition; optionally only rows with perception errors), re-runs each scenario, and prints how
many rows are bit-identical on every deterministic column (all but ``wall_time`` and the
``settings`` key). A code change that claims not to alter results must print all rows identical.

    python bench/replay_results.py [--dir results/fine] [--count 24] [--errors-only] [--solver NAME]
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pandas as pd

from evaluation.episode import run_episode
from evaluation.scenarios import Scenario

SKIP = {"wall_time", "settings"}


def same(a: object, b: object) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        fa, fb = float(a), float(b)  # type: ignore[arg-type]
        return (math.isnan(fa) and math.isnan(fb)) or fa == fb
    return str(a) == str(b)


def _recorded_solver(directory: str) -> str:
    """The MPC solver recorded in ``directory/run.json``'s settings (one for every policy), or
    ``"daqp"`` when none is recorded (results from before the solver was recorded)."""
    try:
        with open(f"{directory}/run.json", encoding="utf-8") as fh:
            settings = json.load(fh).get("settings") or {}
    except FileNotFoundError:
        return "daqp"
    solvers = {str((s.get("env_kwargs") or {}).get("solver")) for s in settings.values()} - {"None"}
    if len(solvers) > 1:
        raise SystemExit(f"{directory}/run.json records several solvers {sorted(solvers)}: give --solver")
    return solvers.pop() if solvers else "daqp"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dir", default="results/fine")
    parser.add_argument("--count", type=int, default=24)
    parser.add_argument("--errors-only", action="store_true")
    parser.add_argument("--solver", default=None,
                        help="the MPC's solver the rows were made with (default: the one DIR/run.json "
                             "records, else daqp, the solver of every result committed before "
                             "2026-12-16)")
    parser.add_argument("--max-length", type=int, default=None, help="only rows with episode_length <= this")
    args = parser.parse_args()
    if args.solver is None:
        args.solver = _recorded_solver(args.dir)
        print(f"solver: {args.solver} (recorded in {args.dir}/run.json)", flush=True)
    df = pd.read_csv(f"{args.dir}/episodes.csv")
    if args.errors_only:
        df = df[(df.position_error > 0) | (df.velocity_error > 0)]
    if args.max_length:
        df = df[df.episode_length <= args.max_length]
    picks = df.iloc[np.linspace(0, len(df) - 1, min(args.count, len(df))).astype(int)]
    identical = 0
    for _, row in picks.iterrows():
        scenario = Scenario(int(row.crowd_size), float(row.position_error), float(row.velocity_error),
                            int(row.crowd_index), int(row.seed))
        new = run_episode(row.policy, scenario, preset=row.preset,
                          env_kwargs={"controller_options": {"solver": args.solver}})
        diff = [c for c in df.columns if c not in SKIP and c in new and not same(row[c], new[c])]
        identical += not diff
        status = "identical" if not diff else "DIFFERS in " + ", ".join(
            f"{c} ({row[c]!r} -> {new[c]!r})" for c in diff[:3])
        print(f"{row.policy:8} {row.scenario}: {status}", flush=True)
    print(f"{identical} of {len(picks)} rows bit-identical")


if __name__ == "__main__":
    main()
