"""The evaluation harness: every (policy, scenario) episode, in parallel, resumable.

:func:`evaluate` runs each policy on each scenario and returns one row per pair, sorted by key.
With ``out``, rows are appended to ``out/episodes.csv`` as episodes finish (see
:mod:`evaluation.results`), so that a run stopped by Ctrl-C or killed resumes where it stopped:
finished keys are skipped, nothing is repeated, nothing finished is lost. ``out/run.json``
records the run's metadata (commit, time taken, preset, sample size), session by session.

Interruption: the first SIGINT (Ctrl-C) stops new episodes from starting; the running ones
finish and are saved, then :class:`KeyboardInterrupt` is raised (CLI: exit 130). A second SIGINT
abandons the running episodes at once. An error in this process (e.g. a full disk) terminates the
workers. ``out`` is locked (:mod:`evaluation.lock`) for the duration of the run.

Executors: ``"local"`` (default, a process pool of ``workers`` processes, all cores by default,
started with the ``spawn`` method), ``"ray"`` (tasks on a Ray cluster, the local one started if
none is connected; needs ``pip install ttd-gym[ray]``) and ``"serial"`` (in this process, for
debugging). Episodes are deterministic functions of (policy, preset, scenario), so the table is the
same whatever the executor, the number of workers or the interruptions, except ``wall_time``.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from evaluation import environment as _environment
from evaluation.episode import (
    ENV_ID,
    _controller_of,
    merged_env_kwargs,
    policy_name,
    resolve_policy,
    run_episode,
)
from evaluation.errors import EvaluationError, StorageError, WorkerDiedError
from evaluation.lock import DirectoryLock
from evaluation.results import SCHEMA, ResultStore, key_of, load_results, rows_to_frame, sort_results
from evaluation.scenarios import Scenario
from evaluation.settings import digest, episode_settings, policy_identity, standard_json
from ttd_gym.errors import ConfigError
from ttd_gym.threads import single_threaded_children
from ttd_gym.validation import check_choice, check_int

__all__ = ["AFTER_CONTACT", "EXECUTORS", "EpisodeError", "Task", "evaluate", "policy_labels", "write_run_json"]

EXECUTORS: tuple[str, ...] = ("local", "ray", "serial")
#: What an episode does at a contact: ``"stop"`` (the paper's protocol) or ``"continue"``.
AFTER_CONTACT: tuple[str, ...] = ("stop", "continue")

#: ``runner(policy_spec, scenario, preset, env_kwargs, *, controller, name) -> row``
Runner = Callable[..., dict]

class EpisodeError(EvaluationError, RuntimeError):
    """One or more episodes raised; the others' rows were saved and a rerun retries the failed."""


@dataclass(frozen=True)
class Task:
    """One episode to run: a policy (its recorded name and its spec) on a scenario."""

    name: str
    spec: Any
    scenario: Scenario
    preset: str
    settings: str = ""
    trajectory: str = ""  # where to store the episode's trajectory ("" = not stored)

    @property
    def key(self) -> tuple[str, str, str, str]:
        """The (policy, preset, scenario id, settings) key of the row this task produces."""
        return (self.name, self.preset, self.scenario.id, self.settings)

    def describe(self) -> str:
        """``policy 'x' on <scenario id>``, for messages."""
        return f"policy {self.name!r} on {self.scenario.id}"


_RUNNER_COLUMNS = tuple(c.name for c in SCHEMA if c.required)  # the others have defaults


def _run_task(
    runner: Runner,
    task: Task,
    env_kwargs: Mapping[str, Any] | None,
    controller: str | None,
) -> dict:
    """Run one task (in a worker) and check that the row is the one asked for."""
    extra = {"trajectory_path": task.trajectory} if task.trajectory else {}
    row = runner(task.spec, task.scenario, task.preset, env_kwargs, controller=controller, name=task.name, **extra)
    missing = [c for c in _RUNNER_COLUMNS if c not in row]
    if missing:
        raise ConfigError(f"the episode runner returned a row without columns {missing}")
    row = {**row, "settings": task.settings}
    if key_of(row) != task.key:
        raise ConfigError(f"the episode runner returned the row {key_of(row)} for the task {task.key}")
    return row


def policy_labels(policies: Any) -> list[tuple[str, Any]]:
    """``[(name, spec), ...]`` of a policy spec, a sequence of specs or a ``{name: spec}`` mapping.

    Names of unlabelled specs are the resolved policies' ``name``; they must be unique.
    """
    if isinstance(policies, Mapping):
        pairs = []
        for label, spec in policies.items():
            if not isinstance(label, str) or not label:
                raise ConfigError(f"policy labels must be non-empty strings, got {label!r}")
            pairs.append((label, spec))
    else:
        if isinstance(policies, (str, os.PathLike)) or not isinstance(policies, Sequence):
            policies = [policies]
        pairs = [(policy_name(resolve_policy(spec)), spec) for spec in policies]
    if not pairs:
        raise ConfigError("no policy to evaluate")
    names = [name for name, _ in pairs]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ConfigError(
            f"several policies are named {repeated}: pass a mapping {{label: policy}} to tell them apart"
        )
    for name in names:
        if any(c in name for c in ",\n\r\"") or name != name.strip():
            raise ConfigError(f"policy name {name!r} must not contain commas, quotes, newlines or edge spaces")
    return pairs


def _git_commit() -> dict[str, Any]:
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10
        )
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=root,
            capture_output=True,
            text=True,
            timeout=10,
        )
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    if commit.returncode != 0:
        return {"commit": None, "dirty": None}
    return {"commit": commit.stdout.strip(), "dirty": bool(status.stdout.strip())}


def _read_run_json(out: Path) -> dict[str, Any]:
    path = out / "run.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def write_run_json(out: Path, session: dict[str, Any]) -> dict[str, Any]:
    """Add or update ``session`` (matched on its ``session`` id) in ``out/run.json``; return it.

    The top level repeats the latest session's settings and sums the wall time of all sessions.
    Written atomically through a temporary file private to this process, as standard JSON (no
    ``Infinity``/``NaN`` tokens: non-finite floats become the strings ``"inf"``/``"nan"``).
    """
    path = out / "run.json"
    data = _read_run_json(out)
    sessions = [s for s in data.get("sessions", []) if isinstance(s, dict) and s.get("session") != session["session"]]
    sessions.append(session)
    latest = {k: v for k, v in session.items() if k not in ("session", "started", "finished", "elapsed_s", "status", "error")}
    data = {
        **latest,
        "status": session["status"],
        "elapsed_s": sum(float(s.get("elapsed_s", 0.0)) for s in sessions),
        "sessions": sessions,
    }
    text = json.dumps(standard_json(data), indent=2, sort_keys=True, allow_nan=False) + "\n"
    tmp = path.with_name(f".run.json.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as error:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise StorageError(f"cannot write {path}: {error.strerror or error}") from error
    return data


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class _Stop:
    """Set by the first SIGINT: no new episode starts; the second raises KeyboardInterrupt."""

    def __init__(self) -> None:
        self.requested = False
        self.running = 0

    def __call__(self, signum: int, frame: Any) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        print(
            f"\nttd-gym: interrupted: no new episode starts; waiting for the {self.running} running "
            "one(s) to finish and be saved (Ctrl-C again to abandon them)",
            file=sys.stderr,
        )


@contextlib.contextmanager
def _sigint_handler(stop: _Stop) -> Iterator[None]:
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


# --- executors: each yields (task, row, error) as episodes finish ------------------------------
#
# Each keeps at most ``workers`` episodes in flight and starts none once ``stop.requested``.


def _serial(tasks: list[Task], runner: Runner, env_kwargs: Any, controller: Any, workers: int, stop: _Stop) -> Iterator:
    for task in tasks:
        if stop.requested:
            return
        stop.running = 1
        try:
            row = _run_task(runner, task, env_kwargs, controller)
        except Exception as error:  # noqa: BLE001 - reported with the task, the run goes on
            yield task, None, error
        else:
            yield task, row, None
        finally:
            stop.running = 0


def _ignore_sigint() -> None:
    """Worker initializer: Ctrl-C is the main process's to handle (it stops the run cleanly)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _terminate(pool: Any) -> None:
    processes = list(getattr(pool, "_processes", {}).values())
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(timeout=2)


#: A pool whose worker died is replaced at most this many times in one run.
MAX_POOL_RESTARTS = 3


def _local(tasks: list[Task], runner: Runner, env_kwargs: Any, controller: Any, workers: int, stop: _Stop) -> Iterator:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    from baselines import warm_up

    seconds = warm_up(parallel=True)  # the workers load numba's cache
    if seconds > 3.0:
        print(f"ttd-gym: compiled the solver and geometry kernels in {seconds:.0f} s (the first run "
              "of an installation; later runs load numba's cache)", file=sys.stderr)
    context = multiprocessing.get_context("spawn")
    queue = list(reversed(tasks))
    restarts = 0
    with single_threaded_children():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_ignore_sigint)
        running: dict[Any, Task] = {}
        clean = False
        try:
            while True:
                while queue and not stop.requested and len(running) < workers:
                    task = queue.pop()
                    running[pool.submit(_run_task, runner, task, env_kwargs, controller)] = task
                stop.running = len(running)
                if not running:
                    break
                done, _ = wait(running, timeout=0.2, return_when=FIRST_COMPLETED)
                broken = False
                for future in done:
                    task = running.pop(future)
                    error = future.exception()
                    if isinstance(error, BrokenProcessPool):
                        broken = True
                        running[future] = task  # reported below with the others
                        continue
                    yield task, (None if error else future.result()), error
                if broken:
                    victims = list(running.values())
                    running.clear()
                    names = "; ".join(t.describe() for t in victims)
                    for task in victims:
                        yield task, None, WorkerDiedError(
                            f"a worker process died (killed, out of memory or a native crash) while "
                            f"running {len(victims)} episode(s): {names}; which one caused it is unknown"
                        )
                    _terminate(pool)
                    pool.shutdown(wait=False, cancel_futures=True)
                    restarts += 1
                    if restarts > MAX_POOL_RESTARTS:
                        for task in reversed(queue):
                            yield task, None, WorkerDiedError(
                                f"not started: worker processes died {restarts} times in this run"
                            )
                        queue.clear()
                        break
                    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_ignore_sigint)
            clean = True
        finally:
            if clean:
                pool.shutdown(wait=True)
            else:  # an error here or a second Ctrl-C: nothing more is worth waiting for
                _terminate(pool)
                pool.shutdown(wait=False, cancel_futures=True)


def _ray(tasks: list[Task], runner: Runner, env_kwargs: Any, controller: Any, workers: int, stop: _Stop) -> Iterator:
    try:
        import ray
    except ImportError as error:
        raise ConfigError(
            "executor='ray' needs Ray: pip install 'ttd-gym[ray]' (or use executor='local')"
        ) from error
    started = False
    if not ray.is_initialized():
        ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        capacity = max(int(ray.cluster_resources().get("CPU", workers)), 1)
        remote = ray.remote(num_cpus=1)(_run_task)
        runner_ref = ray.put(runner)
        queue = list(reversed(tasks))
        refs: dict[Any, Task] = {}
        try:
            while True:
                while queue and not stop.requested and len(refs) < capacity:
                    task = queue.pop()
                    refs[remote.remote(runner_ref, task, env_kwargs, controller)] = task
                stop.running = len(refs)
                if not refs:
                    break
                done, _ = ray.wait(list(refs), num_returns=1, timeout=0.2)
                for ref in done:
                    task = refs.pop(ref)
                    try:
                        row = ray.get(ref)
                    except ray.exceptions.RayTaskError as error:
                        cause = error.as_instanceof_cause()
                        if isinstance(cause, KeyboardInterrupt):
                            raise KeyboardInterrupt from None
                        yield task, None, cause
                    except ray.exceptions.RayError as error:
                        yield task, None, WorkerDiedError(f"the Ray worker running {task.describe()} failed: {error}")
                    else:
                        yield task, row, None
        finally:
            for ref in refs:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()


_EXECUTOR_FUNCTIONS = {"local": _local, "ray": _ray, "serial": _serial}


def _check_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise ConfigError(f"out {os.fspath(out)!r} is an existing file, not a directory: choose a directory")
    for parent in out.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"out {os.fspath(out)!r} lies under the file {os.fspath(parent)!r}")
            break


def _check_env_kwargs(env_kwargs: Mapping[str, Any], preset: str, controllers: set[str]) -> None:
    """Build the environment once per controller so that a bad env argument fails before any work."""
    import gymnasium

    import ttd_gym  # noqa: F401  (registers the environment)

    for reserved in ("controller", "preset", "crowd_size", "position_error", "velocity_error", "render_mode"):
        if reserved in env_kwargs:
            raise ConfigError(
                f"env_kwargs must not set {reserved!r}: the harness sets it from the policy, the "
                "preset argument and the scenario"
            )
    for controller in sorted(controllers):
        try:
            env = gymnasium.make(ENV_ID, controller=controller, preset=preset, **env_kwargs)
        except TypeError as error:
            raise ConfigError(f"bad env_kwargs {dict(env_kwargs)!r}: {error}") from None
        env.close()


def _describe_settings(settings: Mapping[str, Any] | None) -> str:
    if settings is None:
        return "settings not recorded (rows written before ttd-gym recorded them)"
    return json.dumps(settings, sort_keys=True)


def _check_settings(out: Path, existing: pd.DataFrame, wanted: Mapping[tuple[str, str], tuple[str, dict]]) -> None:
    """Refuse to add rows next to rows of the same (policy, preset) made with other settings."""
    if existing.empty:
        return
    known: dict[str, Any] = {}
    for session in _read_run_json(out).get("sessions", []):
        if isinstance(session, dict) and isinstance(session.get("settings"), dict):
            known.update(session["settings"])
    groups = existing.groupby(["policy", "preset"])["settings"].unique()
    for (name, preset), digests in groups.items():
        if (name, preset) not in wanted:
            continue
        mine, description = wanted[(name, preset)]
        others = [d for d in digests if d != mine]
        if others:
            theirs = others[0]
            count = int(((existing["policy"] == name) & (existing["preset"] == preset) & (existing["settings"] == theirs)).sum())
            raise ConfigError(
                f"{out / 'episodes.csv'} holds {count} episode(s) of policy {name!r} (preset {preset}) made "
                f"with other settings: {_describe_settings(known.get(theirs) if theirs else None)}; this run's "
                f"settings: {_describe_settings(description)}. Use another --out directory (or remove "
                "that directory's episodes.csv) rather than mixing them"
            )


def _warn_other_environment(out: Path, now: Mapping[str, Any]) -> None:
    """Say on stderr when the episodes already in ``out`` were made on another machine or
    library stack than this run's (recorded per session since 2026-12-24): the table then mixes
    stacks, whose episodes can differ in their last bits and, on the `paper` preset, in outcome
    (docs/evaluation.md). A warning, not a refusal: the mix is legitimate, only worth knowing."""
    seen: list[str] = []
    for session in _read_run_json(out).get("sessions", []):
        if not (isinstance(session, dict) and isinstance(session.get("environment"), dict)):
            continue
        if not session.get("completed_this_session"):
            continue
        for change in _environment.differences(session["environment"], now):
            if change not in seen:
                seen.append(change)
    if seen:
        print(f"ttd-gym: warning: {out} holds episodes made on another machine or library stack "
              f"({'; '.join(seen)}); episodes can differ in their last bits across stacks, and on "
              "the paper preset in outcome (docs/evaluation.md, 'Reproducing results on another "
              "machine'); run.json records each session's stack", file=sys.stderr)


def evaluate(
    policies: Any,
    scenarios: Sequence[Scenario],
    *,
    preset: str = "fine",
    out: str | os.PathLike | None = None,
    executor: str = "local",
    workers: int | None = None,
    progress: bool = True,
    env_kwargs: Mapping[str, Any] | None = None,
    controller: str | None = None,
    metadata: Mapping[str, Any] | None = None,
    runner: Runner = run_episode,
    after_contact: str = "stop",
    store_trajectories: bool = False,
) -> pd.DataFrame:
    """Run every policy on every scenario; one row per (policy, scenario), sorted by key.

    Args:
        policies: a policy spec (see :mod:`evaluation.episode`), a sequence of them, or a mapping
            ``{name: spec}`` that names them.
        scenarios: the scenarios (e.g. :func:`evaluation.scenarios.paper_grid`).
        preset: the discretisation preset, ``"fine"`` or ``"paper"``.
        out: a directory for ``episodes.csv`` and ``run.json``; rows already there are reused
            (resume) if they were made with the same settings (:mod:`evaluation.settings`),
            otherwise ConfigError. ``None``: results are kept in memory only.
        executor: ``"local"`` (process pool), ``"ray"`` or ``"serial"``.
        workers: processes (``local``) or CPUs (a Ray instance started here); all cores if None.
        progress: show a tqdm progress bar with ETA (on stderr).
        env_kwargs: extra environment keyword arguments (e.g. ``{"max_time": 5.0}``); with the
            default runner they are checked by building the environment before any episode.
        controller: env controller for policies without a ``controller`` attribute.
        metadata: extra entries for ``run.json`` (e.g. the grid's ``crowds_per_condition``); a
            ``base_seed`` entry is also part of the episodes' settings.
        runner: the function that runs one episode (default :func:`run_episode`); it must be
            picklable for the ``local`` and ``ray`` executors.
        after_contact: ``"stop"`` (default: an episode ends at its first contact, the paper's
            protocol) or ``"continue"`` (it runs to the time limit through every contact, and the
            rows count the contacts, their total time and the worst closing speed). Continue is the
            env argument ``continue_after_collision=True``, so its rows carry other settings than
            stop rows and never mix with them in one directory.
        store_trajectories: also write each episode run to
            ``out/trajectories/<policy>/<scenario id>.npz`` (:mod:`evaluation.trajectories`; needs
            ``out``; episodes resumed from an earlier run are not re-run, so have none unless that
            run stored them; the runner must accept ``trajectory_path``).

    Returns:
        The rows of these (policy, preset, scenario, settings) keys, in the order of
        :data:`evaluation.results.SORT_COLUMNS`, columns as in :data:`evaluation.results.COLUMNS`.

    Raises:
        ConfigError: bad arguments, or ``out`` holds rows made with other settings.
        EpisodeError: some episodes raised (the rest are saved). StorageError: ``out`` cannot be
        written (``run.json`` records the failure). RunLockedError: another run uses ``out``.
        KeyboardInterrupt: re-raised after the finished (and the running) episodes are saved.
    """
    from tqdm.auto import tqdm

    import ttd_gym

    preset = check_choice("preset", preset, ttd_gym.preset_names())
    executor = check_choice("executor", executor, EXECUTORS)
    n_workers = _cpu_count() if workers is None else check_int("workers", workers, minimum=1)
    scenarios = list(scenarios)
    if not scenarios:
        raise ConfigError("no scenario to evaluate")
    for s in scenarios:
        if not isinstance(s, Scenario):
            raise ConfigError(f"scenarios must be evaluation.scenarios.Scenario objects, got {s!r}")
    ids = [s.id for s in scenarios]
    if len(set(ids)) != len(ids):
        raise ConfigError("the scenarios contain duplicates")
    if env_kwargs is not None and not isinstance(env_kwargs, Mapping):
        raise ConfigError(f"env_kwargs must be a dict or None, got {env_kwargs!r}")
    env_kwargs = dict(env_kwargs or {})
    after_contact = check_choice("after_contact", after_contact, AFTER_CONTACT)
    if "continue_after_collision" in env_kwargs:
        raise ConfigError(
            "env_kwargs must not set 'continue_after_collision': pass after_contact='continue' (or 'stop')"
        )
    if after_contact == "continue":
        env_kwargs["continue_after_collision"] = True
    out_path = Path(out) if out is not None else None
    if out_path is not None:
        _check_out(out_path)
    if not isinstance(store_trajectories, bool):
        raise ConfigError(f"store_trajectories must be True or False, got {store_trajectories!r}")
    if store_trajectories and out_path is None:
        raise ConfigError("store_trajectories=True needs an out directory to store them in")
    metadata = dict(metadata or {})
    base_seed = metadata.get("base_seed")
    pairs = policy_labels(policies)
    settings: dict[tuple[str, str], tuple[str, dict]] = {}
    controllers: set[str] = set()
    for name, spec in pairs:
        policy = resolve_policy(spec)
        runs_on = _controller_of(policy, controller)
        controllers.add(runs_on)
        description = episode_settings(policy_identity(spec, policy), runs_on, merged_env_kwargs(policy, env_kwargs),
                                       base_seed)
        settings[(name, preset)] = (digest(description), description)
    if runner is run_episode:
        _check_env_kwargs(env_kwargs, preset, controllers)
    def where(name: str, scenario: Scenario) -> str:
        if not store_trajectories:
            return ""
        from evaluation.trajectories import trajectory_path

        return os.fspath(trajectory_path(out_path, name, scenario.id))  # type: ignore[arg-type]

    tasks = [Task(name, spec, s, preset, settings[(name, preset)][0], where(name, s))
             for name, spec in pairs for s in scenarios]
    wanted = {t.key for t in tasks}

    lock = DirectoryLock(out_path) if out_path is not None else None
    if lock is not None:
        try:
            out_path.mkdir(parents=True, exist_ok=True)  # type: ignore[union-attr]
        except OSError as error:
            raise StorageError(f"cannot create the output directory {out_path}: {error.strerror or error}") from error
        lock.acquire()
    try:
        return _evaluate_locked(
            tasks, wanted, pairs, settings, scenarios, preset, out_path, executor, n_workers,
            progress, env_kwargs, controller, metadata, runner, tqdm,
        )
    finally:
        if lock is not None:
            lock.release()


def _evaluate_locked(
    tasks: list[Task],
    wanted: set[tuple[str, str, str, str]],
    pairs: list[tuple[str, Any]],
    settings: Mapping[tuple[str, str], tuple[str, dict]],
    scenarios: list[Scenario],
    preset: str,
    out: Path | None,
    executor: str,
    n_workers: int,
    progress: bool,
    env_kwargs: dict[str, Any],
    controller: str | None,
    metadata: Mapping[str, Any],
    runner: Runner,
    tqdm: Any,
) -> pd.DataFrame:
    import ttd_gym

    store = ResultStore(out / "episodes.csv") if out is not None else None
    rows: list[dict] = []
    done_keys: set[tuple[str, str, str, str]] = set()
    stack = _environment.describe()
    if store is not None:
        if store.path.exists():
            _check_settings(out, load_results(store.path), settings)  # type: ignore[arg-type]
        existing = store.open()
        done_keys = {key_of(r) for r in existing.to_dict("records")}
        if done_keys:
            _warn_other_environment(out, stack)  # type: ignore[arg-type]
    # crowd index first (stable: grid order within an index), so that a run stopped part way
    # leaves every condition with (nearly) the same number of crowds: a balanced sample
    todo = sorted((t for t in tasks if t.key not in done_keys),
                  key=lambda t: t.scenario.crowd_index)

    started_at = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    clock = time.perf_counter()
    session = {
        **_git_commit(),
        "session": uuid.uuid4().hex,
        "started": started_at,
        "preset": preset,
        "policies": [name for name, _ in pairs],
        "n_scenarios": len(scenarios),
        "n_episodes": len(tasks),
        "resumed_with": len(tasks) - len(todo),
        "executor": executor,
        "workers": n_workers,
        "env_kwargs": env_kwargs,
        "settings": {d: description for d, description in settings.values()},
        "python": platform.python_version(),
        "ttd_gym": ttd_gym.__version__,
        "environment": stack,
        **dict(metadata),
    }

    def record(status: str, completed: int, error: BaseException | None = None) -> None:
        if out is not None:
            write_run_json(
                out,
                {
                    **session,
                    "status": status,
                    "completed_this_session": completed,
                    "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                    "elapsed_s": round(time.perf_counter() - clock, 3),
                    **({"error": f"{type(error).__name__}: {error}"} if error is not None else {}),
                },
            )

    failures: list[tuple[Task, BaseException]] = []
    completed = 0
    status = "error"
    problem: BaseException | None = None
    stop = _Stop()
    try:
        record("running", 0)
    except StorageError:
        if store is not None:
            store.close()
        raise
    bar = tqdm(
        total=len(tasks),
        initial=len(tasks) - len(todo),
        desc=f"evaluate ({preset})",
        unit="ep",
        disable=not progress,
        dynamic_ncols=True,
    )
    run = _EXECUTOR_FUNCTIONS[executor]
    with _sigint_handler(stop):
        iterator = run(todo, runner, env_kwargs, controller, min(n_workers, len(todo)), stop) if todo else iter(())
        try:
            for task, row, error in iterator:
                if error is not None:
                    failures.append((task, error))
                    bar.set_postfix(failed=len(failures))
                    continue
                if store is not None:
                    store.append(row)
                else:
                    rows.append(row)
                completed += 1
                bar.update(1)
            if stop.requested:
                raise KeyboardInterrupt
            status = "failed" if failures else "complete"
        except KeyboardInterrupt:
            status = "interrupted"
            raise
        except BaseException as error:
            problem = error
            raise
        finally:
            close = getattr(iterator, "close", None)
            if close is not None:
                close()
            bar.close()
            if store is not None:
                store.close()
            try:
                record(status, completed, problem)
            except StorageError as error:
                if problem is None:
                    raise
                print(f"ttd-gym: also failed to record the failure in run.json: {error}", file=sys.stderr)

    if failures:
        died = [t for t, e in failures if isinstance(e, WorkerDiedError)]
        task, error = next(((t, e) for t, e in failures if not isinstance(e, WorkerDiedError)), failures[0])
        detail = (
            f"{task.describe()}: {type(error).__name__}: {error}"
            if not isinstance(error, WorkerDiedError)
            else f"{error}"
        )
        extra = f"; {len(died)} of them because a worker process died" if died and not isinstance(error, WorkerDiedError) else ""
        raise EpisodeError(
            f"{len(failures)} episode(s) failed and were not recorded (a rerun retries them){extra}; first: {detail}"
        ) from error

    if store is not None:
        table = store.read()
    else:
        table = rows_to_frame(rows)
    keys = list(zip(table["policy"], table["preset"], table["scenario"], table["settings"], strict=True))
    table = table[[k in wanted for k in keys]]
    return sort_results(table)
