"""Time per MPC step (problem building + solve) for both strategies, both presets, 0/8/16 people.

Run: ``python bench/mpc_step.py [--steps 200] [--solver activeset|sequential|daqp]`` (default: the
MPC's default, ``activeset``; its kernel and the Time to Danger search are compiled or loaded
before any timing). Each case walks the robot in
closed loop (plant + controller) for ``--steps`` steps with the given number of people kept inside
the field of view (a ring of people walking with the robot, so that the count stays constant), and
prints the median and 95th percentile of the controller's step time, and the share that is the
solve itself.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from baselines.strategies import mpc_ps, mpc_ttd
from ttd_gym.config import RobotConfig, preset
from ttd_gym.robot.plant import Plant
from ttd_gym.zones import DangerZones


def zones_around(state, count: int, rng: np.random.Generator) -> DangerZones:
    if count == 0:
        return DangerZones.empty(state.time)
    angles = np.linspace(-np.pi / 2, np.pi / 2, count) + rng.normal(scale=0.05, size=count)
    dist = rng.uniform(2.2, 3.8, count)
    centres = state.com[0] + np.stack([dist * np.cos(angles), dist * np.sin(angles)], axis=1)
    velocities = np.stack([np.full(count, 0.3), rng.uniform(-0.2, 0.2, count)], axis=1)
    return DangerZones(
        state.time, centres, velocities, np.full(count, 0.65), np.full(count, 0.05), np.arange(count)
    )


def run(factory, preset_name: str, people: int, steps: int, solver: str) -> tuple[float, float, float]:
    robot, disc = RobotConfig(), preset(preset_name)
    controller = factory(solver=solver)
    controller.configure(robot, disc)
    plant = Plant(robot, disc)
    state = plant.initial_state()
    rng = np.random.default_rng(0)
    times, solves = [], []
    for _ in range(steps):
        zones = zones_around(state, people, rng)
        started = time.perf_counter()
        step = controller.step(state, zones, np.array([0.5, 0.0]))
        times.append(time.perf_counter() - started)
        solves.append(step.solve_time)
        state, _ = plant.step(state, step.cop_velocity, step.landing, step.advance)
        if not np.all(np.isfinite(state.com)):
            break
    t = np.array(times) * 1e3
    return float(np.median(t)), float(np.percentile(t, 95)), len(t)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--solver", default="activeset")
    args = parser.parse_args()
    from baselines.lexls.activeset_ import warm_up
    from ttd_gym.geometry import warm_up as warm_up_geometry

    warm_up()
    warm_up_geometry()
    print(f"{'strategy':9} {'preset':6} {'people':>6} {'median ms':>10} {'p95 ms':>8} {'steps':>6}")
    for factory in (mpc_ps, mpc_ttd):
        for preset_name in ("fine", "paper"):
            for people in (0, 8, 16):
                med, p95, n = run(factory, preset_name, people, args.steps, args.solver)
                print(f"{factory.__name__:9} {preset_name:6} {people:6d} {med:10.2f} {p95:8.2f} {n:6d}")


if __name__ == "__main__":
    main()
