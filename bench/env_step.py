"""Environment steps per second of ``ttd_gym/CrowdWalk-v0``, as a user runs it.

By default: MPC_TTD and MPC_PS, both presets, 16 people, the paper's perception errors
(0.15 m / 0.05 m/s), zero action (the plain baselines), seeded crowds; episodes end at the first
collision or at 20 s, then the next seed. For each configuration it prints steps/s, the median
and 99th percentile of one ``env.step`` (wall time), and how many steps the solver's safety net
(the retry backend) ran.

``--reference DIR`` measures a second checkout (e.g. ``git worktree add /tmp/ref 2fd9e03``) on
exactly the same episodes in the same run, interleaved: round by round, each configuration is run
once by this checkout and once by the reference, each in a fresh process (so both pay the same
machine load; the order alternates from round to round), and the table gives both, their ratio
over all rounds, and the median (and range) of the rounds' own ratios, the figure to read where
the host's speed moves between rounds. ``--solver-options JSON`` passes options
to the MPC's solver in *this* checkout only (e.g. ``'{"rescue": true}'``); ``--solver NAME`` picks
this checkout's backend and ``--reference-solver NAME`` the reference's (e.g. the same backend at
an older commit).

    python bench/env_step.py [--steps 300] [--paper-steps 40] [--rounds 2] [--reference DIR]
                             [--solver-options JSON] [--no-errors] [--crowd-model orca]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from _episodes import run_worker  # (this directory's module)

HERE = os.path.dirname(os.path.abspath(__file__))


def worker(controller: str, preset: str, steps: int, crowd_size: int, errors: bool, seed: int,
           solver_options: dict, crowd_model: str = "blind", solver: str = "") -> dict:
    """Run ``steps`` env steps in this process; per-step wall times and retry count."""
    import gymnasium as gym

    import ttd_gym  # noqa: F401  (registers the environment)

    kwargs = {"position_error": 0.15, "velocity_error": 0.05} if errors else {}
    if crowd_model != "blind":  # older checkouts have no crowd_model argument
        kwargs["crowd_model"] = crowd_model
    if solver_options or solver:
        from baselines.strategies import mpc_ps, mpc_ttd

        policy = mpc_ttd if controller == "mpc_ttd" else mpc_ps
        ctrl = policy(solver_options=solver_options, **({"solver": solver} if solver else {}))
    else:
        ctrl = controller
    # numba: compile or load the cached kernels outside the timing (whichever this checkout has:
    # the activeset solver, the MPC's default since 2026-12-17, the MPC's collision rows since
    # 2026-12-23, the merged QP's quadprog call since 2026-12-24, and the env's geometry kernels)
    import importlib

    for name in ("baselines.lexls.activeset_", "baselines.lexls._quadprog_kernel",
                 "baselines.mpc._build_kernel", "ttd_gym._entry_kernel", "ttd_gym._clearance_kernel"):
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        print(f"{name} kernel ready in {module.warm_up():.2f} s (compile on the first run, then a "
              f"cache load; not in the step times)", file=sys.stderr)
    env = gym.make("ttd_gym/CrowdWalk-v0", controller=ctrl, preset=preset, crowd_size=crowd_size, **kwargs)
    action = np.zeros(2, np.float32)
    env.reset(seed=seed)
    # the MPC step (problem building + solve) of every env step, timed around the controller's own
    # step method (bench/mpc_step.py reports these)
    mpc_times: list[float] = []
    controller = env.unwrapped.controller
    plain_step = controller.step

    def timed_step(*a, **k):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        out = plain_step(*a, **k)
        mpc_times.append(time.perf_counter() - t0)
        return out

    controller.step = timed_step
    times = []
    retries = 0
    while len(times) < steps:
        t = time.perf_counter()
        _, _, terminated, truncated, info = env.step(action)
        times.append(time.perf_counter() - t)
        last = env.unwrapped._last  # the controller's ControlStep (same attribute in older checkouts)
        # (the solve time is env.unwrapped.last_timing["solve_time"] here, info["solve_time"] before)
        retries += bool(last is not None and last.extras.get("retried", False))
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
    env.close()
    return {"times": times, "mpc": mpc_times, "retries": retries,
            "root": os.path.dirname(os.path.dirname(ttd_gym.__file__))}


def run_in(root: str, args: argparse.Namespace, controller: str, preset: str, steps: int,
           solver_options: dict, solver: str = "") -> dict:
    cmd = [sys.executable, os.path.join(HERE, "env_step.py"), "--worker", "--controller", controller,
           "--preset", preset, "--steps", str(steps), "--crowd-size", str(args.crowd_size),
           "--seed", str(args.seed), "--solver-options", json.dumps(solver_options),
           "--crowd-model", args.crowd_model]
    if solver:
        cmd += ["--solver", solver]
    if args.no_errors:
        cmd.append("--no-errors")
    return run_worker(cmd, root)


def summary(times: list[float], retries: int) -> tuple[float, float, float, int]:
    t = np.asarray(times)
    return len(t) / t.sum(), 1e3 * float(np.median(t)), 1e3 * float(np.percentile(t, 99)), retries


def main(measure: str = "env") -> None:
    """``measure``: ``"env"`` (one ``env.step``) or ``"mpc"`` (the controller's step within it)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=300, help="steps per configuration and round (fine)")
    parser.add_argument("--paper-steps", type=int, default=40, help="steps per configuration and round (paper)")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--crowd-size", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-errors", action="store_true", help="exact perception (not what users run)")
    parser.add_argument("--reference", default=None, help="a checkout to compare against, interleaved")
    parser.add_argument("--solver-options", default="{}", help="JSON options of this checkout's MPC solver")
    parser.add_argument("--solver", default="", help="this checkout's MPC solver backend (default: the controller's)")
    parser.add_argument("--reference-solver", default="",
                        help="the reference checkout's MPC solver backend (default: its controller's)")
    parser.add_argument("--controllers", default="mpc_ttd,mpc_ps")
    parser.add_argument("--crowd-model", default="blind", help="blind (default), orca or social_force")
    parser.add_argument("--presets", default="fine,paper")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--controller", default="mpc_ttd", help=argparse.SUPPRESS)
    parser.add_argument("--preset", default="fine", help=argparse.SUPPRESS)
    args = parser.parse_args()
    options = json.loads(args.solver_options)
    if args.worker:
        print(json.dumps(worker(args.controller, args.preset, args.steps, args.crowd_size,
                                not args.no_errors, args.seed, options, args.crowd_model, args.solver)))
        return
    here = os.path.dirname(HERE)
    configs = [(c, p) for c in args.controllers.split(",") for p in args.presets.split(",")]
    results: dict = {}
    for round_ in range(args.rounds):
        for controller, preset in configs:
            steps = args.steps if preset == "fine" else args.paper_steps
            pair = [("this", here, options, args.solver),
                    ("reference", args.reference, {}, args.reference_solver)]
            # the order alternates from round to round, so that a host slowing down during a
            # round does not always fall on the same checkout
            for label, root, opts, solver in (pair if round_ % 2 == 0 else pair[::-1]):
                if root is None:
                    continue
                r = run_in(root, args, controller, preset, steps, opts, solver)
                acc = results.setdefault((controller, preset, label), {"times": [], "retries": 0, "rates": []})
                times = r["times"] if measure == "env" else r["mpc"]
                acc["times"] += times
                acc["retries"] += r["retries"]
                acc["rates"].append(len(times) / float(np.sum(times)))
    errors = "no perception errors" if args.no_errors else "perception errors 0.15 m / 0.05 m/s"
    what = "env.step" if measure == "env" else "MPC step (build + solve) inside env.step; steps/s = 1 / its mean"
    print(f"{what}: CrowdWalk-v0, zero action, {args.crowd_size} people ({args.crowd_model}), {errors}, {args.rounds} rounds"
          + (f"; options {options}" if options else "") + (f"; solver {args.solver}" if args.solver else "")
          + (f"; reference solver {args.reference_solver}" if args.reference_solver else ""))
    head = f"{'controller':<8} {'preset':<6} {'checkout':<10} {'steps/s':>8} {'p50 ms':>7} {'p99 ms':>8} {'retries':>12}"
    if args.reference:
        head += f" {'speed-up':>9} {'per round: median (min-max)':>28}"
    print(head)
    print("-" * len(head))
    for controller, preset in configs:
        base = None
        for label in ("this", "reference"):
            if (controller, preset, label) not in results:
                continue
            r = results[(controller, preset, label)]
            sps, p50, p99, retries = summary(r["times"], r["retries"])
            line = (f"{controller:<8} {preset:<6} {label:<10} {sps:>8.1f} {p50:>7.2f} {p99:>8.1f} "
                    f"{retries:>5d}/{len(r['times']):<6d}")
            if label == "this":
                base = sps
                base_rates = np.asarray(r["rates"])
            elif base is not None:
                # the ratio of each round's pair of runs: its median is less sensitive than the
                # pooled ratio to the host's speed moving between rounds
                per = base_rates / np.asarray(r["rates"])
                line += (f" {base / sps:>8.2f}x {np.median(per):>11.2f}x "
                         f"({per.min():.2f}-{per.max():.2f})")
            print(line)


if __name__ == "__main__":
    main()
