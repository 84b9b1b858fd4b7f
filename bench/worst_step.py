"""The slowest single env step at the extremes of the accepted inputs (issue: no step may hang).

For each controller and preset, episodes of the largest packable crowd are run with the largest
accepted perception errors (``ttd_gym.config.MAX_POSITION_ERROR``, ``MAX_VELOCITY_ERROR``), the
largest observation (``MAX_OBSERVED_ZONES``) and random actions; it prints the median and the
largest time of one step, of its certified TTD search, and of the MPC's solve (build + solve,
the solver's retry included), so that a slow step can be attributed.

    python bench/worst_step.py [--episodes 3] [--crowd-size 40]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import baselines.mpc.controller as controller_module
import ttd_gym  # noqa: F401  (registers the environment)
from ttd_gym.config import MAX_POSITION_ERROR, MAX_VELOCITY_ERROR
from ttd_gym.envs.crowd_walk import MAX_OBSERVED_ZONES


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--crowd-size", type=int, default=40)
    args = parser.parse_args()
    ttd_times: list[float] = []
    original = controller_module.MPCController._ttd

    def timed(self, state, zones):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        out = original(self, state, zones)
        ttd_times.append(time.perf_counter() - t)
        return out

    controller_module.MPCController._ttd = timed
    print(f"crowd {args.crowd_size}, position_error {MAX_POSITION_ERROR} m, velocity_error "
          f"{MAX_VELOCITY_ERROR} m/s, observed_zones {MAX_OBSERVED_ZONES}, random actions")
    print(f"{'controller':8} {'preset':6} {'steps':>6} {'step p50':>9} {'step max':>9} {'TTD max':>8} "
          f"{'solve max':>10} {'retried':>8}  [ms]")
    for controller in ("mpc_ttd", "mpc_ps"):
        for preset in ("fine", "paper"):
            env = gym.make("ttd_gym/CrowdWalk-v0", controller=controller, preset=preset,
                           crowd_size=args.crowd_size, position_error=MAX_POSITION_ERROR,
                           velocity_error=MAX_VELOCITY_ERROR, observed_zones=MAX_OBSERVED_ZONES)
            env.action_space.seed(0)
            ttd_times.clear()
            steps, solves, retried = [], [], 0
            for seed in range(args.episodes):
                env.reset(seed=seed)
                for _ in range(200 if preset == "fine" else 20):
                    t = time.perf_counter()
                    _, _, terminated, truncated, info = env.step(env.action_space.sample())
                    steps.append(time.perf_counter() - t)
                    solves.append(float(env.unwrapped.last_timing["solve_time"]))
                    retried += bool(info["solver_retried"])
                    if terminated or truncated:
                        break
            env.close()
            s = 1e3 * np.asarray(steps)
            print(f"{controller:8} {preset:6} {len(s):6d} {np.median(s):9.2f} {s.max():9.1f} "
                  f"{1e3 * max(ttd_times, default=0.0):8.1f} {1e3 * max(solves):10.1f} {retried:8d}")


if __name__ == "__main__":
    main()
