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
