"""Training callbacks: validation on held-out crowds, episode statistics for TensorBoard, resumable
checkpoints, a wall-time limit, a tqdm progress bar."""

from __future__ import annotations

import csv
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.envs import EnvFactory
from agents.seeds import validation_seeds

__all__ = ["VALIDATION_COLUMNS", "EpisodeStats", "RunCheckpoint", "ValidationCallback", "WallTimeLimit", "TqdmProgress", "run_validation",
           "validation_episodes"]

VALIDATION_COLUMNS = ("timesteps", "mean_reward", "std_reward", "collision_rate", "mean_distance", "mean_length")


def validation_episodes(model: Any, factory: EnvFactory | Sequence[EnvFactory],
                        seeds: list[int]) -> Iterator[tuple[int, float, int, dict[str, Any]]]:
    """Run ``model`` deterministically on one episode per validation seed; for each, in order,
    ``(condition index, total reward, steps, the last step's info)``.

    ``factory`` is one env factory, or one per crowd condition: seed ``i`` then runs on condition
    ``i % len(factory)``. The model's recurrent state (RecurrentPPO) is carried through an episode.
    """
    factories = [factory] if isinstance(factory, EnvFactory) else list(factory)
    envs: dict[int, Any] = {}
    try:
        for i, seed in enumerate(seeds):
            k = i % len(factories)
            if k not in envs:
                envs[k] = factories[k]()
            env = envs[k]
            obs, info = env.reset(seed=seed)
            total, steps = 0.0, 0
            state, start = None, np.ones((1,), dtype=bool)
            while True:
                action, state = model.predict(obs, state=state, episode_start=start, deterministic=True)
                start = np.zeros((1,), dtype=bool)
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
                steps += 1
                if terminated or truncated:
                    break
            yield k, total, steps, info
    finally:
        for env in envs.values():
            env.close()


def run_validation(model: Any, factory: EnvFactory | Sequence[EnvFactory], seeds: list[int]) -> dict[str, float]:
    """Run ``model`` deterministically on one episode per validation seed (see
    :func:`validation_episodes`); summary statistics."""
    rewards, collisions, distances, lengths = [], [], [], []
    for _k, total, steps, info in validation_episodes(model, factory, seeds):
        rewards.append(total)
        collisions.append(float(bool(info["collision"])))
        distances.append(float(info["com"][0]))
        lengths.append(steps)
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

    def __init__(
        self,
        factory: EnvFactory | Sequence[EnvFactory],
        every: int,
        episodes: int,
        csv_path: Path,
        base_seed: int = 0,
        resume_rows: int | None = None,
        next_at: int | None = None,
    ) -> None:
        super().__init__()
        self.factory = factory
        self.every = every
        self.seeds = validation_seeds(episodes, base_seed)
        self.csv_path = Path(csv_path)
        self.rows: list[dict[str, float]] = []
        self._next = every if next_at is None else next_at
        self._resume_rows = resume_rows

    def _on_training_start(self) -> None:
        if self._resume_rows is not None and self.csv_path.is_file():
            # keep the header and the rows written up to the checkpoint we resume from
            with self.csv_path.open(newline="") as handle:
                lines = list(csv.reader(handle))[: 1 + self._resume_rows]
            self.rows = [{k: float(v) for k, v in zip(lines[0], line, strict=True)} for line in lines[1:]]
            with self.csv_path.open("w", newline="") as handle:
                csv.writer(handle).writerows(lines)
            return
        with self.csv_path.open("w", newline="") as handle:
            csv.writer(handle).writerow(VALIDATION_COLUMNS)

    @property
    def next_at(self) -> int:
        """The timestep of the next validation."""
        return self._next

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


class EpisodeStats(BaseCallback):
    """Training-episode statistics for TensorBoard: ``rollout/collision_rate`` and
    ``rollout/mean_speed`` (forward CoM displacement / time [m/s]) over the last ``window``
    episodes, and the same per crowd size (``rollout/collision_rate_z{Z}``) when the infos name it.

    Reads the ``episode`` dict that ``VecMonitor`` adds to the final info of an episode (with the
    info keywords ``collision``, ``mean_speed``, ``crowd_size``). :attr:`episodes` counts the
    episodes seen (= rows ``VecMonitor`` wrote since the start, which is how resume truncates
    ``monitor.csv``).
    """

    def __init__(self, window: int = 100, episodes: int = 0) -> None:
        super().__init__()
        self.window = window
        self.episodes = episodes
        self._collision: deque[float] = deque(maxlen=window)
        self._speed: deque[float] = deque(maxlen=window)
        self._by_size: dict[int, deque[float]] = {}

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            episode = info.get("episode")
            if episode is None:
                continue
            self.episodes += 1
            collision = float(bool(episode.get("collision", info.get("collision", False))))
            self._collision.append(collision)
            if "mean_speed" in episode:
                self._speed.append(float(episode["mean_speed"]))
            if "crowd_size" in episode:
                size = int(episode["crowd_size"])
                self._by_size.setdefault(size, deque(maxlen=self.window)).append(collision)
            self.logger.record("rollout/collision_rate", float(np.mean(self._collision)))
            if self._speed:
                self.logger.record("rollout/mean_speed", float(np.mean(self._speed)))
            if len(self._by_size) > 1:
                for size, values in self._by_size.items():
                    self.logger.record(f"rollout/collision_rate_z{size:02d}", float(np.mean(values)))
        return True


class RunCheckpoint(BaseCallback):
    """Call ``write(model)`` at the first rollout start on or after every ``every`` timesteps.

    A rollout starts right after the previous update (PPO) or gradient steps (SAC), so the
    checkpoint holds the weights of every step counted in ``num_timesteps``, and no partial rollout.
    """

    def __init__(self, every: int, write: Callable[[Any], None], next_at: int | None = None) -> None:
        super().__init__()
        self.every = every
        self.write = write
        self._next = every if next_at is None else next_at

    @property
    def next_at(self) -> int:
        """The timestep of the next checkpoint."""
        return self._next

    def _on_rollout_start(self) -> None:
        if self.num_timesteps >= self._next:
            while self._next <= self.num_timesteps:
                self._next += self.every
            self.write(self.model)

    def _on_step(self) -> bool:
        return True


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

    def __init__(self, total: int, initial: int = 0) -> None:
        super().__init__()
        self.total = total
        self._bar: Any = None
        self._last = initial

    def _on_training_start(self) -> None:
        from tqdm.auto import tqdm

        self._bar = tqdm(total=self.total, initial=self._last, unit="step", desc="train")

    def _on_step(self) -> bool:
        self._bar.update(self.num_timesteps - self._last)
        self._last = self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        if self._bar is not None:
            self._bar.close()
