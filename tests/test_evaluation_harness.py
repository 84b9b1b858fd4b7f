"""The evaluation harness: scenarios, storage, resume, executors (with a synthetic episode runner).

The synthetic runner stands in for the simulator so that the harness logic (keys, storage,
resume, executors) is tested fast and independently of the environment; the end-to-end tests with
the real environment are in ``test_evaluation_cli.py``.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evaluation.harness import EpisodeError, evaluate
from evaluation.results import COLUMNS, SCHEMA, ResultStore, format_row, load_results
from evaluation.scenarios import Scenario, grid, make_scenario, paper_grid, scenario_seed
from ttd_gym.errors import ConfigError

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


class FakePolicy:
    """A picklable policy object; the synthetic runner reads only its name and ``risk``."""

    def __init__(self, name: str, risk: float) -> None:
        self.name = name
        self.risk = risk

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(2), state


def fake_runner(
    spec, scenario, preset, env_kwargs, *, controller=None, name=None,
    sleep=0.0, interrupt_at=None, fail_at=None, die_at=None,
):
    """A deterministic row from (policy, scenario): a function of the seed and the policy only.

    The fault hooks (bind them with functools.partial, so that they are not env settings): sleep
    [s] per episode; at crowd index ``interrupt_at`` raise KeyboardInterrupt, at ``fail_at``
    raise RuntimeError, at ``die_at`` kill the worker process (``os._exit``).
    """
    if sleep:
        time.sleep(sleep)
    if interrupt_at == scenario.crowd_index:
        raise KeyboardInterrupt
    if fail_at == scenario.crowd_index:
        raise RuntimeError("synthetic failure")
    if die_at == scenario.crowd_index and spec.name == "beta":
        os._exit(3)
    rng = np.random.default_rng([scenario.seed, len(spec.name)])
    collided = bool(rng.random() < spec.risk * scenario.crowd_size / 32)
    t = float(rng.uniform(5, 20)) if collided else math.nan
    return {
        "policy": name or spec.name,
        "preset": preset,
        "scenario": scenario.id,
        "crowd_size": scenario.crowd_size,
        "position_error": scenario.position_error,
        "velocity_error": scenario.velocity_error,
        "crowd_index": scenario.crowd_index,
        "seed": scenario.seed,
        "collided": collided,
        "collision_time": t,
        "relative_velocity": float(rng.uniform(0, 1)) if collided else math.nan,
        "robot_speed": float(rng.uniform(0, 0.5)) if collided else math.nan,
        "normal_speed": float(rng.uniform(0, 1)) if collided else math.nan,
        "min_distance": 0.0 if collided else float(rng.uniform(0.1, 3)),
        "distance_walked": float(rng.uniform(0, 10)),
        "mean_speed": float(rng.uniform(0, 0.5)),
        "mean_ttd": float(rng.uniform(0, 1.6)),
        "min_ttd": float(rng.uniform(0, 1.6)) if collided else math.inf,
        "fallbacks": int(rng.integers(0, 5)),
        "solver_failures": 0,
        "solver_retries": 0.0,
        "episode_length": 200,
        "duration": t if collided else 20.0,
        "wall_time": time.perf_counter() % 1.0,
    }


POLICIES = [FakePolicy("alpha", 0.5), FakePolicy("beta", 0.3)]


def small_grid(k: int = 2) -> list[Scenario]:
    return paper_grid(k, crowd_sizes=(8, 32), position_errors=(0.0, 0.3), velocity_errors=(0.1,))


def deterministic(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=["wall_time"])


# --- scenarios ---------------------------------------------------------------------------------


def test_paper_grid_size_order_and_prefix_property():
    full = paper_grid()
    assert len(full) == 3600
    assert len({s.id for s in full}) == 3600
    assert len({s.seed for s in full}) == 3600
    assert full[0].condition == (8, 0.0, 0.0) and full[-1].condition == (32, 0.3, 0.1)
    small = paper_grid(3)
    assert len(small) == 108
    by_cell = {}
    for s in full:
        by_cell.setdefault(s.condition, []).append(s)
    for s in small:
        assert by_cell[s.condition][s.crowd_index] == s


def test_seed_depends_on_values_not_on_grid_and_on_base_seed():
    a = paper_grid(2)
    b = grid((16,), (0.15,), (0.05,), 2)
    assert [s for s in a if s.condition == (16, 0.15, 0.05)] == b
    assert scenario_seed(16, 0.15, 0.05, 1, base_seed=1) != b[1].seed
    expected = np.random.SeedSequence(entropy=0, spawn_key=(16, 150000, 50000, 1)).generate_state(
        1, dtype=np.uint64
    )[0]
    assert b[1].seed == int(expected) >> 1 and 0 <= b[1].seed < 2**63
    assert make_scenario(16, 0.15, 0.05, 1).id == f"z16-p0.150-v0.050-k0001-s{b[1].seed:016x}"


@pytest.mark.parametrize(
    "kwargs",
    [
        {"crowds_per_condition": 0},
        {"crowds_per_condition": 1.5},
        {"crowd_sizes": ()},
        {"position_errors": (-0.1,)},
        {"velocity_errors": (0.1, 0.1)},
        {"base_seed": -1},
    ],
)
def test_bad_grid_arguments_raise_config_error(kwargs):
    with pytest.raises(ConfigError):
        paper_grid(**kwargs)


# --- storage -----------------------------------------------------------------------------------


def test_store_round_trips_rows_exactly_and_repairs_a_truncated_line(tmp_path):
    rows = [fake_runner(POLICIES[0], s, "fine", None) for s in small_grid()]
    path = tmp_path / "episodes.csv"
    with ResultStore(path) as store:
        for row in rows:
            store.append(row)
    back = load_results(path)
    assert list(back.columns) == list(COLUMNS)
    assert back["collided"].dtype == bool and back["seed"].dtype == np.int64
    defaults = {c.name: c.default for c in SCHEMA if not c.required and c.name not in rows[0]}
    assert "settings" in defaults and "crowd_model" in defaults  # a runner may leave them out
    expected = pd.DataFrame(rows).assign(**defaults)
    pd.testing.assert_frame_equal(back, expected[list(COLUMNS)], check_dtype=False)
    assert np.isinf(back["min_ttd"]).any()  # inf survives
    with open(path, "a") as f:
        f.write(format_row(rows[0])[:40])  # a killed writer's half line
    assert len(load_results(path)) == len(rows)
    store = ResultStore(path)
    assert len(store.open()) == len(rows)
    store.close()
    assert path.read_text().endswith("\n")


def test_store_rejects_a_foreign_header(tmp_path):
    path = tmp_path / "episodes.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ConfigError, match="columns"):
        ResultStore(path).open()


# --- harness -----------------------------------------------------------------------------------


def test_evaluate_in_memory_returns_sorted_keyed_table():
    scenarios = small_grid()
    df = evaluate(POLICIES, scenarios, executor="serial", progress=False, runner=fake_runner)
    assert len(df) == 2 * len(scenarios)
    assert list(df["policy"].unique()) == ["alpha", "beta"]
    assert not df.duplicated(["policy", "preset", "scenario"]).any()
    again = evaluate(POLICIES[::-1], scenarios[::-1], executor="serial", progress=False, runner=fake_runner)
    pd.testing.assert_frame_equal(deterministic(df), deterministic(again))


@pytest.mark.slow  # (a process of its own or a pool: seconds; the full suite runs it)
def test_local_pool_gives_the_serial_table(tmp_path):
    scenarios = small_grid()
    serial = evaluate(POLICIES, scenarios, executor="serial", progress=False, runner=fake_runner)
    local = evaluate(
        POLICIES, scenarios, executor="local", workers=2, out=tmp_path, progress=False, runner=fake_runner
    )
    pd.testing.assert_frame_equal(deterministic(serial), deterministic(local))
    assert (tmp_path / "run.json").exists()


def test_keyboard_interrupt_then_resume_gives_the_uninterrupted_table(tmp_path):
    scenarios = small_grid(3)
    reference = evaluate(POLICIES, scenarios, executor="serial", progress=False, runner=fake_runner)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        evaluate(
            POLICIES,
            scenarios,
            out=out,
            executor="serial",
            progress=False,
            runner=partial(fake_runner, interrupt_at=2),
        )
    saved = load_results(out)
    assert 0 < len(saved) < len(reference)
    # pending episodes run crowd index by crowd index: what finished is a balanced sample
    assert set(saved["crowd_index"]) == {0, 1}
    per_condition = saved.groupby(["policy", "crowd_size", "position_error", "velocity_error"]).size()
    assert len(per_condition) == 2 * 4 and set(per_condition) == {2}
    with open(out / "episodes.csv", "a") as f:  # and a half-written line, as from a kill
        f.write("alpha,fine,z08-p0.000-v0.100-k0002")
    calls = []

    def counting(spec, scenario, preset, env_kwargs, **kw):
        calls.append((spec.name, scenario.id))
        return fake_runner(spec, scenario, preset, env_kwargs, **kw)

    resumed = evaluate(POLICIES, scenarios, out=out, executor="serial", progress=False, runner=counting)
    assert len(calls) == len(reference) - len(saved)  # nothing repeated
    assert not {(p, s) for p, s in zip(saved["policy"], saved["scenario"], strict=True)} & set(calls)
    pd.testing.assert_frame_equal(deterministic(reference), deterministic(resumed))
    # the saved rows kept their original values (nothing finished is rewritten)
    pd.testing.assert_frame_equal(load_results(out).iloc[: len(saved)], saved)
    text = (out / "episodes.csv").read_text()
    assert text.count("policy,preset") == 1 and len(text.splitlines()) == len(reference) + 1


@pytest.mark.slow  # ~5 s: kept out of the fast subset (-m 'not slow'), in the full suite
def test_killed_subprocess_run_resumes_to_the_same_table(tmp_path):
    scenarios = small_grid(4)
    reference = evaluate(POLICIES, scenarios, executor="serial", progress=False, runner=fake_runner)
    out = tmp_path / "killed"
    script = textwrap.dedent(
        f"""
        from functools import partial
        from evaluation.harness import evaluate
        from test_evaluation_harness import POLICIES, fake_runner, small_grid
        evaluate(POLICIES, small_grid(4), out={str(out)!r}, executor="local", workers=2,
                 progress=False, runner=partial(fake_runner, sleep=0.15))
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)])}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, start_new_session=True)
    csv_path = out / "episodes.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 6:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    saved = load_results(out)
    assert 5 <= len(saved) < len(reference)
    resumed = evaluate(POLICIES, scenarios, out=out, executor="serial", progress=False, runner=fake_runner)
    pd.testing.assert_frame_equal(deterministic(reference), deterministic(resumed))


def test_a_failing_episode_is_reported_and_retried_on_rerun(tmp_path):
    scenarios = small_grid(2)
    with pytest.raises(EpisodeError, match="synthetic failure"):
        evaluate(
            POLICIES, scenarios, out=tmp_path, executor="serial", progress=False,
            runner=partial(fake_runner, fail_at=1),
        )
    assert len(load_results(tmp_path)) == len(POLICIES) * len(scenarios) // 2
    df = evaluate(POLICIES, scenarios, out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    assert len(df) == len(POLICIES) * len(scenarios)


def test_bad_harness_arguments():
    scenarios = small_grid(1)
    with pytest.raises(ConfigError, match="executor"):
        evaluate(POLICIES, scenarios, executor="dask", runner=fake_runner)
    with pytest.raises(ConfigError, match="preset"):
        evaluate(POLICIES, scenarios, preset="fien", runner=fake_runner)
    with pytest.raises(ConfigError, match="named"):
        evaluate([POLICIES[0], FakePolicy("alpha", 0.1)], scenarios, runner=fake_runner)
    with pytest.raises(ConfigError, match="workers"):
        evaluate(POLICIES, scenarios, workers=0, runner=fake_runner)
    with pytest.raises(ConfigError, match="predict"):
        evaluate([object()], scenarios, runner=fake_runner)


def test_ray_missing_is_a_clear_error(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(ConfigError, match="pip install 'ttd-gym\\[ray\\]'"):
        evaluate(POLICIES, small_grid(1), executor="ray", out=tmp_path, progress=False, runner=fake_runner)
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "error"


def test_interrupted_status_and_sessions_in_run_json(tmp_path):
    with pytest.raises(KeyboardInterrupt):
        evaluate(
            POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False,
            runner=partial(fake_runner, interrupt_at=1), metadata={"crowds_per_condition": 2},
        )
    assert json.loads((tmp_path / "run.json").read_text())["status"] == "interrupted"
    evaluate(POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["status"] == "complete" and len(run["sessions"]) == 2
    assert run["sessions"][1]["resumed_with"] == len(load_results(tmp_path)) - run["completed_this_session"]
    assert run["elapsed_s"] == pytest.approx(sum(x["elapsed_s"] for x in run["sessions"]))


def test_mapping_labels_name_the_policies():
    df = evaluate(
        {"a": POLICIES[0], "b": POLICIES[0]}, small_grid(1), executor="serial", progress=False,
        runner=fake_runner,
    )
    assert sorted(df["policy"].unique()) == ["a", "b"]


@pytest.mark.slow
def test_ray_executor_gives_the_local_table(tmp_path):
    ray = pytest.importorskip("ray")
    scenarios = small_grid(2)
    local = evaluate(POLICIES, scenarios, executor="serial", progress=False, runner=fake_runner)
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)])}},
    )
    real = grid((16,), (0.15,), (0.05,), 2)
    real_kwargs = {"env_kwargs": {"max_time": 2.0}, "progress": False}
    try:
        remote = evaluate(
            POLICIES, scenarios, executor="ray", out=tmp_path, progress=False, runner=fake_runner
        )
        real_remote = evaluate(["mpc_ps", "mpc_ttd"], real, executor="ray", **real_kwargs)
    finally:
        ray.shutdown()
    pd.testing.assert_frame_equal(deterministic(local), deterministic(remote))
    real_local = evaluate(["mpc_ps", "mpc_ttd"], real, executor="local", workers=2, **real_kwargs)
    pd.testing.assert_frame_equal(deterministic(real_local), deterministic(real_remote))
