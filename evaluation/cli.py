"""The ``ttd-gym`` command line.

Subcommands::

    ttd-gym evaluate [--policy P ...] [--preset fine|paper] [--crowds-per-condition K] [--seed S]
                     [--executor local|ray|serial] [--workers W] [--out DIR]
    ttd-gym report DIR
    ttd-gym repair DIR
    ttd-gym render [--policy P] [--seed S] [--crowd-size Z] ... --out FILE.gif|FILE.mp4

Other packages add subcommands without editing this file's logic: either call
:func:`register_subcommand` at import time, or add a lazy ``"module:builder"`` entry to
:data:`LAZY_SUBCOMMANDS` (imported only when that subcommand is invoked, so that e.g. ``train``
can import torch without slowing down the others). A builder receives its ``argparse`` subparser,
adds its arguments and returns the handler ``handler(args) -> exit code``.

Bad arguments exit with status 2 and a one-line message (no traceback); an interrupted
``evaluate`` exits with 130 and resumes when the same command is run again.
"""

from __future__ import annotations

import argparse
import importlib
import math
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from baselines.lexls import LexError
from ttd_gym.errors import ConfigError, TTDGymError

__all__ = [
    "DEFAULT_CROWDS_PER_CONDITION",
    "DEFAULT_OUT",
    "LAZY_SUBCOMMANDS",
    "SUBCOMMANDS",
    "main",
    "register_subcommand",
]

#: Crowds per condition of a bare ``ttd-gym evaluate``: 36 conditions x 2 = 72 scenarios per
#: policy, about a minute for both baselines on 2 cores (see docs/evaluation.md).
DEFAULT_CROWDS_PER_CONDITION = 2
DEFAULT_OUT = "ttd-gym-results"
DEFAULT_POLICIES = ("mpc_ps", "mpc_ttd")
#: The baselines that ``--reference-speeds`` runs at each speed.
FRONT_BASELINES = ("mpc_ps", "mpc_ttd")

Handler = Callable[[argparse.Namespace], int]
Builder = Callable[[argparse.ArgumentParser], Handler]

#: name -> (one-line help, builder) of the subcommands defined in-process.
SUBCOMMANDS: dict[str, tuple[str, Builder]] = {}
#: name -> (one-line help, "module:builder") of subcommands imported only when invoked.
LAZY_SUBCOMMANDS: dict[str, tuple[str, str]] = {}


def register_subcommand(name: str, help: str, builder: Builder | str) -> None:
    """Add the subcommand ``name``; ``builder`` is a callable or a lazy ``"module:callable"``."""
    if not isinstance(name, str) or not name or name.startswith("-"):
        raise ConfigError(f"subcommand name must be a word, got {name!r}")
    if isinstance(builder, str):
        if builder.count(":") != 1:
            raise ConfigError(f"lazy builder must look like 'module:callable', got {builder!r}")
        LAZY_SUBCOMMANDS[name] = (help, builder)
        SUBCOMMANDS.pop(name, None)
    elif callable(builder):
        SUBCOMMANDS[name] = (help, builder)
        LAZY_SUBCOMMANDS.pop(name, None)
    else:
        raise ConfigError(f"builder must be callable or 'module:callable', got {builder!r}")


def _load(entry_point: str) -> Builder:
    module, _, attribute = entry_point.partition(":")
    return getattr(importlib.import_module(module), attribute)


# --- evaluate ------------------------------------------------------------------------------------


def _floats(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _param_value(text: str) -> object:
    """A ``--crowd-param`` value: true/false, a number, else the string itself."""
    lowered = text.strip().lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    try:
        number = float(text)
    except ValueError:
        return text
    return int(number) if number.is_integer() and "." not in text and "e" not in lowered else number


def _crowd_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--solver", default=None,
        help="the MPC's lexls backend: activeset (default: exact, compiled by numba), sequential "
             "(exact, quadprog only: the default on 2026-12-16; reproduces and resumes the results "
             "made with it), daqp (the solver of the results committed before 2026-12-16), or cascade",
    )
    parser.add_argument(
        "--crowd-model", default="blind",
        help="how the true people move: blind (default, the paper's crowd), orca or social_force",
    )
    parser.add_argument(
        "--crowd-param", action="append", default=[], metavar="NAME=VALUE",
        help="a crowd-model parameter, e.g. awareness=0.5 (repeatable; see docs/world.md)",
    )


def _solver_kwargs(args: argparse.Namespace) -> dict[str, object]:
    """``controller_options`` of ``--solver`` (the MPC's lexls backend), checked."""
    if args.solver is None:
        return {}
    from baselines.lexls import backends
    from ttd_gym.validation import check_choice

    check_choice("--solver", args.solver, backends())
    return {"controller_options": {"solver": args.solver}}


def _crowd_kwargs(args: argparse.Namespace) -> dict[str, object]:
    """``crowd_model``/``crowd_params`` env arguments of ``--crowd-model``/``--crowd-param``, checked."""
    from ttd_gym.crowd_models import crowd_model_config

    params: dict[str, object] = {}
    for item in args.crowd_param:
        name, sep, value = item.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"--crowd-param must look like NAME=VALUE, got {item!r}")
        params[name.strip()] = _param_value(value)
    crowd_model_config(args.crowd_model, params)  # unknown model or parameter: ConfigError now
    if args.crowd_model == "blind" and not params:
        return {}
    return {"crowd_model": args.crowd_model, **({"crowd_params": params} if params else {})}


def _speed_list(text: str) -> list[float]:
    """``"0.2,0.3"`` -> [0.2, 0.3]: positive, finite, distinct reference speeds [m/s]."""
    from baselines.policies import MAX_REFERENCE_SPEED

    speeds = []
    for part in text.split(","):
        try:
            value = float(part)
        except ValueError:
            raise ConfigError(f"--reference-speeds: {part.strip()!r} is not a speed in m/s (e.g. 0.2,0.3,0.4)") from None
        if not math.isfinite(value) or not 0.0 < value <= MAX_REFERENCE_SPEED:
            raise ConfigError(f"--reference-speeds: {part.strip()!r} must be in (0, {MAX_REFERENCE_SPEED:g}] m/s")
        speeds.append(value)
    if len({f"{v:g}" for v in speeds}) != len(speeds):
        raise ConfigError(f"--reference-speeds: repeated reference speed in {text!r}")
    return speeds


def _build_evaluate(parser: argparse.ArgumentParser) -> Handler:
    parser.add_argument(
        "--policy",
        action="append",
        help=f"baseline name, saved model (.zip or directory), or NAME=SPEC to name one in the results "
             f"(e.g. two models whose metadata give the same name); repeatable (default: {' '.join(DEFAULT_POLICIES)})",
    )
    parser.add_argument("--preset", default="fine", help="discretisation preset: fine (default) or paper")
    parser.add_argument(
        "--crowds-per-condition",
        "-k",
        type=int,
        default=DEFAULT_CROWDS_PER_CONDITION,
        metavar="K",
        help=f"crowds per grid condition (paper: 100; default {DEFAULT_CROWDS_PER_CONDITION})",
    )
    parser.add_argument("--seed", type=int, default=0, help="base seed of the scenario grid (default 0)")
    parser.add_argument("--crowd-size", type=int, action="append", help="crowd sizes (default 8 16 24 32)")
    parser.add_argument("--position-error", type=_floats, action="append", help="[m] (default 0 0.15 0.30)")
    parser.add_argument("--velocity-error", type=_floats, action="append", help="[m/s] (default 0 0.05 0.10)")
    parser.add_argument("--max-time", type=_floats, default=None, help="episode length [s] (default 20)")
    parser.add_argument(
        "--reference-speeds", default=None, metavar="V1,V2,...",
        help="also evaluate the baselines (mpc_ps, mpc_ttd) at these reference speeds [m/s], as policies "
             "mpc_ps@V ...: the report's collision rate vs speed front, against which every policy is tested",
    )
    parser.add_argument(
        "--after-contact", default="stop", metavar="MODE",
        help="stop (default: the episode ends at the first contact, the paper's protocol) or continue "
             "(it runs to --max-time through every contact: contact count, total contact time, worst "
             "closing speed per episode)",
    )
    parser.add_argument(
        "--store-trajectories", action="store_true",
        help="also store every episode's trajectory (compressed arrays: robot, true people, zones, actions, "
             "TTD, flags) under OUT/trajectories/<policy>/<scenario>.npz, for ttd-gym render --from OUT",
    )
    _crowd_arguments(parser)
    parser.add_argument("--executor", default="local", help="local (default), ray or serial")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--out", default=DEFAULT_OUT, help=f"output directory (default ./{DEFAULT_OUT})")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--trust-model",
        action="store_true",
        help="load saved models with full unpickling (runs code from the archive: only for files you trust)",
    )
    return _evaluate


_LABEL = re.compile(r"[A-Za-z0-9_.@+-]+")


def _policy_labels(values: list[str]) -> tuple[list[str | None], list[str]]:
    """``--policy`` values as (labels, specs): ``NAME=SPEC`` gives ``NAME`` (letters, digits and
    ``_.@+-``), anything else, or an existing path that contains ``=``, no label."""
    labels: list[str | None] = []
    specs: list[str] = []
    for value in values:
        name, sep, spec = value.partition("=")
        if sep and not Path(value).exists():
            if not _LABEL.fullmatch(name) or not spec:
                raise ConfigError(f"--policy {value!r}: NAME=SPEC needs a NAME of letters, digits and _.@+- "
                                  "and a SPEC (a baseline name or a saved model)")
            labels.append(name)
            specs.append(spec)
        else:
            labels.append(None)
            specs.append(value)
    return labels, specs


def _evaluate(args: argparse.Namespace) -> int:
    import ttd_gym
    from evaluation import scenarios as grid_module
    from evaluation.harness import AFTER_CONTACT, EXECUTORS, evaluate, policy_labels
    from evaluation.metrics import collision_rate
    from evaluation.report import write_report
    from ttd_gym.validation import check_choice

    preset = check_choice("--preset", args.preset, ttd_gym.preset_names())
    after_contact = check_choice("--after-contact", args.after_contact, AFTER_CONTACT)
    if args.crowds_per_condition < 1:
        raise ConfigError(f"--crowds-per-condition must be >= 1, got {args.crowds_per_condition}")
    if args.seed < 0:
        raise ConfigError(f"--seed must be >= 0, got {args.seed}")
    scenarios = grid_module.paper_grid(
        args.crowds_per_condition,
        base_seed=args.seed,
        crowd_sizes=args.crowd_size or grid_module.PAPER_CROWD_SIZES,
        position_errors=args.position_error or grid_module.PAPER_POSITION_ERRORS,
        velocity_errors=args.velocity_error or grid_module.PAPER_VELOCITY_ERRORS,
    )
    env_kwargs = {} if args.max_time is None else {"max_time": args.max_time}
    env_kwargs.update(_crowd_kwargs(args))
    env_kwargs.update(_solver_kwargs(args))
    check_choice("--executor", args.executor, EXECUTORS)
    if args.workers is not None and args.workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {args.workers}")
    policies = args.policy or list(DEFAULT_POLICIES)
    if args.reference_speeds is not None:
        speeds = _speed_list(args.reference_speeds)
        policies = list(policies) + [f"{b}@{v:g}" for b in FRONT_BASELINES for v in speeds]
    labels, specs = _policy_labels(policies)
    if args.trust_model:
        from evaluation.episode import trusted_model_specs

        specs = trusted_model_specs(specs)
    if any(label is not None for label in labels):
        from evaluation.episode import policy_name, resolve_policy

        # every spec resolved here, so that an unknown one fails before anything is written
        resolved = [policy_name(resolve_policy(spec)) for spec in specs]
        named = [label or name for label, name in zip(labels, resolved, strict=True)]
        repeated = sorted({n for n in named if named.count(n) > 1})
        if repeated:
            raise ConfigError(f"several --policy values are named {repeated}: give each a NAME= of its own")
        policies = dict(zip(named, specs, strict=True))
    else:
        policies = specs
    policy_labels(policies)  # unknown policies fail here, before anything is written
    out = Path(args.out)
    print(
        f"ttd-gym evaluate: {len(policies)} policies x {len(scenarios)} scenarios "
        f"(K = {args.crowds_per_condition}, preset {preset}) -> {out}",
        file=sys.stderr,
    )
    table = evaluate(
        policies,
        scenarios,
        preset=preset,
        out=out,
        executor=args.executor,
        workers=args.workers,
        progress=not args.no_progress,
        env_kwargs=env_kwargs,
        after_contact=after_contact,
        store_trajectories=args.store_trajectories,
        metadata={
            "crowds_per_condition": args.crowds_per_condition,
            "base_seed": args.seed,
        },
    )
    write_report(out)
    print(collision_rate(table).to_string(float_format=lambda v: f"{v:.2f}"))
    print(f"report: {out / 'report.md'}")
    return 0


# --- report --------------------------------------------------------------------------------------


def _build_report(parser: argparse.ArgumentParser) -> Handler:
    parser.add_argument("directory", help="an evaluation directory (with episodes.csv)")
    return _report


def _report(args: argparse.Namespace) -> int:
    from evaluation.report import write_report

    print(write_report(args.directory))
    return 0


# --- repair --------------------------------------------------------------------------------------


def _build_repair(parser: argparse.ArgumentParser) -> Handler:
    parser.add_argument("directory", help="an evaluation directory (with episodes.csv)")
    return _repair


def _repair(args: argparse.Namespace) -> int:
    from evaluation.results import drop_bad_lines

    dropped = drop_bad_lines(args.directory)
    for number, problem in dropped:
        where = f"line {number}" if number else "last line"
        print(f"moved {where}: {problem}", file=sys.stderr)
    print(f"{args.directory}: {len(dropped)} bad line(s) moved to episodes.rejected.csv")
    return 0


# --- render --------------------------------------------------------------------------------------


def _build_render(parser: argparse.ArgumentParser) -> Handler:
    parser.add_argument("--policy", default="mpc_ttd", help="baseline name or saved model (default mpc_ttd)")
    parser.add_argument("--seed", type=int, default=0, help="env.reset seed (default 0)")
    parser.add_argument("--crowd-size", type=int, default=16, help="number of people (default 16)")
    parser.add_argument("--position-error", type=_floats, default=0.0, help="[m] (default 0)")
    parser.add_argument("--velocity-error", type=_floats, default=0.0, help="[m/s] (default 0)")
    parser.add_argument("--preset", default="fine", help="fine (default) or paper")
    parser.add_argument("--max-time", type=_floats, default=None, help="episode length [s] (default 20)")
    _crowd_arguments(parser)
    parser.add_argument("--fps", type=_floats, default=None, help="frames per second (default: real time)")
    parser.add_argument("--from", dest="from_dir", default=None, metavar="DIR",
                        help="draw a stored episode of this evaluation directory (ttd-gym evaluate "
                             "--store-trajectories) instead of running one; with --episode")
    parser.add_argument("--episode", default=None, metavar="POLICY/SCENARIO",
                        help="the stored episode to draw, e.g. mpc_ttd/z16-p0.150-v0.050-k0003-s...")
    parser.add_argument("--out", required=True, help="output file, .gif or .mp4")
    return _render


def _stored_frames(directory: str, episode: str | None) -> tuple[list, dict]:
    """The frames of a stored episode (``render --from DIR --episode POLICY/SCENARIO``)."""
    import numpy as np

    from evaluation.trajectories import load_trajectory, scenes, trajectory_path
    from ttd_gym.rendering import CrowdRenderer

    if episode is None:
        raise ConfigError("--from needs --episode POLICY/SCENARIO (the stored episode to draw)")
    policy, slash, scenario = episode.rpartition("/")
    if not slash or not policy or not scenario:
        raise ConfigError(f"--episode must be POLICY/SCENARIO, e.g. mpc_ttd/z16-p0.150-...; got {episode!r}")
    path = trajectory_path(directory, policy, scenario)
    if not path.exists():
        stored = sorted(p.relative_to(Path(directory) / "trajectories").with_suffix("").as_posix()
                        for p in (Path(directory) / "trajectories").glob("*/*.npz"))
        hint = f" (stored: {', '.join(stored[:3])}{', ...' if len(stored) > 3 else ''})" if stored else \
            " (none stored there: evaluate with --store-trajectories)"
        raise ConfigError(f"no stored episode {episode!r} in {directory}{hint}")
    trajectory = load_trajectory(path)
    renderer = CrowdRenderer()
    try:
        frames = [renderer.draw(scene) for scene in scenes(trajectory)]
    finally:
        renderer.close()
    meta = trajectory["meta"]
    collided = bool(trajectory["collision"].any())
    first = float(trajectory["time"][int(np.argmax(trajectory["collision"]))]) if collided else math.nan
    return frames, {"policy": meta["policy"], "preset": meta["preset"], "collided": collided,
                    "time": float(trajectory["time"][-1]), "first": first}


def _render(args: argparse.Namespace) -> int:
    import numpy as np

    import ttd_gym
    from evaluation.episode import run_episode
    from evaluation.scenarios import Scenario
    from ttd_gym.validation import check_choice

    preset = check_choice("--preset", args.preset, ttd_gym.preset_names())
    out = Path(args.out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ConfigError(f"--out must end in .gif or .mp4, got {args.out!r}")
    if suffix == ".mp4":
        try:
            importlib.import_module("imageio_ffmpeg")
        except ImportError:
            raise ConfigError("writing .mp4 needs imageio-ffmpeg (pip install imageio-ffmpeg); or use .gif") from None
    if args.from_dir is None and args.episode is not None:
        raise ConfigError("--episode draws a stored episode: give its evaluation directory with --from DIR")
    if args.from_dir is not None:
        frames, stored = _stored_frames(args.from_dir, args.episode)
        preset = check_choice("the stored episode's preset", stored["preset"], ttd_gym.preset_names())
        outcome = (f"first contact in the step ending at {stored['first']:.2f} s" if stored["collided"]
                   else f"no collision in {stored['time']:.1f} s")
        row = None
    else:
        if args.seed < 0:
            raise ConfigError(f"--seed must be >= 0, got {args.seed}")
        scenario = Scenario(args.crowd_size, args.position_error, args.velocity_error, 0, args.seed)
        frames = []
        env_kwargs = {} if args.max_time is None else {"max_time": args.max_time}
        env_kwargs.update(_crowd_kwargs(args))
        env_kwargs.update(_solver_kwargs(args))
        row = run_episode(args.policy, scenario, preset, env_kwargs, frame_sink=frames.append)
    fps = args.fps if args.fps is not None else 1.0 / ttd_gym.preset(preset).period
    if fps <= 0:
        raise ConfigError(f"--fps must be > 0, got {args.fps}")
    import imageio.v3 as iio

    out.parent.mkdir(parents=True, exist_ok=True)
    stack = np.stack(frames)
    if suffix == ".gif":
        iio.imwrite(out, stack, duration=1000.0 / fps, loop=0)
    else:
        iio.imwrite(out, stack, fps=fps)
    if row is not None:
        outcome = (
            f"collision at {row['collision_time']:.2f} s, {row['relative_velocity']:.2f} m/s"
            if row["collided"]
            else f"no collision in {row['duration']:.1f} s"
        )
    print(f"{out}: {len(frames)} frames; {row['policy'] if row is not None else stored['policy']}: {outcome}")
    return 0


register_subcommand("evaluate", "run policies on the scenario grid, write results and a report", _build_evaluate)
register_subcommand("report", "re-draw report.md and its figures from saved results", _build_report)
register_subcommand("repair", "move the invalid lines of episodes.csv to episodes.rejected.csv", _build_repair)
register_subcommand("render", "draw one episode to a GIF or MP4", _build_render)
register_subcommand("train", "train PPO/SAC on top of an MPC (needs ttd-gym[rl])", "agents.cli:build_train")


# --- entry point ---------------------------------------------------------------------------------


def _selected(argv: Sequence[str]) -> str | None:
    for token in argv:
        if not token.startswith("-"):
            return token
    return None


def build_parser(selected: str | None = None) -> tuple[argparse.ArgumentParser, dict[str, Handler]]:
    """The parser with every subcommand; lazy ones are built only if ``selected``."""
    parser = argparse.ArgumentParser(
        prog="ttd-gym", description="Time to Danger vs Passive Safety: evaluation command line."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    handlers: dict[str, Handler] = {}
    for name, (text, builder) in SUBCOMMANDS.items():
        handlers[name] = builder(sub.add_parser(name, help=text, description=text))
    for name, (text, entry_point) in LAZY_SUBCOMMANDS.items():
        subparser = sub.add_parser(name, help=text, description=text)
        if name == selected:
            handlers[name] = _load(entry_point)(subparser)
    return parser, handlers


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser, handlers = build_parser(_selected(argv))
        args = parser.parse_args(argv)
        return int(handlers[args.command](args) or 0)
    except ConfigError as error:
        print(f"ttd-gym: error: {error}", file=sys.stderr)
        return 2
    except (TTDGymError, LexError) as error:
        print(f"ttd-gym: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("ttd-gym: interrupted; finished episodes are saved, rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
