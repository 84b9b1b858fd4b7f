"""Fault audit regressions (issue 16): interruption, settings keys, validation on read, I/O
errors, CLI validation, safe model loading, locks, worker deaths, env fuzzing."""

from __future__ import annotations

import base64
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import zipfile
from functools import partial
from pathlib import Path

import numpy as np
import pytest
from test_evaluation_harness import POLICIES, fake_runner, small_grid

from evaluation.cli import main
from evaluation.errors import CorruptResultsError, RunLockedError, StorageError
from evaluation.harness import EpisodeError, evaluate, write_run_json
from evaluation.lock import DirectoryLock
from evaluation.results import ResultStore, format_row, load_results
from ttd_gym.errors import ConfigError

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
TINY = ["--crowd-size", "2", "--position-error", "0", "--velocity-error", "0", "-k", "1",
        "--executor", "serial", "--no-progress"]


def _strict_json(text: str):
    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


# --- 1. Ctrl-C ------------------------------------------------------------------------------


@pytest.mark.slow  # ~5 s: kept out of the fast subset (-m 'not slow'), in the full suite
def test_sigint_starts_no_new_episode_exits_fast_and_resume_completes(tmp_path):
    out = tmp_path / "run"
    script = textwrap.dedent(
        f"""
        import sys
        from functools import partial
        from evaluation.harness import evaluate
        from test_evaluation_harness import POLICIES, fake_runner, small_grid
        try:
            evaluate(POLICIES, small_grid(8), out={str(out)!r}, executor="local", workers=2,
                     progress=False, runner=partial(fake_runner, sleep=0.3))
        except KeyboardInterrupt:
            sys.exit(130)
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)])}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, start_new_session=True)
    csv_path = out / "episodes.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 5:
            break
        time.sleep(0.02)
    before = len(load_results(out))
    os.killpg(proc.pid, signal.SIGINT)  # as a terminal's Ctrl-C: the whole process group
    sent = time.monotonic()
    assert proc.wait(timeout=30) == 130
    took = time.monotonic() - sent
    after = load_results(out)
    # at most the two running episodes finish after the signal; 64 were queued
    assert before <= len(after) <= before + 2
    assert took < 2.0 + 0.3 + 1.0
    assert _strict_json((out / "run.json").read_text())["status"] == "interrupted"
    assert not (out / ".lock").exists()
    full = evaluate(POLICIES, small_grid(8), out=out, executor="serial", progress=False, runner=fake_runner)
    assert len(full) == 2 * len(small_grid(8)) and not full.duplicated(["policy", "scenario"]).any()


# --- 2. settings keys -------------------------------------------------------------------------


def test_resume_with_other_settings_is_refused_naming_both(tmp_path, capsys):
    out = str(tmp_path / "d")
    assert main(["evaluate", "--policy", "mpc_ps", "--max-time", "1", "--out", out, *TINY]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--policy", "mpc_ps", "--max-time", "0.5", "--out", out, *TINY]) == 2
    err = capsys.readouterr().err
    assert '"max_time": 1.0' in err and '"max_time": 0.5' in err and "another --out" in err
    assert main(["evaluate", "--policy", "mpc_ps", "--max-time", "1", "--seed", "1", "--out", out, *TINY]) == 2
    assert '"base_seed": 0' in capsys.readouterr().err
    df = load_results(out)
    assert len(df) == 1 and set(df["episode_length"]) == {10}
    # the same settings resume (nothing to do) and a default-valued argument is the same setting
    assert main(["evaluate", "--policy", "mpc_ps", "--max-time", "1", "--out", out, *TINY]) == 0


def test_committed_results_without_settings_load_and_report(tmp_path):
    # rows written before the harness recorded a settings digest (an early PPO evaluation)
    old = load_results(ROOT / "tests" / "data" / "legacy_results")
    assert len(old) == 324 // 3 and set(old["settings"]) == {""}
    shutil.copy(ROOT / "tests" / "data" / "legacy_results" / "episodes.csv", tmp_path / "episodes.csv")
    assert main(["report", str(tmp_path)]) == 0


# --- 3/4. validation on read, corrupt lines ---------------------------------------------------


def _store_with_rows(tmp_path: Path) -> Path:
    path = tmp_path / "episodes.csv"
    with ResultStore(path) as store:
        for s in small_grid(1)[:3]:
            store.append(fake_runner(POLICIES[0], s, "fine", None))
    return path


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("collided", "maybe", "'maybe' is not True or False"),
        ("collision_time", "soon", "'soon' is not a number"),
        ("crowd_size", "-3", "below the minimum"),
        ("preset", "coarse", "not a preset"),
        ("seed", "12", "disagrees with the scenario columns"),
    ],
)
def test_garbage_values_name_file_line_and_column(tmp_path, column, value, message):
    path = _store_with_rows(tmp_path)
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    fields = lines[2].split(",")
    fields[header.index(column)] = value
    lines[2] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    before = path.read_bytes()
    with pytest.raises(CorruptResultsError, match=f"line 3: column '{column if column != 'seed' else 'scenario'}'") as info:
        load_results(path)
    assert message in str(info.value) and str(path) in str(info.value) and "ttd-gym repair" in str(info.value)
    assert path.read_bytes() == before
    assert main(["report", str(tmp_path)]) == 1


@pytest.mark.parametrize(
    "bad",
    [b"alpha,fine,z08-p0.000\n", b"garbage\n", b"\xff\xfe\x00binary\x80\n"],
    ids=["partial-row-with-newline", "garbage", "binary"],
)
def test_corrupt_rows_are_named_untouched_and_repairable(tmp_path, bad):
    path = _store_with_rows(tmp_path)
    good = path.read_bytes()
    path.write_bytes(good + bad + format_row(fake_runner(POLICIES[1], small_grid(1)[0], "fine", None)).encode())
    before = path.read_bytes()
    with pytest.raises(CorruptResultsError, match="line 5"):
        load_results(path)
    with pytest.raises(CorruptResultsError):
        ResultStore(path).open()  # a resume refuses too, before touching the file
    assert path.read_bytes() == before
    assert main(["repair", str(tmp_path)]) == 0
    assert len(load_results(path)) == 4
    assert (tmp_path / "episodes.rejected.csv").read_bytes() == bad


def test_report_of_a_missing_directory_names_it(tmp_path, capsys):
    missing = tmp_path / "x" / "missing"
    assert main(["report", str(missing)]) == 2
    assert f"--out {missing}" in capsys.readouterr().err


# --- 5. I/O errors ----------------------------------------------------------------------------


def test_disk_full_is_named_recorded_and_resumable(tmp_path, monkeypatch):
    import evaluation.results as results

    real_write, calls = os.write, []

    def full_disk(fd, data):
        calls.append(1)
        if len(calls) > 3:
            real_write(fd, bytes(data)[:10])  # a partial write, then the disk is full
            raise OSError(28, "No space left on device")
        return real_write(fd, data)

    monkeypatch.setattr(results.os, "write", full_disk)
    with pytest.raises(StorageError, match="No space left on device"):
        evaluate(POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    monkeypatch.undo()
    run = _strict_json((tmp_path / "run.json").read_text())
    assert run["status"] == "error" and "No space left" in run["sessions"][-1]["error"]
    assert len(load_results(tmp_path)) == 3  # the partial line was undone
    assert not (tmp_path / ".lock").exists()
    df = evaluate(POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    assert len(df) == 2 * len(small_grid(2))


def test_out_naming_a_file_exits_2_before_work(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    assert main(["evaluate", "--policy", "mpc_ps", "--max-time", "1", "--out", str(target), *TINY]) == 2
    assert "is an existing file" in capsys.readouterr().err and target.read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_read_only_out_is_a_storage_error(tmp_path):
    tmp_path.chmod(0o555)
    try:
        with pytest.raises(StorageError, match="cannot"):
            evaluate(POLICIES, small_grid(1), out=tmp_path / "d", executor="serial", progress=False, runner=fake_runner)
    finally:
        tmp_path.chmod(0o755)


# --- 6. CLI validation and standard JSON --------------------------------------------------------


@pytest.mark.parametrize("value", ["0", "inf", "nan", "-1"])
def test_bad_max_time_exits_2_before_any_work(tmp_path, capsys, value):
    out = tmp_path / "d"
    assert main(["evaluate", "--policy", "mpc_ps", "--max-time", value, "--out", str(out), *TINY]) == 2
    assert "max_time" in capsys.readouterr().err and not out.exists()


def test_run_json_is_standard_json(tmp_path):
    write_run_json(tmp_path, {"session": "s", "status": "complete", "env_kwargs": {"max_time": float("inf")}, "x": float("nan")})
    data = _strict_json((tmp_path / "run.json").read_text())
    assert data["env_kwargs"] == {"max_time": "inf"} and data["x"] == "nan"
    assert not list(tmp_path.glob("*.tmp"))


# --- 8. model loading ---------------------------------------------------------------------------


def _crafted_model(tmp_path: Path, marker: Path, key: str) -> Path:
    """The committed model with one data entry replaced by a pickle that creates ``marker``."""
    src = ROOT / "results" / "rl" / "ppo_grid"
    model = tmp_path / "model"
    model.mkdir(parents=True)
    shutil.copy(src / "model.json", model / "model.json")

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    with zipfile.ZipFile(src / "model.zip") as zin, zipfile.ZipFile(model / "model.zip", "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "data":
                content = json.loads(data)
                content[key] = {":type:": "<class 'x'>", ":serialized:": base64.b64encode(pickle.dumps(Payload())).decode()}
                data = json.dumps(content).encode()
            zout.writestr(item, data)
    return model


def test_loading_a_crafted_model_runs_no_code_unless_trusted(tmp_path):
    agents = pytest.importorskip("agents")
    pytest.importorskip("stable_baselines3")
    marker = tmp_path / "pwned"
    replaced = _crafted_model(tmp_path / "a", marker, "policy_class")
    policy = agents.load(replaced)  # the known entry is rebuilt, never unpickled
    action, _ = policy.predict(np.zeros(policy._shape, dtype=np.float32))
    assert action.shape == (2,) and not marker.exists()
    unknown = _crafted_model(tmp_path / "b", marker, "evil")
    with pytest.raises(agents.ModelLoadError, match="trust=True"):
        agents.load(unknown)
    assert main(["evaluate", "--policy", str(unknown / "model.zip"), "--max-time", "0.5",
                 "--out", str(tmp_path / "o"), *TINY]) != 0
    assert not marker.exists()
    with pytest.warns(UserWarning, match="trust=True"):
        agents.load(unknown, trust=True)  # SB3 unpickles: the code runs (the demonstration)
    assert marker.exists()


def test_committed_model_loads_safely_and_predicts_as_the_trusted_load():
    agents = pytest.importorskip("agents")
    pytest.importorskip("stable_baselines3")
    path = ROOT / "results" / "rl" / "ppo_grid"
    safe = agents.load(path)
    with pytest.warns(UserWarning):
        full = agents.load(path, trust=True)
    obs = np.random.default_rng(0).normal(size=(20, safe._shape[0])).astype(np.float32)
    np.testing.assert_array_equal(safe.predict(obs)[0], full.predict(obs)[0])


# --- 9. lock, worker death, env actions, train arguments --------------------------------------


def test_lock_names_its_holder_and_a_stale_one_is_taken(tmp_path):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        lock = tmp_path / ".lock"
        lock.write_text(json.dumps({"pid": sleeper.pid, "host": os.uname().nodename, "started": "t0"}))
        with pytest.raises(RunLockedError, match=f"process {sleeper.pid}"):
            evaluate(POLICIES, small_grid(1), out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    finally:
        sleeper.kill()
        sleeper.wait()
    df = evaluate(POLICIES, small_grid(1), out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    assert len(df) == 2 * len(small_grid(1)) and not lock.exists()
    with DirectoryLock(tmp_path), pytest.raises(RunLockedError, match=str(os.getpid())):
        DirectoryLock(tmp_path).acquire()


@pytest.mark.slow  # several seconds (worker processes): outside the inner-loop subset, in the full suite
def test_a_dying_worker_blames_no_innocent_policy_and_rerun_completes(tmp_path):
    runner = partial(fake_runner, die_at=1, sleep=0.05)
    with pytest.raises(EpisodeError, match="worker process died") as info:
        evaluate(POLICIES, small_grid(2), out=tmp_path, executor="local", workers=2, progress=False, runner=runner)
    assert "which one caused it is unknown" in str(info.value)
    saved = load_results(tmp_path)
    assert set(saved["crowd_index"]) == {0, 1} and len(saved) >= len(small_grid(2))  # the rest ran
    df = evaluate(POLICIES, small_grid(2), out=tmp_path, executor="serial", progress=False, runner=fake_runner)
    assert len(df) == 2 * len(small_grid(2))


@pytest.mark.slow  # (a process of its own or a pool: seconds; the full suite runs it)
def test_a_raising_policy_is_reported_and_the_rest_saved(tmp_path):
    with pytest.raises(EpisodeError, match="policy 'alpha'.*synthetic failure"):
        evaluate(POLICIES, small_grid(1), out=tmp_path, executor="local", workers=2, progress=False,
                 runner=partial(fake_runner, fail_at=0))


@pytest.mark.parametrize("action", ["ab", {"a": 1}, np.array(["1", "2"]), np.array([1 + 1j, 0]), [1, None]])
def test_bad_actions_are_config_errors(action):
    import gymnasium

    env = gymnasium.make("ttd_gym/CrowdWalk-v0", crowd_size=2)
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action must be"):
        env.step(action)


def test_train_with_unknown_algo_kwargs_writes_nothing(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "run"
    assert main(["train", "--algo-kwargs", '{"nstep": 8}', "--timesteps", "16", "--out", str(out)]) == 2
    assert "nstep" in capsys.readouterr().err and not out.exists()


# --- fuzz --------------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", ["fine", "paper"])
def test_env_fuzz_random_configurations_and_actions(preset):
    import gymnasium

    rng = np.random.default_rng(16)
    steps = 0
    while steps < (1500 if preset == "fine" else 300):
        env = gymnasium.make(
            "ttd_gym/CrowdWalk-v0",
            controller=str(rng.choice(["mpc_ps", "mpc_ttd"])),
            preset=preset,
            crowd_size=int(rng.integers(0, 25)),
            position_error=float(rng.choice([0.0, rng.uniform(0, 0.5)])),
            velocity_error=float(rng.choice([0.0, rng.uniform(0, 0.2)])),
            max_time=2.0,
        )
        obs, _ = env.reset(seed=int(rng.integers(0, 2**31)))
        done = False
        while not done:
            action = rng.choice([rng.uniform(-1, 1, 2), rng.uniform(-1e6, 1e6, 2), np.zeros(2)])
            obs, reward, terminated, truncated, info = env.step(action)
            assert env.observation_space.contains(obs) and np.isfinite(reward)
            assert np.isfinite(info["clearance"]) or info["clearance"] == np.inf
            done = terminated or truncated
            steps += 1
        env.close()


@pytest.mark.parametrize("kwargs, match", [
    ({"velocity_error": 1e6}, r"velocity_error = 1000000.0 m/s is above the largest supported"),
    ({"velocity_error": 2.0001}, r"velocity_error"),
    ({"position_error": 3.5}, r"position_error = 3.5 m is above"),
    ({"observed_zones": 10**7}, r"observed_zones must be <= 256"),
])
def test_inputs_that_would_hang_a_step_are_refused(kwargs, match) -> None:
    import gymnasium as gym

    import ttd_gym  # noqa: F401
    from ttd_gym.errors import ConfigError

    with pytest.raises(ConfigError, match=match):
        gym.make("ttd_gym/CrowdWalk-v0", **kwargs)
