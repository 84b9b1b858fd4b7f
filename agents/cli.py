"""``ttd-gym train``: the command-line front of :func:`agents.train` and :func:`agents.resume`.

Registered in :mod:`evaluation.cli` as the lazy subcommand ``"agents.cli:build_train"``, so that
torch is imported only when ``train`` runs::

    ttd-gym train --algo ppo|sac|recurrent_ppo|ppo_lagrangian --controller mpc_ttd [--preset fine]
                  --timesteps N [--seed S] [--n-envs K] [--max-minutes M]
                  [--grid paper | --crowd-sizes Z.. --position-errors E.. --velocity-errors V..]
                  [--crowd-size Z] [--position-error E] [--velocity-error V] [--max-time T]
                  [--net-arch 64 64] [--algo-kwargs JSON] [--cost-limit D] [--lambda-lr ETA]
                  [--checkpoint-every N] --out DIR
    ttd-gym train --resume --out DIR [--timesteps N] [--max-minutes M] [any setting, which must
                  equal the run's]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

__all__ = ["build_train"]


def build_train(parser: argparse.ArgumentParser) -> Callable[[argparse.Namespace], int]:
    """Add the ``train`` arguments to ``parser``; return the handler.

    Settings default to None here so that ``--resume`` can tell given from omitted ones; the
    defaults are :func:`agents.train`'s.
    """
    parser.add_argument("--algo", default=None, help="ppo (default), sac, recurrent_ppo or ppo_lagrangian")
    parser.add_argument("--controller", default=None, help="mpc_ttd (default) or mpc_ps")
    parser.add_argument("--preset", default=None, help="fine (default) or paper")
    parser.add_argument("--timesteps", type=int, default=None, help="total environment steps (required unless --resume)")
    parser.add_argument("--seed", type=int, default=None, help="seed (default 0)")
    parser.add_argument("--n-envs", type=int, default=None, help="parallel envs (default: all cores)")
    parser.add_argument("--max-minutes", type=float, default=None, help="stop training after this wall time (resumable)")
    parser.add_argument("--grid", choices=["paper"], default=None, help="train across the paper's grid of conditions")
    parser.add_argument("--crowd-sizes", type=int, nargs="+", default=None, help="train across these crowd sizes (a grid)")
    parser.add_argument("--position-errors", type=float, nargs="+", default=None, help="grid position errors [m]")
    parser.add_argument("--velocity-errors", type=float, nargs="+", default=None, help="grid velocity errors [m/s]")
    parser.add_argument("--crowd-size", type=int, default=None, help="people per training crowd, one condition (default 16)")
    parser.add_argument("--position-error", type=float, default=None, help="[m] (default 0)")
    parser.add_argument("--velocity-error", type=float, default=None, help="[m/s] (default 0)")
    parser.add_argument("--max-time", type=float, default=None, help="episode length [s] (default 20)")
    parser.add_argument("--solver", default=None, help="the MPC's lexls backend in the training envs (default activeset; sequential reproduces runs made before 2026-12-17; recorded in the model's env_kwargs)")
    parser.add_argument("--reward-weights", type=_json_dict, default=None, help='env reward weights as JSON, e.g. \'{"collision": 50}\' (terms: progress, collision, ttd, action)')
    parser.add_argument("--net-arch", type=int, nargs="+", default=None, help="hidden layer sizes (default 64 64)")
    parser.add_argument("--algo-kwargs", type=_json_dict, default=None, help='SB3 algorithm arguments as JSON, e.g. \'{"n_steps": 256}\'')
    parser.add_argument("--cost-limit", type=float, default=None, help="ppo_lagrangian: budget on the expected collisions per episode (default 0.05)")
    parser.add_argument("--lambda-lr", type=float, default=None, help="ppo_lagrangian: dual step size of the multiplier (default 0.5)")
    parser.add_argument("--eval-every", type=int, default=None, help="timesteps between validations")
    parser.add_argument("--eval-episodes", type=int, default=None, help="validation crowds (default 5)")
    parser.add_argument("--checkpoint-every", type=int, default=None, help="timesteps between checkpoints (default timesteps / 4)")
    parser.add_argument("--resume", action="store_true", help="continue the run in --out from its latest checkpoint")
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


def _grid(args: argparse.Namespace) -> object:
    from ttd_gym.errors import ConfigError

    lists = {
        key: value
        for key, value in (
            ("crowd_sizes", args.crowd_sizes), ("position_errors", args.position_errors), ("velocity_errors", args.velocity_errors)
        )
        if value is not None
    }
    if args.grid is not None and lists:
        raise ConfigError(f"--grid {args.grid} and --crowd-sizes/--position-errors/--velocity-errors exclude each other")
    singles = [flag for flag, value in (("--crowd-size", args.crowd_size), ("--position-error", args.position_error), ("--velocity-error", args.velocity_error)) if value is not None]
    if (args.grid is not None or lists) and singles:
        raise ConfigError(f"{', '.join(singles)} set one condition; with a grid give --crowd-sizes/--position-errors/--velocity-errors instead")
    return args.grid if args.grid is not None else (lists or None)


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
            ("reward_weights", args.reward_weights),
        )
        if value is not None
    }
    if getattr(args, "solver", None) is not None:
        from baselines.lexls import backends
        from ttd_gym.validation import check_choice

        check_choice("--solver", args.solver, backends())
        env_kwargs["controller_options"] = {"solver": args.solver}
    if args.max_minutes is not None and args.max_minutes <= 0:
        raise ConfigError(f"--max-minutes must be > 0, got {args.max_minutes}")
    max_seconds = None if args.max_minutes is None else 60.0 * args.max_minutes
    grid = _grid(args)
    if args.resume:
        algo_kwargs = dict(args.algo_kwargs or {})
        for key, value in (("cost_limit", args.cost_limit), ("lambda_lr", args.lambda_lr)):
            if value is not None:
                algo_kwargs[key] = value
        given = {
            "algo": args.algo, "controller": args.controller, "preset": args.preset, "seed": args.seed,
            "n_envs": args.n_envs, "grid": grid, "eval_every": args.eval_every, "eval_episodes": args.eval_episodes,
            "checkpoint_every": args.checkpoint_every,
            "policy_kwargs": {"net_arch": list(args.net_arch)} if args.net_arch else None,
            "algo_kwargs": algo_kwargs or None,
        }
        if env_kwargs:
            recorded = agents.read_metadata(f"{args.out}/model.json") if _is_run(args.out) else {}
            given["env_kwargs"] = {**dict(recorded.get("env_kwargs") or {}), **env_kwargs}
        policy = agents.resume(args.out, timesteps=args.timesteps, max_seconds=max_seconds, progress=not args.no_progress, **given)
    else:
        if args.timesteps is None:
            raise ConfigError("--timesteps is required (unless --resume continues a run)")
        policy = agents.train(
            algo=args.algo or "ppo",
            controller=args.controller or "mpc_ttd",
            preset=args.preset or "fine",
            timesteps=args.timesteps,
            seed=0 if args.seed is None else args.seed,
            n_envs=args.n_envs,
            out=args.out,
            env_kwargs=env_kwargs,
            policy_kwargs={"net_arch": list(args.net_arch)} if args.net_arch else None,
            eval_every=args.eval_every,
            eval_episodes=5 if args.eval_episodes is None else args.eval_episodes,
            progress=not args.no_progress,
            algo_kwargs=args.algo_kwargs,
            checkpoint_every=args.checkpoint_every,
            max_seconds=max_seconds,
            grid=grid,
            cost_limit=args.cost_limit,
            lambda_lr=args.lambda_lr,
        )
    final = policy.validation[-1] if policy.validation else None
    # the wall time is over all segments of a resumed run, steps_per_second the last segment's
    overall = policy.num_timesteps / policy.seconds if policy.seconds > 0 else float("nan")
    summary = (f"{policy.num_timesteps} timesteps in {policy.seconds:.0f} s over all segments "
               f"({overall:.0f} steps/s; {policy.steps_per_second:.0f} in the last segment)")
    if final is not None:
        summary += f"; validation: reward {final['mean_reward']:.2f}, collision rate {final['collision_rate']:.2f}"
    print(f"{policy.out / 'model.zip'}: {summary}", file=sys.stderr)
    return 0


def _is_run(out: str) -> bool:
    from pathlib import Path

    return (Path(out) / "model.json").is_file()
