"""RL training timesteps per second, as ``ttd-gym train`` runs them on the grid.

PPO with the settings of ``results/rl/ppo_ttd_grid`` (MPC_TTD, ``fine``, the paper's grid, two
SubprocVecEnv workers, ``deterministic``: torch on one thread), no validation, for ``--timesteps``
timesteps in a fresh output directory. ``--reference DIR`` runs a second checkout on exactly
the same training, interleaved, each run in a fresh process: round by round, this checkout then
the reference. Prints each run's timesteps/s (from the run's ``model.json``: the training loop's
own wall time, without the interpreter's start) and, with a reference, the ratio of the medians
and whether the two checkouts trained on the same episodes (the ``monitor.csv`` rows, wall time
excepted, bit for bit).

    python bench/train_steps.py [--timesteps 8192] [--rounds 2] [--reference DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))

PPO = {"n_steps": 1024, "batch_size": 64, "n_epochs": 10, "gamma": 0.99, "gae_lambda": 0.95, "learning_rate": 0.0003}


def worker(out: str, timesteps: int) -> None:
    """One training run in this process (the checkout on ``sys.path``)."""
    import agents

    agents.train("ppo", controller="mpc_ttd", preset="fine", grid="paper", timesteps=timesteps, n_envs=2, seed=0,
                 env_kwargs={"reward_weights": {"collision": 50, "ttd": 1.0}, "controller_options": {"solver": "activeset"}},
                 algo_kwargs=PPO, eval_episodes=0,
                 checkpoint_every=10 * timesteps, deterministic=True, out=out, progress=False)


def run(checkout: str, timesteps: int, tmp: str, tag: str) -> tuple[float, list[str]]:
    """Train once with ``checkout``; (timesteps/s, monitor rows without their wall-time column)."""
    out = os.path.join(tmp, tag)
    code = (f"import sys; sys.path.insert(0, {checkout!r}); sys.path.insert(0, {HERE!r}); "
            f"import train_steps; train_steps.worker({out!r}, {timesteps})")
    env = {**os.environ, "PYTHONPATH": checkout}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=checkout)
    meta = json.loads(open(os.path.join(out, "model.json"), encoding="utf-8").read())
    with open(os.path.join(out, "monitor.csv"), encoding="utf-8") as handle:
        rows = [",".join(c for i, c in enumerate(line.rstrip("\n").split(",")) if i != 2) for line in handle][2:]
    return meta["num_timesteps"] / meta["training"]["seconds"], rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=8192)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--reference", default=None, help="a second checkout, run interleaved")
    args = parser.parse_args()
    here = os.path.dirname(HERE)
    checkouts = {"this": here} if args.reference is None else {"this": here, "reference": os.path.abspath(args.reference)}
    for path in checkouts.values():  # numba's cache of each checkout, outside the timing
        subprocess.run([sys.executable, "-c", "import baselines; baselines.warm_up()"], check=True,
                       env={**os.environ, "PYTHONPATH": path}, cwd=path)
    rates: dict[str, list[float]] = {k: [] for k in checkouts}
    monitors: dict[str, list[str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):
            for name, path in checkouts.items():
                rate, rows = run(path, args.timesteps, tmp, f"{name}{r}")
                rates[name].append(rate)
                monitors.setdefault(name, rows)
                print(f"round {r}: {name:9} {rate:7.1f} timesteps/s ({len(rows)} episodes)", flush=True)
    for name, values in rates.items():
        print(f"{name:9} median {np.median(values):7.1f} timesteps/s over {len(values)} runs of {args.timesteps}")
    if args.reference is not None:
        print(f"ratio this / reference: {np.median(rates['this']) / np.median(rates['reference']):.2f}x; "
              f"same episodes: {monitors['this'] == monitors['reference']}")


if __name__ == "__main__":
    main()
