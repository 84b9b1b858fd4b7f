"""Certify lexls backends on the committed corpus of recorded MPC problems.

For each problem of ``tests/data/lexcorpus.npz`` (``bench/record_corpus.py``) and each backend
(with options), the solution is checked level by level by
:func:`baselines.lexls.check.certify` (each level within ``1e-6`` relative + ``1e-8`` absolute of
its own optimum given the upper levels at the solution). Prints, per configuration (preset,
strategy), the failures (``SolverError``), the certified and uncertified solutions, and the
certificate's own failures; then the median and p95 solve time.

    python bench/lexcorpus.py [--backend daqp] [--options '{"rescue": true}'] [--preset fine]

``--backend mpc`` is the MPC's own path (daqp with ``--options``, the cascade with the controller's
``RETRY_OPTIONS`` where daqp fails). ``--backend active-prototype`` runs ``bench/prototypes/active_lexls.py`` (not a backend).
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict

import numpy as np

from baselines.lexls import LexError, LexProblem, solve
from baselines.lexls.check import certify
from baselines.mpc.controller import RETRY_OPTIONS


def load(path: str) -> list[tuple[LexProblem, dict]]:
    """The corpus: (problem, metadata) pairs."""
    data = np.load(path)
    out = []
    i = 0
    while f"A_{i}" in data:
        meta = json.loads(str(data[f"meta_{i}"]))
        out.append((LexProblem.from_stacked(data[f"A_{i}"], data[f"lower_{i}"], data[f"upper_{i}"],
                                            data[f"weights_{i}"], data[f"bp_{i}"], meta["levels"]), meta))
        i += 1
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--corpus", default="tests/data/lexcorpus.npz")
    parser.add_argument("--backend", default="daqp")
    parser.add_argument("--options", default="{}", help="backend options, JSON")
    parser.add_argument("--preset", default=None, help="only this preset")
    parser.add_argument("--band", type=float, default=1e-14,
                        help="the certificate's hold on the upper levels (relative)")
    parser.add_argument("--old-certificate", action="store_true",
                        help="the certificate before 2026-12-16: band 1e-12 on every upper row, "
                             "equality rows included")
    parser.add_argument("--verbose", action="store_true", help="one line per uncertified problem")
    args = parser.parse_args()
    options = json.loads(args.options)
    if args.backend == "active-prototype":  # bench/prototypes/active_lexls.py, not a backend
        import os
        import sys

        sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "prototypes"))
        import active_lexls as prototype  # noqa: F401
    table: dict = defaultdict(lambda: [0, 0, 0, 0, 0])
    times = []
    for i, (problem, meta) in enumerate(load(args.corpus)):
        if args.preset and meta["preset"] != args.preset:
            continue
        row = table[(meta["preset"], meta["strategy"])]
        row[0] += 1
        try:
            t = time.perf_counter()
            if args.backend == "active-prototype":
                sol = prototype.solve_active(problem, **{**prototype.OPTIONS, **options})
            elif args.backend == "mpc":  # what the MPC's step does: daqp, then its retry on failure
                try:
                    sol = solve(problem, backend="daqp", **options)
                except LexError:
                    sol = solve(problem, backend="cascade", **RETRY_OPTIONS)
            else:
                sol = solve(problem, backend=args.backend, **options)
            times.append(time.perf_counter() - t)
        except LexError as error:
            row[1] += 1
            if args.verbose:
                print(f"{i:4d} {meta['preset']} {meta['strategy']} failed: {str(error)[:100]}")
            continue
        cert = (certify(problem, sol.x, band=1e-12, pin_equalities=False) if args.old_certificate
                else certify(problem, sol.x, band=args.band))
        if all(c.ok for c in cert):
            row[2] += 1
            continue
        row[3] += 1
        row[4] += any(c.optimum is None for c in cert)
        if args.verbose:
            bad = [(c.name, f"{c.cost:.6g}", "?" if c.optimum is None else f"{c.optimum:.6g}")
                   for c in cert if not c.ok]
            print(f"{i:4d} {meta['preset']} {meta['strategy']} daqp={meta['daqp']}: {bad[:3]}")
    print(f"backend {args.backend} {options or ''} on {args.corpus}")
    print(f"{'preset':6} {'strategy':8} {'problems':>8} {'failed':>7} {'certified':>10} {'not cert.':>10} {'cert. err':>10}")
    for (preset, strategy), (n, failed, ok, bad, err) in sorted(table.items()):
        print(f"{preset:6} {strategy:8} {n:8d} {failed:7d} {ok:10d} {bad:10d} {err:10d}")
    t = 1e3 * np.asarray(times)
    if t.size:
        print(f"solve time: median {np.median(t):.2f} ms, p95 {np.percentile(t, 95):.2f} ms, max {t.max():.1f} ms")


if __name__ == "__main__":
    main()
