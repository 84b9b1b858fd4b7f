"""Solve time per problem of one lexls backend on the committed corpus, against a reference.

For each problem of ``tests/data/lexcorpus.npz`` the best of ``--repeat`` solves (cold: the
corpus has no previous answer), grouped by configuration (preset, strategy): median and p95 in
ms, and the iteration count where the backend reports one. ``--reference DIR`` runs the same in a
second checkout (e.g. ``git worktree add /tmp/ref b1ef612``), ``--reference-backend`` there,
interleaved round by round, each run in a fresh process, and prints the ratio of the medians.
numba backends are compiled (or loaded from the cache) before the timing.

    python bench/corpus_times.py [--backend activeset] [--options '{"merged_first": false}']
                                 [--reference DIR] [--reference-backend sequential]
                                 [--rounds 1] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def worker(backend: str, options: dict, repeat: int, corpus: str) -> dict:
    """Best-of-``repeat`` solve times (s) per problem, with their configuration."""
    sys.path.insert(1, HERE)  # after the checkout (PYTHONPATH), for lexcorpus.load
    from lexcorpus import load

    import baselines
    from baselines.lexls import solve

    print(f"baselines from {os.path.dirname(baselines.__file__)}", file=sys.stderr)

    if backend == "activeset":
        from baselines.lexls.activeset_ import warm_up

        warm_up()
    out = {"config": [], "time": [], "iterations": []}
    for problem, meta in load(corpus):
        best = np.inf
        for _ in range(repeat):
            t = time.perf_counter()
            sol = solve(problem, backend=backend, **options)
            best = min(best, time.perf_counter() - t)
        out["config"].append(f"{meta['preset']} {meta['strategy']}")
        out["time"].append(best)
        out["iterations"].append(int(sol.iterations))
    return out


def run_in(root: str, backend: str, options: dict, repeat: int, corpus: str) -> dict:
    # this script, run with the checkout first on the path (older checkouts lack it)
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--backend", backend,
           "--options", json.dumps(options), "--repeat", str(repeat), "--corpus", os.path.abspath(corpus)]
    env = dict(os.environ, PYTHONPATH=root)
    done = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"{root}: {done.stderr[-2000:]}")
    where = os.path.join(os.path.abspath(root), "baselines")
    if f"baselines from {where}" not in done.stderr:  # the checkout's code, not this one's
        raise SystemExit(f"{root}: the worker imported another checkout's code: {done.stderr[-500:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", default="activeset")
    parser.add_argument("--options", default="{}", help="this checkout's backend options, JSON")
    parser.add_argument("--reference", default=None, help="a checkout to compare against, interleaved")
    parser.add_argument("--reference-backend", default=None, help="the reference's backend (default: --backend)")
    parser.add_argument("--reference-options", default=None, help="the reference's options (default: --options)")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--repeat", type=int, default=3, help="solves per problem; the best counts")
    parser.add_argument("--corpus", default=os.path.join(os.path.dirname(HERE), "tests", "data", "lexcorpus.npz"))
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    options = json.loads(args.options)
    if args.repeat < 1 or args.rounds < 1:
        raise SystemExit(f"--repeat {args.repeat} and --rounds {args.rounds} must be >= 1")
    if args.worker:
        print(json.dumps(worker(args.backend, options, args.repeat, args.corpus)))
        return
    ref_backend = args.reference_backend or args.backend
    ref_options = json.loads(args.reference_options) if args.reference_options is not None else options
    runs = [("this", os.path.dirname(HERE), args.backend, options)]
    if args.reference:
        runs.append(("reference", args.reference, ref_backend, ref_options))
    best: dict = {}
    for _ in range(args.rounds):
        for label, root, backend, opts in runs:
            r = run_in(root, backend, opts, args.repeat, args.corpus)
            prev = best.get(label)
            if prev is not None:  # the best over rounds, problem by problem
                r["time"] = list(np.minimum(prev["time"], r["time"]))
            best[label] = r
    print(f"corpus {args.corpus}: best of {args.repeat} solves x {args.rounds} rounds per problem; "
          f"this: {args.backend} {options or ''}"
          + (f"; reference {args.reference}: {ref_backend} {ref_options or ''}" if args.reference else ""))
    head = f"{'configuration':<15} {'problems':>8} {'this ms p50 (p95)':>19} {'iters p50':>9}"
    if args.reference:
        head += f" {'reference ms p50 (p95)':>23} {'iters p50':>9} {'ratio':>7}"
    print(head)
    print("-" * len(head))
    this = best["this"]
    for config in sorted(set(this["config"])):
        idx = [i for i, c in enumerate(this["config"]) if c == config]
        t = 1e3 * np.asarray(this["time"])[idx]
        it = np.asarray(this["iterations"])[idx]
        line = (f"{config:<15} {len(idx):>8d} {np.median(t):>10.2f} ({np.percentile(t, 95):6.1f}) "
                f"{np.median(it):>9.0f}")
        if args.reference:
            ref = best["reference"]
            tr = 1e3 * np.asarray(ref["time"])[idx]
            itr = np.asarray(ref["iterations"])[idx]
            line += (f" {np.median(tr):>14.2f} ({np.percentile(tr, 95):6.1f}) {np.median(itr):>9.0f} "
                     f"{np.median(tr) / np.median(t):>6.2f}x")
        print(line)


if __name__ == "__main__":
    main()
