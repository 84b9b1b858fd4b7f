"""Record the corpus of real MPC problems that the solver tests certify (``tests/data/lexcorpus.npz``).

For each preset (``fine``, ``paper``), strategy (``mpc_ps``, ``mpc_ttd``) and perception setting
(exact, and the paper's errors 0.15 m / 0.05 m/s), zero-action ``CrowdWalk-v0`` episodes of 16
people are run and the lexicographic problem of every step that perceives at least one person is
a candidate. DAQP's hierarchical call classifies each candidate (solved, or its exit flag); the
corpus keeps ``--per-config`` problems per configuration, DAQP's failures first (up to half), the
rest spread evenly over the episodes. The episodes are driven by the controller's default backend
at the time of recording; the problems themselves are what matters.

    python bench/record_corpus.py [--out tests/data/lexcorpus.npz] [--per-config 16]

File format: that of ``bench/lexsolve.py`` (``A_i``, ``lower_i``, ``upper_i``, ``weights_i``,
``bp_i``) plus ``meta_i``, a JSON string: preset, strategy, errors, seed, step, people in view,
``daqp`` (``"ok"`` or ``"flag N"``) and the level names.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import gymnasium as gym
import numpy as np

import ttd_gym  # noqa: F401  (registers the environment)
from baselines.lexls import LexError, LexProblem, solve

sys.path.insert(0, os.path.dirname(__file__))


def candidates(controller: str, preset: str, errors: bool, episodes: int, seed: int,
               max_steps: int) -> list[tuple[LexProblem, dict]]:
    kwargs = {"position_error": 0.15, "velocity_error": 0.05} if errors else {}
    env = gym.make("ttd_gym/CrowdWalk-v0", controller=controller, preset=preset, crowd_size=16, **kwargs)
    inner = env.unwrapped.controller
    original = inner.build
    found: list[tuple[LexProblem, dict]] = []
    where = {"seed": 0, "step": 0}

    def build(state, zones, reference_velocity):  # type: ignore[no-untyped-def]
        out = original(state, zones, reference_velocity)
        if len(zones) >= 1:
            found.append((out[0], {"seed": where["seed"], "step": where["step"], "people": len(zones)}))
        return out

    inner.build = build
    for e in range(episodes):
        where["seed"] = seed + e
        env.reset(seed=seed + e)
        for step in range(max_steps):
            where["step"] = step
            _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
            if terminated or truncated:
                break
    env.close()
    return found


def classify(problem: LexProblem) -> str:
    try:
        solve(problem, backend="daqp")
    except LexError as error:
        text = str(error)
        if "exit flag" in text:
            return "flag " + text.split("exit flag ", 1)[1].split(" ", 1)[0]
        return "error"
    return "ok"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="tests/data/lexcorpus.npz")
    parser.add_argument("--per-config", type=int, default=16)
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--max-steps", type=int, default=120)
    parser.add_argument("--seed", type=int, default=9000)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    arrays: dict[str, object] = {}
    i = 0
    for preset in ("fine", "paper"):
        steps = args.max_steps if preset == "fine" else max(args.max_steps // 10, 12)
        for controller in ("mpc_ps", "mpc_ttd"):
            for errors in (False, True):
                started = time.perf_counter()
                found = candidates(controller, preset, errors, args.episodes, args.seed, steps)
                labels = [classify(p) for p, _ in found]
                failed = [j for j, lab in enumerate(labels) if lab != "ok"]
                solved = [j for j, lab in enumerate(labels) if lab == "ok"]
                take_f = failed if len(failed) <= args.per_config // 2 else sorted(
                    rng.choice(failed, args.per_config // 2, replace=False).tolist())
                rest = args.per_config - len(take_f)
                take_s = solved if len(solved) <= rest else [solved[int(t)] for t in
                                                             np.linspace(0, len(solved) - 1, rest)]
                chosen = sorted(set(take_f) | set(take_s))
                for j in chosen:
                    problem, meta = found[j]
                    A, lo, up, w, bp = problem.stacked()
                    meta = {**meta, "preset": preset, "strategy": controller, "errors": errors,
                            "daqp": labels[j], "levels": [lev.name for lev in problem.levels]}
                    arrays.update({f"A_{i}": A, f"lower_{i}": lo, f"upper_{i}": up, f"weights_{i}": w,
                                   f"bp_{i}": bp, f"meta_{i}": np.array(json.dumps(meta))})
                    i += 1
                print(f"{preset:5} {controller:7} errors={errors!s:5}: {len(found)} candidates, "
                      f"{len(failed)} DAQP failures; kept {len(chosen)} "
                      f"({sum(labels[j] != 'ok' for j in chosen)} failures) "
                      f"[{time.perf_counter() - started:.0f} s]", flush=True)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    np.savez_compressed(args.out, **arrays)
    print(f"saved {i} problems to {args.out} ({os.path.getsize(args.out) / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
