"""The episodes the bench scripts drive: ``CrowdWalk-v0`` as a user runs it.

16 people by default, the paper's perception errors (0.15 m / 0.05 m/s), zero action, seeded
crowds, the next seed whenever an episode ends. Imported by the scripts of this directory (also
when they run against an older checkout with ``PYTHONPATH=<checkout>``).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def user_env(controller: Any, preset: str, crowd_size: int = 16) -> Any:
    """``gym.make("ttd_gym/CrowdWalk-v0", ...)`` with the paper's perception errors."""
    import gymnasium as gym

    import ttd_gym  # noqa: F401  (registers the environment)

    return gym.make("ttd_gym/CrowdWalk-v0", controller=controller, preset=preset,
                    crowd_size=crowd_size, position_error=0.15, velocity_error=0.05)


def drive(env: Any, steps: int, seed: int = 0) -> int:
    """Reset ``env`` with ``seed`` and take ``steps`` zero-action steps, resetting with the next
    seed after each episode; closes ``env``. Returns the last seed used."""
    action = np.zeros(2, np.float32)
    env.reset(seed=seed)
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            seed += 1
            env.reset(seed=seed)
    env.close()
    return seed


def run_worker(cmd: list[str], root: str, extra_env: dict[str, str] | None = None) -> dict:
    """The result of ``cmd``, a bench worker that prints one JSON line with the ``"root"`` of the
    checkout it imported, run in a fresh process on the checkout ``root`` (``PYTHONPATH=root``,
    one BLAS thread, and ``extra_env``). Exits naming both if the worker imported another
    checkout."""
    import json
    import os
    import subprocess

    env = {**os.environ, "PYTHONPATH": root, "OPENBLAS_NUM_THREADS": "1", **(extra_env or {})}
    out = subprocess.run(cmd, cwd=root, env=env, check=True, capture_output=True, text=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if os.path.realpath(result["root"]) != os.path.realpath(root):
        raise SystemExit(f"the worker for {root} imported the project from {result['root']}")
    return result
