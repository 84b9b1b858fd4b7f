"""The first compile of a fresh installation: numba's compile of every kernel, from an empty cache.

Each measurement is a fresh process with its own empty ``NUMBA_CACHE_DIR``, timing
``baselines.warm_up()`` (every kernel in one process) and ``baselines.warm_up(parallel=True)``
(the harness's: the solver in a second process while this one compiles the rest). With
``--reference DIR`` (a ``git worktree`` of an older commit) the reference is measured in the same
run, interleaved round by round (the order alternates), so both pay the same machine load; prints
each round's seconds and the medians.

``--functions`` instead compiles every kernel once in this checkout, with numba's
``Dispatcher.compile`` timed, and prints the kernel functions by compile time with how many
distinct signatures each was compiled for (more than one: numba compiled the same function twice,
e.g. once for a literal integer argument and once for ``int64``).

    python bench/first_compile.py [--rounds 2] [--reference DIR] [--mode both|serial|parallel]
    python bench/first_compile.py --functions
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile

from _episodes import run_worker  # (this directory's module)

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

_TIMED = """
import json, os, time
t0 = time.perf_counter()
import baselines
seconds = baselines.warm_up(parallel={parallel})
root = os.path.dirname(os.path.dirname(os.path.abspath(baselines.__file__)))
print(json.dumps({{"warm_up": seconds, "with_import": time.perf_counter() - t0, "root": root}}))
"""

_FUNCTIONS = """
import json, os, time
from numba.core import dispatcher
original = dispatcher.Dispatcher.compile
records = []
def timed(self, sig):
    t0 = time.perf_counter()
    try:
        return original(self, sig)
    finally:
        module = self.py_func.__module__
        if module.startswith(("baselines", "ttd_gym")):
            records.append((module + "." + self.py_func.__name__, str(sig), time.perf_counter() - t0))
dispatcher.Dispatcher.compile = timed
import baselines
total = baselines.warm_up()
root = os.path.dirname(os.path.dirname(os.path.abspath(baselines.__file__)))
print(json.dumps({"total": total, "records": records, "root": root}))
"""


def _run(checkout: str, code: str) -> dict:
    """``code`` in a fresh process on ``checkout`` with its own empty numba cache."""
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        return run_worker([sys.executable, "-c", code], checkout, {"NUMBA_CACHE_DIR": cache})


def functions() -> None:
    result = _run(ROOT, _FUNCTIONS)
    by_name: dict[str, dict[str, float]] = {}
    for name, sig, seconds in result["records"]:
        by_name.setdefault(name, {})
        by_name[name][sig] = by_name[name].get(sig, 0.0) + seconds
    print(f"every kernel compiled in one process: {result['total']:.1f} s")
    print("kernel function (time includes its callees' first compiles)       signatures  seconds")
    for name, sigs in sorted(by_name.items(), key=lambda kv: -sum(kv[1].values())):
        print(f"  {name:66s} {len(sigs):4d}  {sum(sigs.values()):7.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--reference", default=None, help="another checkout, measured interleaved")
    parser.add_argument("--mode", default="both", choices=("both", "serial", "parallel"))
    parser.add_argument("--functions", action="store_true",
                        help="per-function compile times and signature counts in this checkout")
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error(f"--rounds must be >= 1, got {args.rounds}")
    if args.reference is not None and not os.path.isdir(os.path.join(args.reference, "baselines")):
        parser.error(f"--reference {args.reference!r} is not a checkout of this project (no baselines/)")
    if args.functions:
        functions()
        return
    checkouts = [("this", ROOT)] + ([("reference", os.path.abspath(args.reference))] if args.reference else [])
    modes = {"both": (False, True), "serial": (False,), "parallel": (True,)}[args.mode]
    times: dict[tuple[str, bool], list[float]] = {}
    for r in range(args.rounds):
        order = checkouts if r % 2 == 0 else checkouts[::-1]
        for parallel in modes:
            for label, path in order:
                seconds = _run(path, _TIMED.format(parallel=parallel))["warm_up"]
                times.setdefault((label, parallel), []).append(seconds)
                kind = "warm_up(parallel=True)" if parallel else "warm_up()"
                print(f"round {r + 1}: {label:9s} {kind:23s} {seconds:6.1f} s", flush=True)
    print("medians:")
    for parallel in modes:
        kind = "warm_up(parallel=True)" if parallel else "warm_up()"
        line = "  ".join(f"{label} {statistics.median(times[(label, parallel)]):.1f} s" for label, _ in checkouts)
        print(f"  {kind:23s} {line}")


if __name__ == "__main__":
    main()
