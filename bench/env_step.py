"""Environment steps per second of ``ttd_gym/CrowdWalk-v0`` for each controller and preset.

Runs zero-action episodes (the plain MPC baseline) on seeded paper crowds until ``--steps`` steps
have been taken per configuration (episodes end at the first collision or at 20 s, then reset),
and prints a table. ``--render`` also times ``render()`` in ``rgb_array`` mode.

    python bench/env_step.py [--steps 400] [--crowd-size 16] [--render]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import ttd_gym  # noqa: F401  (registers the environment)


def measure(controller: str, preset: str, steps: int, crowd_size: int, render: bool) -> dict[str, float]:
    """Steps/s of one configuration, with the share of the time spent in the controller."""
    env = gym.make(
        "ttd_gym/CrowdWalk-v0",
        controller=controller,
        preset=preset,
        crowd_size=crowd_size,
        render_mode="rgb_array" if render else None,
    )
    action = np.zeros(2, np.float32)
    seed, episodes, done_steps = 0, 0, 0
    solve = 0.0
    render_time, frames = 0.0, 0
    env.reset(seed=seed)
    start = time.perf_counter()
    while done_steps < steps:
        _, _, terminated, truncated, info = env.step(action)
        solve += float(info["solve_time"])
        done_steps += 1
        if render and done_steps % 10 == 0:
            t = time.perf_counter()
            env.render()
            render_time += time.perf_counter() - t
            frames += 1
        if terminated or truncated:
            episodes += 1
            seed += 1
            env.reset(seed=seed)
    elapsed = time.perf_counter() - start - render_time
    env.close()
    return {
        "steps_per_s": done_steps / elapsed,
        "ms_per_step": 1e3 * elapsed / done_steps,
        "solve_ms": 1e3 * solve / done_steps,
        "episodes": episodes,
        "render_ms": 1e3 * render_time / frames if frames else float("nan"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400, help="steps per configuration")
    parser.add_argument("--crowd-size", type=int, default=16)
    parser.add_argument("--render", action="store_true", help="also time rgb_array frames")
    args = parser.parse_args()
    print(f"CrowdWalk-v0, zero action, crowd {args.crowd_size}, {args.steps} steps per row")
    header = f"{'controller':<10} {'preset':<7} {'steps/s':>9} {'ms/step':>8} {'solve ms':>9} {'episodes':>9}"
    if args.render:
        header += f" {'render ms':>10}"
    print(header)
    print("-" * len(header))
    for controller in ("mpc_ttd", "mpc_ps"):
        for preset in ("fine", "paper"):
            r = measure(controller, preset, args.steps, args.crowd_size, args.render)
            line = (
                f"{controller:<10} {preset:<7} {r['steps_per_s']:>9.1f} {r['ms_per_step']:>8.2f} "
                f"{r['solve_ms']:>9.2f} {r['episodes']:>9d}"
            )
            if args.render:
                line += f" {r['render_ms']:>10.1f}"
            print(line)


if __name__ == "__main__":
    main()
