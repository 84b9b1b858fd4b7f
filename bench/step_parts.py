"""Where one ``CrowdWalk-v0`` step's wall time goes, part by part, as a user runs it.

Runs ``--steps`` env steps (16 people, the paper's perception errors 0.15 m / 0.05 m/s, zero
action, seeded crowds, the next seed after each episode) of one controller and preset in this
process, with ``time.perf_counter`` around each part: the world's step, the controller's step and
inside it the build, the solve (and inside that the merged QP's attempt, its compiled call and
``make_solution``), the warm start, ``decode`` and the Time to Danger; the plant, the crowd, the
clearance and first contact, perception; the env's observation, info and rewards. Prints ms per
env step for each (the parts nest: a part's time includes its callees'; each wrapper adds ~0.3 us
a call). The compiled kernels are loaded (or compiled) before timing.

    python bench/step_parts.py [--controller mpc_ttd] [--preset fine] [--steps 2000]
"""

from __future__ import annotations

import argparse
import importlib
import time
from collections.abc import Callable
from typing import Any

import numpy as np

KERNELS = ("baselines.lexls.activeset_", "baselines.lexls._quadprog_kernel", "baselines.mpc._build_kernel",
           "ttd_gym._entry_kernel", "ttd_gym._clearance_kernel")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="mpc_ttd", choices=("mpc_ttd", "mpc_ps"))
    parser.add_argument("--preset", default="fine", choices=("fine", "paper"))
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    import gymnasium as gym

    import ttd_gym  # noqa: F401  (registers the environment)
    from baselines.lexls import activeset_, sequential_
    from baselines.mpc import controller as controller_module
    from ttd_gym import world as world_module

    for name in KERNELS:
        try:
            importlib.import_module(name).warm_up()
        except ImportError:
            continue
    env = gym.make("ttd_gym/CrowdWalk-v0", controller=args.controller, preset=args.preset, crowd_size=16,
                   position_error=0.15, velocity_error=0.05)
    seed = args.seed
    env.reset(seed=seed)
    u = env.unwrapped
    spent: dict[str, float] = {}

    def timed(owner: Any, attr: str, label: str) -> None:
        inner: Callable[..., Any] = getattr(owner, attr)

        def wrapper(*a: Any, **k: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return inner(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t0

        setattr(owner, attr, wrapper)

    ctrl = u.controller
    # (instance attributes of the controller, the env and the model; module functions where they
    # are called: never the model's building methods, whose replacement would take the MPC's
    # build off its compiled path, MPCModel.stacked_problem)
    timed(u.world, "step", "world step")
    timed(ctrl, "step", "  controller step")
    timed(ctrl, "build", "    build")
    timed(controller_module, "solve", "    solve")
    timed(sequential_, "merged_attempt", "      merged QP attempt")
    if hasattr(sequential_, "_compiled_quadprog"):
        kernel = sequential_._compiled_quadprog()
        if kernel is not None:
            timed(kernel[0], "merged_qp", "        its compiled call")
    timed(activeset_, "make_solution", "      make_solution")
    timed(ctrl, "_activeset_start", "    warm start")
    timed(ctrl, "_ttd", "    Time to Danger")
    timed(u.world.plant, "step", "  plant")
    timed(u.world.crowd_model, "advance", "  crowd")
    timed(world_module, "contact_and_clearance_motion", "  clearance and first contact")
    timed(world_module, "perceive_people", "  perception")
    timed(u, "_observation", "observation")
    timed(u, "_info", "info")
    timed(u, "_rewards", "rewards")
    timed(ctrl.model, "decode", "    decode")  # (not one of the build's methods)
    action = np.zeros(2, np.float32)

    def run(n: int) -> None:
        nonlocal seed
        for _ in range(n):
            _obs, _r, terminated, truncated, _info = env.step(action)
            if terminated or truncated:
                seed += 1
                env.reset(seed=seed)

    run(min(50, args.steps))  # the first steps of an episode (and any first-use cost) untimed
    spent.clear()
    t0 = time.perf_counter()
    run(args.steps)
    wall = time.perf_counter() - t0
    print(f"{args.controller} {args.preset}: {args.steps} env steps, {args.steps / wall:.1f} steps/s, "
          f"{1e3 * wall / args.steps:.3f} ms a step (with the timers)")
    order = ["world step", "  controller step", "    build", "    solve", "      merged QP attempt",
             "        its compiled call", "      make_solution", "    warm start", "    decode",
             "    Time to Danger", "  plant", "  crowd", "  clearance and first contact", "  perception",
             "observation", "info", "rewards"]
    for label in order:
        if label in spent:
            print(f"  {label:34s} {1e3 * spent[label] / args.steps:7.3f} ms")


if __name__ == "__main__":
    main()
