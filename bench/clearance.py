"""Time per call of the clearance metric, old (sampled) vs new (exact), on real env trajectories.

Runs ``ttd_gym/CrowdWalk-v0`` (``--preset``, ``--crowd-size`` people, the paper's perception errors,
MPC_TTD by default), records the ``(interval, people)`` of every step the world measures, then times
``clearance_motion`` of this checkout (exact, and ``tol=None``: the sampled minimum alone) and, with
``--reference REF``, the function as it is in git revision ``REF`` (default ``main``), loaded from
``git show REF:ttd_gym/geometry.py``. Prints the median and p99 time per call and the largest
difference of the values (reference minus exact: the sampling overestimate).

    python bench/clearance.py [--steps 400] [--preset fine] [--crowd-size 16] [--reference main]
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import time
import types

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def record(steps: int, preset: str, crowd_size: int, controller: str, crowd_model: str) -> list[tuple]:
    """Run episodes (seeds 0, 1, ...) and collect the arguments of every clearance call."""
    import gymnasium as gym

    import ttd_gym  # noqa: F401  (registers the environment)
    import ttd_gym.world as world

    calls: list[tuple] = []
    original = world.clearance_motion

    def recorder(interval, people, radius, *args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append((interval, people, radius))
        return original(interval, people, radius, *args, **kwargs)

    world.clearance_motion = recorder
    try:
        kwargs = {"position_error": 0.15, "velocity_error": 0.05, "crowd_model": crowd_model}
        env = gym.make("ttd_gym/CrowdWalk-v0", controller=controller, preset=preset, crowd_size=crowd_size, **kwargs)
        seed = 0
        action = np.zeros(2, np.float32)
        while len(calls) < steps:
            env.reset(seed=seed)
            done = False
            while not done and len(calls) < steps:
                _, _, terminated, truncated, _ = env.step(action)
                done = terminated or truncated
            seed += 1
    finally:
        world.clearance_motion = original
    return calls


def load_reference(ref: str) -> types.ModuleType:
    """``ttd_gym/geometry.py`` as it is in git revision ``ref``, as a module."""
    source = subprocess.run(["git", "show", f"{ref}:ttd_gym/geometry.py"], cwd=ROOT, capture_output=True,
                            text=True, check=True).stdout
    spec = importlib.util.spec_from_loader(f"geometry_{ref}", loader=None)
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules[module.__name__] = module  # dataclasses look their module up
    exec(compile(source, f"{ref}:ttd_gym/geometry.py", "exec"), module.__dict__)
    return module


def timed(fn, calls: list[tuple], repeat: int) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """Per-call wall times (best of ``repeat`` per call) and the values."""
    times = np.empty(len(calls))
    values = np.empty(len(calls))
    for i, args in enumerate(calls):
        best = np.inf
        for _ in range(repeat):
            t = time.perf_counter()
            values[i] = fn(*args)
            best = min(best, time.perf_counter() - t)
        times[i] = best
    return times, values


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--preset", default="fine", choices=["fine", "paper"])
    parser.add_argument("--crowd-size", type=int, default=16)
    parser.add_argument("--controller", default="mpc_ttd")
    parser.add_argument("--crowd-model", default="blind")
    parser.add_argument("--repeat", type=int, default=3, help="timings per call (the best is kept)")
    parser.add_argument("--reference", default="main", help="git revision of the old function ('' to skip)")
    parser.add_argument("--dense-check", type=int, default=0, metavar="N",
                        help="also compare the first N calls with 1e-5 s dense sampling (boundaries included)")
    args = parser.parse_args()
    sys.path.insert(0, ROOT)
    from ttd_gym.geometry import clearance_motion

    reference = load_reference(args.reference) if args.reference else None
    calls = record(args.steps, args.preset, args.crowd_size, args.controller, args.crowd_model)
    variants = {"exact (this checkout)": clearance_motion,
                "sampled, tol=None (this checkout)": lambda i, p, r: clearance_motion(i, p, r, tol=None)}
    if reference is not None:
        variants[f"sampled ({args.reference})"] = reference.clearance_motion
    print(f"{len(calls)} calls: {args.preset}, {args.crowd_size} people, {args.controller}, {args.crowd_model}")
    results = {}
    for name, fn in variants.items():
        fn(*calls[0])  # warm up
        results[name] = timed(fn, calls, args.repeat)
        t = results[name][0] * 1e3
        print(f"{name:36} median {np.median(t):.3f} ms  p99 {np.percentile(t, 99):.3f} ms  max {np.max(t):.3f} ms")
    exact = results["exact (this checkout)"][1]
    finite = np.isfinite(exact)
    for name, (_, values) in results.items():
        if name.startswith("exact"):
            continue
        diff = values[finite] - exact[finite]
        print(f"{name} minus exact [m]: min {np.min(diff):.3g}, median {np.median(diff):.3g}, max {np.max(diff):.3g}")
    if args.dense_check:
        gaps = []
        for (interval, people, radius), value in zip(calls[: args.dense_check], exact[: args.dense_check], strict=True):
            t = np.union1d(np.arange(people.start, people.end, 1e-5), people.times)
            t = t[t <= people.end]
            d = np.linalg.norm(people.positions_at(t) - interval.position(t)[:, None, :], axis=2)
            if d.size:
                gaps.append(value - (float(np.min(d)) - radius - people.radius))
        gaps = np.array(gaps)
        print(f"exact minus dense (1e-5 s) over {gaps.size} calls [m]: min {np.min(gaps):.3g}, max {np.max(gaps):.3g}"
              " (dense sampling is never below the truth)")


if __name__ == "__main__":
    main()
