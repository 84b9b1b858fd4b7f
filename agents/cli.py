"""``ttd-gym train``: the command-line front of :func:`agents.train`.

Registered in :mod:`evaluation.cli` as the lazy subcommand ``"agents.cli:build_train"``, so that
torch is imported only when ``train`` runs::

    ttd-gym train --algo ppo --controller mpc_ttd [--preset fine] --timesteps N [--seed S]
                  [--n-envs K] [--max-minutes M] [--crowd-size Z] [--position-error E]
                  [--velocity-error V] [--max-time T] [--net-arch 64 64]
                  [--algo-kwargs JSON] --out DIR
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

__all__ = ["build_train"]


def build_train(parser: argparse.ArgumentParser) -> Callable[[argparse.Namespace], int]:
    """Add the ``train`` arguments to ``parser``; return the handler."""
    parser.add_argument("--algo", default="ppo", help="ppo (default) or sac")
    parser.add_argument("--controller", default="mpc_ttd", help="mpc_ttd (default) or mpc_ps")
    parser.add_argument("--preset", default="fine", help="fine (default) or paper")
    parser.add_argument("--timesteps", type=int, required=True, help="total environment steps")
    parser.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    parser.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: all cores)")
    parser.add_argument("--max-minutes", type=float, default=None, help="stop training after this wall time")
    parser.add_argument("--crowd-size", type=int, default=None, help="people per training crowd (default 16)")
    parser.add_argument("--position-error", type=float, default=None, help="[m] (default 0)")
    parser.add_argument("--velocity-error", type=float, default=None, help="[m/s] (default 0)")
    parser.add_argument("--max-time", type=float, default=None, help="episode length [s] (default 20)")
    parser.add_argument("--net-arch", type=int, nargs="+", default=None, help="hidden layer sizes (default 64 64)")
    parser.add_argument("--algo-kwargs", type=_json_dict, default=None, help='SB3 algorithm arguments as JSON, e.g. \'{"n_steps": 256}\'')
    parser.add_argument("--eval-every", type=int, default=None, help="timesteps between validations")
    parser.add_argument("--eval-episodes", type=int, default=5, help="validation crowds (default 5)")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return _train


def _json_dict(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"not JSON: {text!r} ({error})") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def _train(args: argparse.Namespace) -> int:
    import agents
    from ttd_gym.errors import ConfigError

    env_kwargs = {
        key: value
        for key, value in (
            ("crowd_size", args.crowd_size),
            ("position_error", args.position_error),
            ("velocity_error", args.velocity_error),
            ("max_time", args.max_time),
        )
        if value is not None
    }
    if args.max_minutes is not None and args.max_minutes <= 0:
        raise ConfigError(f"--max-minutes must be > 0, got {args.max_minutes}")
    policy = agents.train(
        algo=args.algo,
        controller=args.controller,
        preset=args.preset,
        timesteps=args.timesteps,
        seed=args.seed,
        n_envs=args.n_envs,
        out=args.out,
        env_kwargs=env_kwargs,
        policy_kwargs={"net_arch": list(args.net_arch)} if args.net_arch else None,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        progress=not args.no_progress,
        algo_kwargs=args.algo_kwargs,
        max_seconds=None if args.max_minutes is None else 60.0 * args.max_minutes,
    )
    final = policy.validation[-1] if policy.validation else None
    summary = f"{policy.num_timesteps} timesteps in {policy.seconds:.0f} s ({policy.steps_per_second:.0f} steps/s)"
    if final is not None:
        summary += f"; validation: reward {final['mean_reward']:.2f}, collision rate {final['collision_rate']:.2f}"
    print(f"{policy.out / 'model.zip'}: {summary}", file=sys.stderr)
    return 0
