"""Training callbacks: validation on held-out crowds, a wall-time limit, a tqdm progress bar."""

from __future__ import annotations

import csv
import time
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.envs import EnvFactory
from agents.seeds import validation_seeds

__all__ = ["VALIDATION_COLUMNS", "ValidationCallback", "WallTimeLimit", "TqdmProgress", "run_validation"]

VALIDATION_COLUMNS = ("timesteps", "mean_reward", "std_reward", "collision_rate", "mean_distance", "mean_length")


def run_validation(model: Any, factory: EnvFactory, seeds: list[int]) -> dict[str, float]:
    """Run ``model`` deterministically on one episode per validation seed; summary statistics."""
    env = factory()
    rewards, collisions, distances, lengths = [], [], [], []
    try:
        for seed in seeds:
            obs, info = env.reset(seed=seed)
            total, steps = 0.0, 0
            while True:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                steps += 1
                if terminated or truncated:
                    break
            rewards.append(total)
            collisions.append(float(bool(info["collision"])))
            distances.append(float(info["com"][0]))
            lengths.append(steps)
    finally:
        env.close()
    return {
        "mean_reward": float(np.mean(rewards)),
        "std_reward": float(np.std(rewards)),
        "collision_rate": float(np.mean(collisions)),
        "mean_distance": float(np.mean(distances)),
        "mean_length": float(np.mean(lengths)),
    }


class ValidationCallback(BaseCallback):
    """Every ``every`` timesteps (and at the end), evaluate on the validation crowds.

    Results go to the SB3 logger (``validation/*``, hence TensorBoard) and are appended to
    ``csv_path``; :attr:`rows` keeps them in memory.
    """

    def __init__(self, factory: EnvFactory, every: int, episodes: int, csv_path: Path, base_seed: int = 0) -> None:
        super().__init__()
        self.factory = factory
        self.every = every
        self.seeds = validation_seeds(episodes, base_seed)
        self.csv_path = Path(csv_path)
        self.rows: list[dict[str, float]] = []
        self._next = every

    def _on_training_start(self) -> None:
        with self.csv_path.open("w", newline="") as handle:
            csv.writer(handle).writerow(VALIDATION_COLUMNS)

    def _evaluate(self) -> None:
        row = {"timesteps": float(self.num_timesteps), **run_validation(self.model, self.factory, self.seeds)}
        self.rows.append(row)
        for key, value in row.items():
            if key != "timesteps":
                self.logger.record(f"validation/{key}", value)
        self.logger.dump(self.num_timesteps)
        with self.csv_path.open("a", newline="") as handle:
            csv.writer(handle).writerow([row[c] for c in VALIDATION_COLUMNS])

    def _on_step(self) -> bool:
        if self.every > 0 and self.seeds and self.num_timesteps >= self._next:
            self._evaluate()
            while self._next <= self.num_timesteps:
                self._next += self.every
        return True

    def _on_training_end(self) -> None:
        if self.seeds and (not self.rows or self.rows[-1]["timesteps"] != self.num_timesteps):
            self._evaluate()


class WallTimeLimit(BaseCallback):
    """Stop training once ``seconds`` of wall time have passed (checked every env step)."""

    def __init__(self, seconds: float) -> None:
        super().__init__()
        self.seconds = seconds
        self.stopped = False
        self._start = 0.0

    def _on_training_start(self) -> None:
        self._start = time.perf_counter()

    def _on_step(self) -> bool:
        if time.perf_counter() - self._start >= self.seconds:
            self.stopped = True
            return False
        return True


class TqdmProgress(BaseCallback):
    """A tqdm progress bar over timesteps (SB3's own bar needs ``rich``)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total
        self._bar: Any = None
        self._last = 0

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self._bar = tqdm(total=self.total, unit="step", desc="train")

    def _on_step(self) -> bool:
        self._bar.update(self.num_timesteps - self._last)
        self._last = self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
