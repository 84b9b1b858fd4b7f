"""Check that two checkouts give bit-identical solver answers and environment episodes.

Runs the same work in two fresh processes, one per checkout (``PYTHONPATH`` = the checkout), and
compares the results exactly (arrays byte for byte: dtype, shape and bits; floats by their bits):

(a) every problem of the committed corpus ``tests/data/lexcorpus.npz`` solved by the default
    backend (``sequential``) with its default options: the returned ``x``, every level's
    violations and violation norm, ``iterations`` and every entry of ``extras`` (``qps``,
    ``ls_levels``, ``merged_at``, ``remedies``, ``widen_used``);
(b) seeded ``ttd_gym/CrowdWalk-v0`` episodes with the zero action (the plain baselines): the
    ``fine`` preset, MPC_TTD and MPC_PS, 8/16/32 people, exact perception and perception errors
    0.15 m / 0.05 m/s (``--steps`` steps per configuration, the next seed after an episode
    ends), plus ``--paper-steps`` steps per strategy of the ``paper`` preset (16 people, errors):
    every step's observation, reward, terminated, truncated and every ``info`` value.

Prints the counts and each mismatch, and exits 1 on any mismatch.

    python bench/solver_equal.py [--reference /work/ref] [--other .] [--steps 125] [--paper-steps 32]
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import struct
import subprocess
import sys
import tempfile
from typing import Any

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CORPUS = os.path.join(os.path.dirname(HERE), "tests", "data", "lexcorpus.npz")


def fine_configs(steps: int, paper_steps: int) -> list[dict[str, Any]]:
    """The episodes compared: (controller, preset, crowd size, errors, seed, steps)."""
    out = []
    for controller in ("mpc_ttd", "mpc_ps"):
        for crowd in (8, 16, 32):
            for errors in (False, True):
                out.append({"controller": controller, "preset": "fine", "crowd_size": crowd,
                            "errors": errors, "seed": 100 * crowd + 10 * errors, "steps": steps})
        out.append({"controller": controller, "preset": "paper", "crowd_size": 16, "errors": True,
                    "seed": 7, "steps": paper_steps})
    return out


def work_corpus(corpus: str) -> list[dict[str, Any]]:
    """Solve every corpus problem with the default backend; what is compared of each."""
    sys.path.insert(0, HERE)
    from lexcorpus import load

    from baselines.lexls import LexError, solve

    out = []
    for problem, _meta in load(corpus):
        try:
            sol = solve(problem)
        except LexError as error:
            out.append({"error": f"{type(error).__name__}: {error}"})
            continue
        out.append({"x": np.asarray(sol.x), "violations": tuple(np.asarray(v) for v in sol.violations),
                    "violation_norms": np.asarray(sol.violation_norms), "status": sol.status,
                    "iterations": sol.iterations, "extras": dict(sol.extras)})
    return out


def work_env(config: dict[str, Any]) -> list[tuple]:
    """Every step of the configuration's episodes: (obs, reward, terminated, truncated, info)."""
    import gymnasium as gym

    import ttd_gym  # noqa: F401  (registers the environment)

    kwargs = {"position_error": 0.15, "velocity_error": 0.05} if config["errors"] else {}
    env = gym.make("ttd_gym/CrowdWalk-v0", controller=config["controller"], preset=config["preset"],
                   crowd_size=config["crowd_size"], **kwargs)
    seed = config["seed"]
    obs, info = env.reset(seed=seed)
    steps: list[tuple] = [("reset", obs, info)]
    action = np.zeros(2, np.float32)
    for _ in range(config["steps"]):
        obs, reward, terminated, truncated, info = env.step(action)
        steps.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            seed += 1
            obs, info = env.reset(seed=seed)
            steps.append(("reset", obs, info))
    env.close()
    return steps


def run_in(root: str, task: str, payload: dict[str, Any]) -> Any:
    """Run one task in a fresh process with ``root`` first on the path; its pickled result."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "out.pkl")
        cmd = [sys.executable, os.path.abspath(__file__), "--worker", task, "--payload",
               json.dumps(payload), "--out", out]
        env = {**os.environ, "PYTHONPATH": root, "OPENBLAS_NUM_THREADS": "1"}
        subprocess.run(cmd, cwd=root, env=env, check=True)
        with open(out, "rb") as fh:
            result = pickle.load(fh)
    if os.path.realpath(result["root"]) != os.path.realpath(root):
        raise SystemExit(f"the worker for {root} imported baselines from {result['root']}")
    return result["value"]


def differences(a: Any, b: Any, where: str = "") -> list[str]:
    """Where ``a`` and ``b`` differ (exactly: arrays and floats bit for bit)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return [f"{where}: {type(a).__name__} vs {type(b).__name__}"]
        if a.dtype != b.dtype or a.shape != b.shape or a.tobytes() != b.tobytes():
            return [f"{where}: arrays differ ({a.dtype}{a.shape} vs {b.dtype}{b.shape})"]
        return []
    if isinstance(a, dict) and isinstance(b, dict):
        if list(a) != list(b):
            return [f"{where}: keys {list(a)} vs {list(b)}"]
        return [d for k in a for d in differences(a[k], b[k], f"{where}.{k}")]
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if type(a) is not type(b) or len(a) != len(b):
            return [f"{where}: {type(a).__name__}[{len(a)}] vs {type(b).__name__}[{len(b)}]"]
        return [d for i, (u, v) in enumerate(zip(a, b)) for d in differences(u, v, f"{where}[{i}]")]
    if isinstance(a, (float, np.floating)) or isinstance(b, (float, np.floating)):
        if type(a) is not type(b) or struct.pack("<d", float(a)) != struct.pack("<d", float(b)):
            return [f"{where}: {a!r} vs {b!r}"]
        return []
    if type(a) is not type(b) or a != b:
        return [f"{where}: {a!r} vs {b!r}"]
    return []


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", default="/work/ref", help="the checkout compared against")
    parser.add_argument("--other", default=os.path.dirname(HERE), help="the checkout checked (this one)")
    parser.add_argument("--steps", type=int, default=125, help="env steps per fine configuration")
    parser.add_argument("--paper-steps", type=int, default=32, help="env steps per paper configuration")
    parser.add_argument("--corpus", default=CORPUS)
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--payload", default="{}", help=argparse.SUPPRESS)
    parser.add_argument("--out", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        payload = json.loads(args.payload)
        value = work_corpus(payload["corpus"]) if args.worker == "corpus" else work_env(payload)
        import baselines

        root = os.path.dirname(os.path.dirname(os.path.abspath(baselines.__file__)))
        with open(args.out, "wb") as fh:
            pickle.dump({"root": root, "value": value}, fh)
        return
    mismatches = 0
    ref = run_in(args.reference, "corpus", {"corpus": args.corpus})
    new = run_in(args.other, "corpus", {"corpus": args.corpus})
    bad = [f"problem {i}{d}" for i, (a, b) in enumerate(zip(ref, new)) for d in differences(a, b)]
    if len(ref) != len(new):
        bad.append(f"corpus: {len(ref)} vs {len(new)} problems")
    qps = sum(r.get("extras", {}).get("qps", 0) for r in ref)
    print(f"corpus: {len(ref)} problems ({qps} QPs), {len(bad)} mismatches")
    for line in bad[:20]:
        print("  ", line)
    mismatches += len(bad)
    total = 0
    for config in fine_configs(args.steps, args.paper_steps):
        ref = run_in(args.reference, "env", config)
        new = run_in(args.other, "env", config)
        bad = differences(ref, new, "steps")
        n = sum(1 for s in ref if not isinstance(s[0], str))
        total += n
        label = (f"{config['controller']} {config['preset']} {config['crowd_size']:2d} people "
                 f"{'errors' if config['errors'] else 'exact '}")
        print(f"env: {label}: {n} steps, {len(bad)} mismatches")
        for line in bad[:10]:
            print("  ", line)
        mismatches += len(bad)
    print(f"total: {total} env steps; {mismatches} mismatches")
    sys.exit(1 if mismatches else 0)


if __name__ == "__main__":
    main()
