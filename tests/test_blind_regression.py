"""The blind crowd after the World refactor: committed ``results/fine`` rows re-run, settings digests
unchanged, old result files load with the new columns' defaults, the CLI's crowd-model arguments."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from evaluation.cli import main
from evaluation.episode import run_episode
from evaluation.results import load_results
from evaluation.scenarios import Scenario
from evaluation.settings import digest, episode_settings

ROOT = Path(__file__).resolve().parent.parent
FINE = ROOT / "results" / "fine_daqp" / "episodes.csv"  # made with DAQP, the solver of its time
FINE_SEQ = ROOT / "results" / "fine_sequential" / "episodes.csv"  # made with the exact sequential solver
FINE_NEW = ROOT / "results" / "fine" / "episodes.csv"  # made with the activeset solver (the default)
SEQUENTIAL = {"controller_options": {"solver": "sequential"}}  # the default of 2026-12-16

# Three of the shortest committed episodes (47-48 steps), both strategies, with perception errors.
ROWS = [
    ("mpc_ps", "z32-p0.300-v0.000-k0019-s361dc5a1d5b9e226"),
    ("mpc_ps", "z08-p0.300-v0.100-k0077-s3df6004bb4acbfb8"),
    ("mpc_ttd", "z24-p0.000-v0.000-k0003-s12cb9eab525879a9"),
]
# Floats agree to these tolerances, everything else exactly. Why not bit for bit: results/fine was
# computed on another machine; on this one the code of the commit that wrote it (and of 1fde245,
# checked bit-identical to it there) reproduces these rows only to ~1e-11 (float rounding of the
# libraries), while the World refactor reproduces the pre-refactor code of the *same* machine bit
# for bit (tests/test_env.py's hand-written loop, and docs/world.md). A behavioural change moves
# these values by far more (a contact time by the 1e-6 s search tolerance at least).
RTOL, ATOL = 1e-8, 1e-9


def _committed_row(path: Path, policy: str, scenario: str) -> tuple[dict, Scenario]:
    table = load_results(path)
    row = table[(table["policy"] == policy) & (table["scenario"] == scenario)].iloc[0].to_dict()
    s = Scenario(int(row["crowd_size"]), float(row["position_error"]), float(row["velocity_error"]),
                 int(row["crowd_index"]), int(row["seed"]))
    assert s.id == scenario
    return row, s


def _assert_same(column: str, old: object, value: object) -> None:
    """Floats to RTOL/ATOL (NaN only as NaN), everything else exactly."""
    if isinstance(value, float) and not isinstance(value, bool):
        if math.isnan(old):  # type: ignore[arg-type]
            assert math.isnan(value), column
        else:
            assert math.isclose(value, old, rel_tol=RTOL, abs_tol=ATOL), (column, old, value)  # type: ignore[arg-type]
    else:
        assert value == old, (column, old, value)
def _rerun(path: Path, policy: str, scenario: str, env_kwargs: dict | None = None) -> None:
    """A committed row made with ``env_kwargs`` (default: the default settings), re-run: the same
    digest and values."""
    row, s = _committed_row(path, policy, scenario)
    new = run_episode(policy, s, "fine", env_kwargs)
    assert row["settings"] == digest(episode_settings({"baseline": policy}, policy, env_kwargs or {}, 0))
    for column, value in new.items():
        if column != "wall_time":
            _assert_same(column, row[column], value)


# results/fine's min_distance was written with the clearance sampled every 10 ms; the exact clearance
# (ttd_gym.geometry, 1e-9 m) is never above it and lower by micrometres on re-run rows (docs/world.md).
MIN_DISTANCE_DROP = 1e-4  # [m]


@pytest.mark.skipif(not FINE.exists(), reason="results/fine_daqp is not in this checkout")
@pytest.mark.parametrize("policy, scenario", ROWS)
def test_committed_results_fine_rows_are_reproduced(policy, scenario):
    row, s = _committed_row(FINE, policy, scenario)
    # results/fine_daqp was made with the MPC's earlier default solver, DAQP
    new = run_episode(policy, s, "fine", {"controller_options": {"solver": "daqp"}})
    assert row["crowd_model"] == new["crowd_model"] == "blind"
    for column, value in new.items():
        if column == "wall_time":
            continue
        old = row[column]
        if column == "solver_retries" and math.isnan(old):
            assert value >= 0  # not recorded in results/fine (written before the column existed)
            continue
        if column == "min_distance":  # the exact clearance: never above the sampled one, by micrometres
            assert old - MIN_DISTANCE_DROP <= value <= old + ATOL + RTOL * abs(old), (column, old, value)
            continue
        if column == "progress_speed" and math.isnan(old):
            assert 0.0 < value <= new["mean_speed"]  # not recorded in results/fine
            continue
        if column in ("contact_count", "worst_closing_speed") and math.isnan(old):
            # not recorded in results/fine; in stop mode they repeat the first contact's columns
            assert value == (1.0 if new["collided"] else 0.0) if column == "contact_count" else (
                math.isnan(value) if not new["collided"] else value == new["normal_speed"]), column
            continue
        _assert_same(column, old, value)
    for column in ("people_mean_deviation", "people_max_deviation", "people_mean_delay", "people_affected"):
        assert new[column] == 0  # the blind crowd carries no burden, exactly


def test_blind_settings_digest_is_unchanged_and_reactive_models_enter_it():
    identity = {"baseline": "mpc_ps"}
    # recorded by `ttd-gym evaluate --max-time 6` on main before crowd models existed (1622b42)
    before = "752cafd31e167a37"
    for kwargs in ({}, {"crowd_model": "blind"}, {"crowd_model": "blind", "crowd_params": {}}):
        # the default solver (activeset) is another setting: never the digest of DAQP's rows nor
        # of the sequential backend's (the default of results/fine_sequential)
        new = episode_settings(identity, "mpc_ps", {"max_time": 6.0, **kwargs}, 0)
        seq = episode_settings(identity, "mpc_ps", {"max_time": 6.0, "controller_options": {"solver": "sequential"}, **kwargs}, 0)
        assert new["env_kwargs"]["solver"] == "activeset" and seq["env_kwargs"]["solver"] == "sequential"
        assert len({digest(new), digest(seq), before}) == 3
    daqp = {"controller_options": {"solver": "daqp"}}
    for kwargs in ({}, {"crowd_model": "blind"}, {"crowd_model": "blind", "crowd_params": {}}):
        assert digest(episode_settings(identity, "mpc_ps", {"max_time": 6.0, **daqp, **kwargs}, 0)) == before
    orca = episode_settings(identity, "mpc_ps", {"crowd_model": "orca", **daqp}, 0)
    assert orca["env_kwargs"]["crowd_model"] == "orca"
    assert orca["env_kwargs"]["crowd_params"]["responsibility"] == 1.0  # all parameters, defaults pinned
    same = episode_settings(identity, "mpc_ps", {"crowd_model": "orca", "crowd_params": {"awareness": 1.0}, **daqp}, 0)
    assert digest(same) == digest(orca)
    half = episode_settings(identity, "mpc_ps", {"crowd_model": "orca", "crowd_params": {"awareness": 0.5}}, 0)
    sf = episode_settings(identity, "mpc_ps", {"crowd_model": "social_force"}, 0)
    assert len({digest(orca), digest(half), digest(sf), digest(episode_settings(identity, "mpc_ps", {}, 0))}) == 4


@pytest.mark.skipif(not FINE.exists(), reason="results/fine_daqp is not in this checkout")
def test_old_result_files_load_with_the_new_columns_defaults():
    table = load_results(FINE)
    assert (table["crowd_model"] == "blind").all()
    assert (table["people_max_deviation"] == 0.0).all() and (table["people_affected"] == 0).all()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--crowd-model", "orcaa"], "did you mean 'orca'"),
        (["evaluate", "--crowd-model", "orca", "--crowd-param", "awareness"], "NAME=VALUE"),
        (["evaluate", "--crowd-model", "orca", "--crowd-param", "awareness=2"], "awareness must be in [0, 1]"),
        (["evaluate", "--crowd-model", "social_force", "--crowd-param", "strength=1"], "unknown SocialForceConfig field"),
    ],
)
def test_cli_crowd_model_errors_exit_2(argv, message, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "ttd-gym-results").exists()


@pytest.mark.slow  # several seconds (worker processes): outside the inner-loop subset, in the full suite
def test_cli_runs_a_reactive_crowd_and_reports_the_burden(tmp_path):
    out = tmp_path / "r"
    argv = ["evaluate", "-k", "1", "--crowd-size", "24", "--position-error", "0", "--velocity-error", "0",
            "--max-time", "5", "--crowd-model", "social_force", "--crowd-param", "awareness=1",
            "--workers", "1", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    table = load_results(out)
    assert (table["crowd_model"] == "social_force").all() and len(table) == 2
    assert (table["people_affected"] > 0).any()
    report = (out / "report.md").read_text()
    assert "The people's burden" in report and "`social_force`" in report
    assert "'crowd_model': 'social_force'" in report  # the environment arguments line


@pytest.mark.skipif(not FINE_SEQ.exists(), reason="results/fine_sequential is not in this checkout")
@pytest.mark.parametrize("policy, scenario", [r for r in ROWS if int(r[1].split("-k")[1][:4]) < 20])
def test_committed_results_fine_rows_of_the_exact_solver_are_reproduced(policy, scenario):
    """results/fine_sequential (the sequential solver, the default on 2026-12-16): the same rows
    re-run with ``solver="sequential"``."""
    _rerun(FINE_SEQ, policy, scenario, SEQUENTIAL)


@pytest.mark.skipif(not FINE_NEW.exists(), reason="results/fine is not in this checkout")
@pytest.mark.parametrize("policy, scenario", ROWS)
def test_committed_results_fine_rows_of_the_default_solver_are_reproduced(policy, scenario):
    """results/fine (the activeset solver, the default): the same rows re-run with the default
    settings."""
    _rerun(FINE_NEW, policy, scenario)


STRATEGIES = ROOT / "results" / "strategies" / "episodes.csv"


@pytest.mark.slow  # 2-4 s a row (the sequential solver): outside the inner-loop subset, in the full suite
@pytest.mark.skipif(not STRATEGIES.exists(), reason="results/strategies is not in this checkout")
@pytest.mark.parametrize("policy, scenario", [
    ("mpc_pfs", "z16-p0.300-v0.050-k0003-s084d6c37a4d8656b"),
    ("mpc_ttd_curb", "z24-p0.150-v0.050-k0011-s4a91f75bfb98eb73"),
    ("mpc_ttd_gentle", "z32-p0.300-v0.050-k0003-s5c49c7e98f728b4e"),  # made at 450e793
    ("mpc_ttd_gentle", "z32-p0.300-v0.000-k0098-s269081e7fc700b59"),  # made at c6732b7
])
def test_committed_results_strategies_rows_are_reproduced(policy, scenario):
    """results/strategies (the strategies added to the paper's): short rows with perception
    errors re-run with the settings they were made with (the sequential solver)."""
    _rerun(STRATEGIES, policy, scenario, SEQUENTIAL)


HELDOUT = ROOT / "results" / "rl" / "heldout" / "episodes.csv"


@pytest.mark.skipif(not HELDOUT.exists(), reason="results/rl/heldout is not in this checkout")
@pytest.mark.parametrize("run, policy, scenario", [
    ("lagrangian_grid", "ppo_lagrangian_mpc_ttd", "z32-p0.300-v0.000-k0019-s361dc5a1d5b9e226"),  # made at d5541a1
    ("lagrangian_grid", "ppo_lagrangian_mpc_ttd", "z32-p0.150-v0.100-k0007-s7019da6ab10f1d3d"),
    ("ppo_grid", "ppo_mpc_ttd", "z32-p0.300-v0.000-k0019-s361dc5a1d5b9e226"),  # made at 770d25b
])
def test_committed_heldout_rows_of_the_learned_layers_are_reproduced(run, policy, scenario):
    """results/rl/heldout: a committed model's short rows with perception errors, re-run through
    the model file with the solver they were made with (sequential), give the committed row
    (settings digest included)."""
    pytest.importorskip("stable_baselines3")
    row, s = _committed_row(HELDOUT, policy, scenario)
    new = run_episode(str(ROOT / "results" / "rl" / run / "model.zip"), s, "fine", SEQUENTIAL)
    assert new["policy"] == policy
    for column, value in new.items():
        if column != "wall_time":
            _assert_same(column, row[column], value)


HELDOUT_ACTIVESET = ROOT / "results" / "rl" / "heldout_activeset" / "episodes.csv"


@pytest.mark.skipif(not HELDOUT_ACTIVESET.exists(), reason="results/rl/heldout_activeset is not in this checkout")
@pytest.mark.parametrize("scenario", [
    "z32-p0.150-v0.050-k0010-s5e153091d88354b8",  # made at 25b135a (first at 37ef91d)
    "z24-p0.150-v0.000-k0010-s3380cbda1650364a",
])
def test_committed_heldout_rows_of_the_5m_layer_are_reproduced(scenario):
    """results/rl/heldout_activeset: ppo_ttd_grid's (the 5M run's) short rows with perception
    errors, re-run through its model file under the default solver (activeset), give the
    committed row; the row is labelled by run (``--policy ppo_ttd_grid=...``), the model's own
    name is ``ppo_mpc_ttd``."""
    pytest.importorskip("stable_baselines3")
    row, s = _committed_row(HELDOUT_ACTIVESET, "ppo_ttd_grid", scenario)
    new = run_episode(str(ROOT / "results" / "rl" / "ppo_ttd_grid" / "model.zip"), s, "fine")
    assert new["policy"] == "ppo_mpc_ttd"
    for column, value in new.items():
        if column not in ("wall_time", "policy"):
            _assert_same(column, row[column], value)
