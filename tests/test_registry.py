"""The strategy registry, the controller entry points, the per-block model and the Policy protocol."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest

import baselines
import ttd_gym.control
from baselines.mpc.hierarchy import Hierarchy, time_to_danger
from baselines.mpc.model import MPCModel, block, block_names
from baselines.registry import (
    Strategy,
    hierarchies,
    make_controller,
    register_strategy,
    strategy,
    strategy_names,
)
from baselines.strategies import mpc_ps, mpc_ttd
from ttd_gym.config import RobotConfig, preset
from ttd_gym.errors import ConfigError
from ttd_gym.policy import Policy, check_policy
from ttd_gym.robot.plant import Plant
from ttd_gym.zones import DangerZones

DOCS = Path(__file__).resolve().parent.parent / "docs" / "mpc.md"


def test_registry_is_the_single_source_of_names():
    names = strategy_names()
    assert names[:5] == ["mpc_ps", "mpc_ttd", "mpc_pfs", "mpc_ttd_curb", "mpc_ttd_gentle"]
    assert baselines.names() == names
    assert sorted(ttd_gym.control.controller_names()) == sorted(names)
    assert list(hierarchies()) == names
    for name in names:
        assert baselines.make(name).controller == name
        assert baselines.make(name).description == strategy(name).description
        controller = ttd_gym.control.make_controller(name)
        assert controller.name == name
        assert controller.hierarchy == hierarchies()[name](preset("fine").horizon)


def test_ttd_gym_finds_controllers_through_the_entry_point_group():
    points = {p.name: p.value for p in entry_points(group=ttd_gym.control.ENTRY_POINT_GROUP)}
    assert points == {"baselines": "baselines.registry:controller_factories"}
    source = inspect.getsource(ttd_gym.control)
    code = "\n".join(line for line in source.splitlines() if not line.lstrip().startswith("#"))
    assert "baselines.strategies" not in code and '"mpc_ps"' not in code  # no table naming baselines


def test_strategy_entries_are_validated():
    with pytest.raises(ConfigError, match="did you mean 'curb_speed'"):
        Strategy("mpc_x", time_to_danger, "x", {"curb_sped": 0.1})
    with pytest.raises(ConfigError, match="Hierarchy named 'mpc_x'"):
        Strategy("mpc_x", time_to_danger, "x")
    with pytest.raises(ConfigError, match="already registered"):
        register_strategy(Strategy("mpc_ttd", time_to_danger, "again"))
    with pytest.raises(ConfigError, match="did you mean 'mpc_ttd'"):
        strategy("mpc_tdd")
    with pytest.raises(ConfigError, match="curb_speed"):
        make_controller("mpc_ttd_curb", curb_speed=-1.0)
    assert make_controller("mpc_ttd_curb").curb_speed == 0.1
    assert make_controller("mpc_ttd_curb", curb_speed=0.2).curb_speed == 0.2


def test_each_block_is_built_by_its_own_method_and_alone():
    ctrl = mpc_ps()
    state = Plant(RobotConfig(), preset("fine")).initial_state()
    zones = DangerZones(0.0, np.array([[1.8, 0.2], [2.5, -1.0]]), np.array([[-0.5, 0.0], [0.0, 0.3]]),
                        np.array([0.6, 0.7]), np.array([0.05, 0.0]), np.arange(2))
    vref = np.array([0.5, 0.0])
    pred = ctrl.predicted_com(state, vref)
    every, _, _ = ctrl.model.blocks(state, zones, vref, pred)
    assert {"walking", "stop", "rest", "settle", "friendly", "objectives", "collision@1", "collision@16",
            "curb@16"} <= set(every)
    for name in block_names():
        alone, _, _ = ctrl.model.blocks(state, zones, vref, pred, names=(name,))
        assert alone, name
        for key, b in alone.items():
            assert key.split("@")[0] == name
            np.testing.assert_array_equal(b.A, every[key].A)
            np.testing.assert_array_equal(b.lower, every[key].lower)
            np.testing.assert_array_equal(b.upper, every[key].upper)
    only, _, _ = ctrl.model.blocks(state, zones, vref, pred, names=("collision@3",))
    assert "collision@3" in only and "walking" not in only
    with pytest.raises(ConfigError, match="no block 'colision'"):
        ctrl.model.blocks(state, zones, vref, pred, names=("colision",))
    with pytest.raises(ConfigError, match="unknown block 'curbs'.*curb@k"):
        Hierarchy("h", (("walking", "curbs"),)).expand(16)
    with pytest.raises(ConfigError, match="curb@k with 1 <= k <= 16"):
        Hierarchy("h", (("walking", "curb@17"),)).expand(16)


def test_a_block_name_is_taken_once():
    with pytest.raises(ConfigError, match="already built by"):
        @block("walking")
        def other(model, terms):  # pragma: no cover - never called
            return None
    with pytest.raises(ConfigError, match="identifier"):
        block("not a name")
    assert isinstance(MPCModel.block_walking, object)


def test_only_the_named_blocks_are_built_per_step(monkeypatch):
    calls = []
    original = MPCModel.collision_rows

    def counting(self, terms):
        calls.append(1)
        return original(self, terms)

    monkeypatch.setattr(MPCModel, "collision_rows", counting)
    ctrl = mpc_ttd()
    assert "rest" not in ctrl._block_names and "friendly" not in ctrl._block_names and "curb" not in ctrl._block_names
    state = Plant(RobotConfig(), preset("fine")).initial_state()
    zones = DangerZones(0.0, np.array([[3.0, 0.2]]), np.array([[-0.5, 0.0]]), np.array([0.6]), np.array([0.0]),
                        np.arange(1))
    ctrl.step(state, zones, np.array([0.5, 0.0]))
    assert len(calls) == 1  # the collision rows are computed once per step, shared by the blocks


def _docs_example() -> str:
    text = DOCS.read_text(encoding="utf-8")
    section = text.split("### Worked example", 1)[1]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match is not None
    return match.group(1)


@pytest.mark.slow
def test_docs_worked_example_adds_a_strategy_end_to_end():
    check = '''
import gymnasium as gym
import numpy as np
import ttd_gym
speeds = {}
for name in ("mpc_ps_slow", "mpc_ps"):
    env = gym.make("ttd_gym/CrowdWalk-v0", controller=name, crowd_size=0)
    env.reset(seed=0)
    fastest = 0.0
    for _ in range(40):
        env.step(np.zeros(2))
        fastest = max(fastest, abs(float(env.unwrapped.robot_state.com[1, 0])))
    speeds[name] = fastest
assert policy.controller == "mpc_ps_slow"
print(speeds)
assert speeds["mpc_ps_slow"] <= 0.3 + 1e-3, speeds
assert speeds["mpc_ps"] > 0.45, speeds
'''
    result = subprocess.run([sys.executable, "-c", _docs_example() + check], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0, result.stderr


class _NoPredict:
    name = "nothing"


class _OldPredict:
    def predict(self, observation):
        return np.zeros(2), None


class _Positional:
    def predict(self, observation, state, episode_start, deterministic, /):
        return np.zeros(2), None


class _Sb3Like:
    name = "sb3"

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return np.zeros(2), state


class _Keywords:
    def predict(self, observation, **kwargs):
        return np.zeros(2), None


class _BadName(_Sb3Like):
    name = 3


def test_policy_protocol_is_checked_with_a_diagnosing_error():
    assert check_policy(_Sb3Like()) is not None and isinstance(_Sb3Like(), Policy)
    assert check_policy(_Keywords()) is not None
    assert check_policy(baselines.make("mpc_ttd")) is not None
    with pytest.raises(ConfigError, match="has no predict"):
        check_policy(_NoPredict())
    with pytest.raises(ConfigError, match="lacks the keyword parameter\\(s\\) 'state', 'episode_start', 'deterministic'"):
        check_policy(_OldPredict())
    with pytest.raises(ConfigError, match="lacks the keyword"):
        check_policy(_Positional())
    with pytest.raises(ConfigError, match="name attribute must be a string"):
        check_policy(_BadName())
    bad = _Sb3Like()
    bad.predict = 3  # type: ignore[assignment]
    with pytest.raises(ConfigError, match="not a method"):
        check_policy(bad)


def test_harness_refuses_an_object_that_is_not_a_policy(tmp_path):
    from evaluation import evaluate
    from evaluation.episode import resolve_policy
    from evaluation.scenarios import paper_grid

    with pytest.raises(ConfigError, match="lacks the keyword"):
        resolve_policy(_OldPredict())
    with pytest.raises(ConfigError, match="has no predict"):
        evaluate({"x": _NoPredict()}, paper_grid(1)[:1], executor="serial", progress=False)
    assert not any(tmp_path.iterdir())


def test_a_block_with_weights_of_the_wrong_length_is_named(monkeypatch):
    from baselines.mpc.model import Block

    original = MPCModel.block_walking

    def bad_weights(self, terms):
        b = original(self, terms)
        return Block(b.A, b.lower, b.upper, np.ones(b.rows + 1))

    monkeypatch.setitem(__import__("baselines.mpc.model", fromlist=["_BLOCK_METHODS"])._BLOCK_METHODS,
                        "walking", bad_weights)
    ctrl = mpc_ttd()
    state = Plant(RobotConfig(), preset("fine")).initial_state()
    zones = DangerZones(0.0, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.arange(0))
    with pytest.raises(ConfigError, match=r"block 'walking' has \d+ rows but weights of shape \(\d+,\)"):
        ctrl.step(state, zones, np.array([0.5, 0.0]))
