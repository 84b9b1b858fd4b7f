"""``LagrangianPPO``: PPO on the constrained problem max E[R] s.t. E[C] <= d, by a Lagrangian.

The environment gives ``info["cost"] = 1`` on a step with a collision (Safety-Gymnasium's
convention), so an episode's cost ``C`` is its number of collision steps (0 or 1 when episodes end
at the first collision: then ``E[C]`` is the collision rate). The constrained problem

    max_pi E[R(pi)]  subject to  E[C(pi)] <= d        (d = ``cost_limit``)

is solved through its Lagrangian ``L(pi, lambda) = E[R] - lambda (E[C] - d)``, ``lambda >= 0``:

* primal step: PPO maximises the shaped return, every step's reward being ``r - lambda c``
  (``lambda`` fixed during a rollout);
* dual step: after every rollout, projected gradient ascent on ``lambda`` with the mean cost
  ``J_C`` of the episodes that ended in that rollout,
  ``lambda <- max(0, lambda + lambda_lr * (J_C - d))`` (no update if none ended).

``lambda`` rises while the policy collides more often than the budget and decays back to 0 once it
is within it. The multiplier (``lagrange_multiplier``), ``J_C`` and the budget are logged under
``lagrangian/``. ``lagrange_multiplier`` is saved with the model, so a resumed run continues with
it. Rewards recorded by ``VecMonitor`` (``monitor.csv``) are the environment's, unshaped.

Why our own rather than a safe-RL library from the registry: OmniSafe (the maintained one) brings
its own training loop, environment API and checkpoint format; it would not reuse the MPC env
through SB3's ``SubprocVecEnv``, nor save models that :func:`agents.load` reads without unpickling,
nor plug into the harness. A Lagrangian PPO is a small, standard change to SB3's PPO (this file).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from ttd_gym.errors import ConfigError

__all__ = ["LagrangianPPO", "check_cost_limit"]


def check_cost_limit(name: str, value: Any) -> float:
    """``value`` as a finite float >= 0, else :class:`ConfigError` naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(float(value)) or value < 0:
        raise ConfigError(f"{name} must be a finite number >= 0 (expected cost per episode), got {value!r}")
    return float(value)


class _CostShaping(VecEnvWrapper):
    """Rewards ``r - lambda * info["cost"]``; accumulates the episodes' costs in the algorithm."""

    def __init__(self, venv: VecEnv, algo: LagrangianPPO) -> None:
        super().__init__(venv)
        self.algo = algo

    def reset(self) -> Any:
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        costs = np.array([float(info.get("cost", 0.0)) for info in infos], dtype=np.float64)
        algo = self.algo
        if algo._episode_cost is None or algo._episode_cost.shape != costs.shape:
            algo._episode_cost = np.zeros_like(costs)
        algo._episode_cost += costs
        for i, done in enumerate(dones):
            if done:
                algo._finished_costs.append(float(algo._episode_cost[i]))
                algo._episode_cost[i] = 0.0
        shaped = rewards - np.float32(algo.lagrange_multiplier) * costs.astype(np.float32)
        return obs, shaped.astype(rewards.dtype, copy=False), dones, infos


class LagrangianPPO(PPO):
    """SB3 PPO with a Lagrange multiplier on the expected episode cost (see the module docstring).

    Extra arguments: ``cost_limit`` (the budget ``d`` on the expected cost per episode, >= 0;
    default 0.05), ``lambda_lr`` (dual step size, > 0; default 0.5), ``lambda_init`` (initial
    multiplier, >= 0; default 0). Every other argument is PPO's.
    """

    def __init__(self, *args: Any, cost_limit: float = 0.05, lambda_lr: float = 0.5, lambda_init: float = 0.0, **kwargs: Any) -> None:
        self.cost_limit = check_cost_limit("cost_limit", cost_limit)
        self.lambda_lr = check_cost_limit("lambda_lr", lambda_lr)
        if self.lambda_lr == 0:
            raise ConfigError(f"lambda_lr must be > 0, got {lambda_lr!r}")
        self.lagrange_multiplier = check_cost_limit("lambda_init", lambda_init)
        self._episode_cost: np.ndarray | None = None
        self._finished_costs: list[float] = []
        self._shaper: _CostShaping | None = None
        super().__init__(*args, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_episode_cost", "_finished_costs", "_shaper"]

    def collect_rollouts(self, env: VecEnv, callback: Any, rollout_buffer: Any, n_rollout_steps: int) -> bool:
        """PPO's rollout on the shaped rewards, then the dual step on ``lambda``."""
        if self._shaper is None or self._shaper.venv is not env:
            self._shaper = _CostShaping(env, self)
        if not hasattr(self, "_finished_costs") or self._finished_costs is None:  # a loaded model
            self._finished_costs = []
        self._finished_costs = []
        ok = super().collect_rollouts(self._shaper, callback, rollout_buffer, n_rollout_steps)
        self.update_multiplier(self._finished_costs)
        return ok

    def update_multiplier(self, episode_costs: list[float]) -> float:
        """The dual step with the costs of the episodes that ended; returns the new multiplier."""
        if episode_costs:
            mean_cost = float(np.mean(episode_costs))
            self.lagrange_multiplier = max(0.0, self.lagrange_multiplier + self.lambda_lr * (mean_cost - self.cost_limit))
            self.logger.record("lagrangian/episode_cost", mean_cost)
        self.logger.record("lagrangian/lambda", self.lagrange_multiplier)
        self.logger.record("lagrangian/cost_limit", self.cost_limit)
        return self.lagrange_multiplier
