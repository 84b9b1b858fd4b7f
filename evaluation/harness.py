"""The evaluation harness: every (policy, scenario) episode, in parallel, resumable.

:func:`evaluate` runs each policy on each scenario and returns one row per pair, sorted by key.
With ``out``, rows are appended to ``out/episodes.csv`` as episodes finish (see
:mod:`evaluation.results`), so that a run stopped by Ctrl-C or killed resumes where it stopped:
finished keys are skipped, nothing is repeated, nothing finished is lost. ``out/run.json``
records the run's metadata (commit, time taken, preset, sample size), session by session.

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
import subprocess
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from evaluation.episode import policy_name, resolve_policy, run_episode
from evaluation.results import COLUMNS, ResultStore, key_of, rows_to_frame, sort_results
from evaluation.scenarios import Scenario
from ttd_gym.errors import ConfigError, TTDGymError
from ttd_gym.validation import check_choice, check_int

__all__ = ["EXECUTORS", "EpisodeError", "Task", "evaluate", "policy_labels", "write_run_json"]

EXECUTORS: tuple[str, ...] = ("local", "ray", "serial")

#: ``runner(policy_spec, scenario, preset, env_kwargs, *, controller, name) -> row``
Runner = Callable[..., dict]

# Environment variables that keep each worker's numerical libraries single-threaded: the pool
# already uses every core, and nested BLAS threads only compete with it.
_SINGLE_THREAD = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


class EpisodeError(TTDGymError, RuntimeError):
    """One or more episodes raised; the others' rows were saved and a rerun retries the failed."""


@dataclass(frozen=True)
class Task:
    """One episode to run: a policy (its recorded name and its spec) on a scenario."""

    name: str
    spec: Any
    scenario: Scenario
    preset: str

    @property
    def key(self) -> tuple[str, str, str]:
        """The (policy, preset, scenario id) key of the row this task produces."""
        return (self.name, self.preset, self.scenario.id)


def _run_task(
    runner: Runner,
    task: Task,
    env_kwargs: Mapping[str, Any] | None,
    controller: str | None,
) -> dict:
    """Run one task (in a worker) and check that the row is the one asked for."""
    row = runner(task.spec, task.scenario, task.preset, env_kwargs, controller=controller, name=task.name)
    missing = [c for c in COLUMNS if c not in row]
    if missing:
        raise ConfigError(f"the episode runner returned a row without columns {missing}")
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
        if any(c in name for c in ",\n\r\""):
            raise ConfigError(f"policy name {name!r} must not contain commas, quotes or newlines")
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


def write_run_json(out: Path, session: dict[str, Any]) -> dict[str, Any]:
    """Add or update ``session`` (matched on its ``session`` id) in ``out/run.json``; return it.

    The top level repeats the latest session's settings and sums the wall time of all sessions.
    """
    path = out / "run.json"
    data: dict[str, Any] = {}
    if path.exists():
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError:
            data = {}
    sessions = [s for s in data.get("sessions", []) if s.get("session") != session["session"]]
    sessions.append(session)
    latest = {k: v for k, v in session.items() if k not in ("session", "started", "finished", "elapsed_s", "status")}
    data = {
        **latest,
        "status": session["status"],
        "elapsed_s": sum(float(s.get("elapsed_s", 0.0)) for s in sessions),
        "sessions": sessions,
    }
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return data


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# --- executors: each yields (task, row, error) as episodes finish ------------------------------


def _serial(tasks: list[Task], runner: Runner, env_kwargs: Any, controller: Any, workers: int) -> Iterator:
    for task in tasks:
        try:
            row = _run_task(runner, task, env_kwargs, controller)
        except Exception as error:  # noqa: BLE001 - reported with the task, the run goes on
            yield task, None, error
        else:
            yield task, row, None


@contextlib.contextmanager
def _single_threaded_children() -> Iterator[None]:
    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD}
    for k, v in _SINGLE_THREAD.items():
        os.environ.setdefault(k, v)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _local(tasks: list[Task], runner: Runner, env_kwargs: Any, controller: Any, workers: int) -> Iterator:
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    context = multiprocessing.get_context("spawn")
    with _single_threaded_children():
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
        try:
            futures = {pool.submit(_run_task, runner, t, env_kwargs, controller): t for t in tasks}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    error = future.exception()
                    if isinstance(error, KeyboardInterrupt):
                        raise error
                    yield futures[future], (None if error else future.result()), error
        finally:
            pool.shutdown(wait=False, cancel_futures=True)


def _ray(tasks: list[Task], runner: Runner, env_kwargs: Any, controller: Any, workers: int) -> Iterator:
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
        remote = ray.remote(num_cpus=1)(_run_task)
        runner_ref = ray.put(runner)
        refs = {remote.remote(runner_ref, t, env_kwargs, controller): t for t in tasks}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        row = ray.get(ref)
                    except ray.exceptions.RayTaskError as error:
                        cause = error.as_instanceof_cause()
                        if isinstance(cause, KeyboardInterrupt):
                            raise KeyboardInterrupt from None
                        yield refs[ref], None, cause
                    else:
                        yield refs[ref], row, None
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()


_EXECUTOR_FUNCTIONS = {"local": _local, "ray": _ray, "serial": _serial}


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
) -> pd.DataFrame:
    """Run every policy on every scenario; one row per (policy, scenario), sorted by key.

    Args:
        policies: a policy spec (see :mod:`evaluation.episode`), a sequence of them, or a mapping
            ``{name: spec}`` that names them.
        scenarios: the scenarios (e.g. :func:`evaluation.scenarios.paper_grid`).
        preset: the discretisation preset, ``"fine"`` or ``"paper"``.
        out: a directory for ``episodes.csv`` and ``run.json``; rows already there are reused
            (resume). ``None``: results are kept in memory only.
        executor: ``"local"`` (process pool), ``"ray"`` or ``"serial"``.
        workers: processes (``local``) or CPUs (a Ray instance started here); all cores if None.
        progress: show a tqdm progress bar with ETA (on stderr).
        env_kwargs: extra environment keyword arguments (e.g. ``{"max_time": 5.0}``).
        controller: env controller for policies without a ``controller`` attribute.
        metadata: extra entries for ``run.json`` (e.g. the grid's ``crowds_per_condition``).
        runner: the function that runs one episode (default :func:`run_episode`); it must be
            picklable for the ``local`` and ``ray`` executors.

    Returns:
        The rows of these (policy, preset, scenario) keys, in the order of
        :data:`evaluation.results.SORT_COLUMNS`, columns as in :data:`evaluation.results.COLUMNS`.

    Raises:
        ConfigError: bad arguments. EpisodeError: some episodes raised (the rest are saved).
        KeyboardInterrupt: re-raised after the finished rows are saved.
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
    env_kwargs = dict(env_kwargs or {})
    pairs = policy_labels(policies)
    tasks = [Task(name, spec, s, preset) for name, spec in pairs for s in scenarios]
    wanted = {t.key for t in tasks}

    store = ResultStore(Path(out) / "episodes.csv") if out is not None else None
    rows: list[dict] = []
    done_keys: set[tuple[str, str, str]] = set()
    if store is not None:
        existing = store.open()
        done_keys = {key_of(r) for r in existing.to_dict("records")}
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
        "python": platform.python_version(),
        "ttd_gym": ttd_gym.__version__,
        **dict(metadata or {}),
    }

    def record(status: str, completed: int) -> None:
        if out is not None:
            write_run_json(
                Path(out),
                {
                    **session,
                    "status": status,
                    "completed_this_session": completed,
                    "finished": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                    "elapsed_s": round(time.perf_counter() - clock, 3),
                },
            )

    failures: list[tuple[Task, BaseException]] = []
    completed = 0
    status = "error"
    record("running", 0)
    bar = tqdm(
        total=len(tasks),
        initial=len(tasks) - len(todo),
        desc=f"evaluate ({preset})",
        unit="ep",
        disable=not progress,
        dynamic_ncols=True,
    )
    run = _EXECUTOR_FUNCTIONS[executor]
    iterator = run(todo, runner, env_kwargs, controller, min(n_workers, len(todo))) if todo else iter(())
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
        status = "failed" if failures else "complete"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    finally:
        close = getattr(iterator, "close", None)
        if close is not None:
            close()
        bar.close()
        if store is not None:
            store.close()
        record(status, completed)

    if failures:
        task, error = failures[0]
        raise EpisodeError(
            f"{len(failures)} episode(s) failed and were not recorded (a rerun retries them); first: "
            f"policy {task.name!r} on {task.scenario.id}: {type(error).__name__}: {error}"
        ) from error

    if store is not None:
        table = store.read()
    else:
        table = rows_to_frame(rows)
    keys = list(zip(table["policy"], table["preset"], table["scenario"], strict=True))
    table = table[[k in wanted for k in keys]]
    return sort_results(table)
