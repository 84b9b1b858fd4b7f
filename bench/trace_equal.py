"""Step-by-step bit-identity of ``CrowdWalk-v0`` between this checkout and a reference checkout.

Runs the same seeded episodes in two fresh processes, one with ``PYTHONPATH=<reference>`` and one
with this checkout, records every reset's and step's observation, reward, ``terminated``,
``truncated`` and every ``info`` value, and compares them exactly: arrays by dtype, shape and bytes
(so NaN equals NaN with the same bits, and ``0.0`` differs from ``-0.0``), floats by their bits,
everything else by ``==``. Prints the number of steps compared and of mismatches; exits 1 on any
mismatch. A change that claims not to alter results must print 0 mismatches.

Covered by default: the ``fine`` preset with MPC_TTD and MPC_PS, 8/16/32 people, with and without
perception errors, zero and seeded random actions, ``continue_after_collision``; a short ``paper``
run; the ``orca`` and ``social_force`` crowd models. Episodes run until each configuration's step
budget is spent, the next seed starting whenever one ends.

    python bench/trace_equal.py --reference /work/ref [--scale 1.0] [--only fine]
"""

from __future__ import annotations

import argparse
import os
import pickle
import struct
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

# (label, gym.make kwargs, steps, first seed, random actions)
_ERRORS = {"position_error": 0.15, "velocity_error": 0.05}
CONFIGS: list[tuple[str, dict[str, Any], int, int, bool]] = [
    ("fine ttd 8 err", {"controller": "mpc_ttd", "crowd_size": 8, **_ERRORS}, 150, 100, False),
    ("fine ttd 16", {"controller": "mpc_ttd", "crowd_size": 16}, 150, 200, False),
    ("fine ttd 16 err", {"controller": "mpc_ttd", "crowd_size": 16, **_ERRORS}, 150, 300, True),
    ("fine ttd 32 err", {"controller": "mpc_ttd", "crowd_size": 32, **_ERRORS}, 150, 400, False),
    ("fine ttd 32", {"controller": "mpc_ttd", "crowd_size": 32}, 100, 500, True),
    ("fine ps 8", {"controller": "mpc_ps", "crowd_size": 8}, 150, 600, False),
    ("fine ps 16 err", {"controller": "mpc_ps", "crowd_size": 16, **_ERRORS}, 150, 700, False),
    ("fine ps 32 err", {"controller": "mpc_ps", "crowd_size": 32, **_ERRORS}, 150, 800, True),
    ("fine ps 32", {"controller": "mpc_ps", "crowd_size": 32}, 100, 900, False),
    ("fine ttd 16 err disc", {"controller": "mpc_ttd", "crowd_size": 16, "error_model": "disc", **_ERRORS},
     100, 1000, False),
    ("fine ttd 16 err continue", {"controller": "mpc_ttd", "crowd_size": 16, "continue_after_collision": True,
                                  **_ERRORS}, 150, 1100, True),
    ("paper ttd 16 err", {"controller": "mpc_ttd", "preset": "paper", "crowd_size": 16, **_ERRORS}, 30, 1200, False),
    ("paper ps 16 err", {"controller": "mpc_ps", "preset": "paper", "crowd_size": 16, **_ERRORS}, 30, 1300, False),
    ("orca ttd 16 err", {"controller": "mpc_ttd", "crowd_size": 16, "crowd_model": "orca", **_ERRORS},
     150, 1400, False),
    ("social_force ps 16 err", {"controller": "mpc_ps", "crowd_size": 16, "crowd_model": "social_force",
                                **_ERRORS}, 150, 1500, False),
    ("social_force ttd 32", {"controller": "mpc_ttd", "crowd_size": 32, "crowd_model": "social_force"},
     100, 1600, True),
]


def _plain(value: Any) -> Any:
    """``value`` with NumPy scalars/arrays made picklable plain data (arrays kept as arrays)."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, np.ndarray):
        return value.copy()
    return value


def worker(selected: list[int], scale: float, out: str) -> None:
    """Run the selected configurations in this process and pickle their traces to ``out``."""
    import gymnasium as gym

    import ttd_gym  # noqa: F401  (registers the environment)

    traces = []
    for index in selected:
        label, kwargs, steps, seed, random_actions = CONFIGS[index]
        steps = max(1, int(round(steps * scale)))
        env = gym.make("ttd_gym/CrowdWalk-v0", **kwargs)
        actions = np.random.default_rng(seed)
        records = []
        obs, info = env.reset(seed=seed)
        records.append(("reset", seed, obs.copy(), _plain(info)))
        for _ in range(steps):
            action = (actions.uniform(-1.0, 1.0, 2).astype(np.float32) if random_actions
                      else np.zeros(2, np.float32))
            obs, reward, terminated, truncated, info = env.step(action)
            records.append(("step", obs.copy(), reward, terminated, truncated, _plain(info)))
            if terminated or truncated:
                seed += 1
                obs, info = env.reset(seed=seed)
                records.append(("reset", seed, obs.copy(), _plain(info)))
        env.close()
        traces.append((label, records))
    with open(out, "wb") as handle:
        pickle.dump({"root": os.path.dirname(os.path.dirname(ttd_gym.__file__)), "traces": traces}, handle)


def _equal(a: Any, b: Any) -> bool:
    """Exact equality: arrays by dtype/shape/bytes, floats by bits, dicts key by key."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.dtype == b.dtype
                and a.shape == b.shape and a.tobytes() == b.tobytes())
    if isinstance(a, dict) or isinstance(b, dict):
        return (isinstance(a, dict) and isinstance(b, dict) and list(a) == list(b)
                and all(_equal(a[k], b[k]) for k in a))
    if isinstance(a, (tuple, list)) or isinstance(b, (tuple, list)):
        return (type(a) is type(b) and len(a) == len(b)  # type: ignore[arg-type]
                and all(_equal(x, y) for x, y in zip(a, b)))  # type: ignore[arg-type]
    if isinstance(a, float) or isinstance(b, float):
        return (type(a) is type(b) and struct.pack("<d", a) == struct.pack("<d", b))
    return type(a) is type(b) and a == b


def _describe(a: Any, b: Any) -> str:
    if isinstance(a, dict) and isinstance(b, dict):
        keys = [k for k in dict.fromkeys([*a, *b]) if k not in a or k not in b or not _equal(a[k], b[k])]
        return "; ".join(f"{k}: {a.get(k, '<missing>')!r} vs {b.get(k, '<missing>')!r}" for k in keys[:4])
    return f"{a!r} vs {b!r}"


def compare(ref: list, new: list) -> tuple[int, int, list[str]]:
    """(steps compared, mismatching records, messages) between two lists of traces."""
    steps, mismatches, messages = 0, 0, []
    for (label, r_records), (label_n, n_records) in zip(ref, new, strict=True):
        assert label == label_n
        if len(r_records) != len(n_records):
            mismatches += 1
            messages.append(f"{label}: {len(r_records)} records vs {len(n_records)}")
        for i, (r, n) in enumerate(zip(r_records, n_records)):
            steps += r[0] == "step"
            if not _equal(r, n):
                mismatches += 1
                if len(messages) < 20:
                    obs = 1 if r[0] == "step" else 2
                    where = " (observation too)" if not _equal(r[obs], n[obs]) else ""
                    messages.append(f"{label} record {i} ({r[0]}) differs{where}: {_describe(r[-1], n[-1])}")
    return steps, mismatches, messages


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", required=False, help="the reference checkout (its PYTHONPATH)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every step budget")
    parser.add_argument("--only", default="", help="only configurations whose label contains this")
    parser.add_argument("--worker", default="", help=argparse.SUPPRESS)
    parser.add_argument("--select", default="", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker([int(i) for i in args.select.split(",") if i], args.scale, args.worker)
        return
    if not args.reference:
        parser.error("--reference DIR is required")
    selected = [i for i, c in enumerate(CONFIGS) if args.only in c[0]]
    with tempfile.TemporaryDirectory() as tmp:
        procs, outs = [], []
        start = time.perf_counter()
        for name, root in (("reference", os.path.abspath(args.reference)), ("this", ROOT)):
            out = os.path.join(tmp, f"{name}.pkl")
            cmd = [sys.executable, os.path.abspath(__file__), "--worker", out,
                   "--select", ",".join(map(str, selected)), "--scale", str(args.scale)]
            env = {**os.environ, "PYTHONPATH": root, "OPENBLAS_NUM_THREADS": "1"}
            procs.append(subprocess.Popen(cmd, cwd=root, env=env))
            outs.append(out)
        codes = [p.wait() for p in procs]
        if any(codes):
            sys.exit(f"a worker failed: exit codes {codes}")
        results = []
        for out in outs:
            with open(out, "rb") as handle:
                results.append(pickle.load(handle))
    ref, new = results
    print(f"reference: {ref['root']}\nthis:      {new['root']}  ({time.perf_counter() - start:.0f} s)")
    if os.path.realpath(ref["root"]) == os.path.realpath(new["root"]):
        sys.exit("both runs imported ttd_gym from the same checkout")
    steps, mismatches, messages = compare(ref["traces"], new["traces"])
    for message in messages:
        print(message)
    episodes = sum(r[0] == "reset" for _, records in new["traces"] for r in records)
    print(f"{len(selected)} configurations, {episodes} episodes, {steps} steps compared, {mismatches} mismatches")
    if mismatches:
        sys.exit(1)


if __name__ == "__main__":
    main()
