"""The Gymnasium environment ``ttd_gym/CrowdWalk-v0`` (issue 5).

Episodes are kept short (``max_time`` of a few periods) because every step solves the real MPC.
"""

from __future__ import annotations

import math
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding

import ttd_gym  # noqa: F401  (registers the environment)
from ttd_gym.config import CrowdConfig, PerceptionConfig, RobotConfig, preset
from ttd_gym.control import make_controller
from ttd_gym.crowd import Crowd, generate_crowd
from ttd_gym.envs.crowd_walk import OBSERVATION_FIELDS, REWARD_WEIGHTS, ZONE_FIELDS, CrowdWalkEnv
from ttd_gym.errors import ConfigError, SimulationError
from ttd_gym.perception import perceive
from ttd_gym.robot.plant import Plant

ENV_ID = "ttd_gym/CrowdWalk-v0"
CONTROLLERS = ("mpc_ttd", "mpc_ps")
# (preset, max_time): a few steps of each preset.
SHORT = {"fine": 1.0, "paper": 3.0}
HEAD = len(OBSERVATION_FIELDS)
SLOT = len(ZONE_FIELDS)


def make(**kwargs: object) -> CrowdWalkEnv:
    return gym.make(ENV_ID, **kwargs).unwrapped  # type: ignore[return-value]


def rollout(env: gym.Env, seed: int, actions: np.ndarray, options: dict | None = None) -> list:
    """[(obs, info)] at reset, then [(obs, reward, terminated, truncated, info)] per step."""
    obs, info = env.reset(seed=seed, options=options)
    out: list = [(obs, info)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            break
    return out


def no_warnings(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    assert [str(w.message) for w in caught] == []


# --- registration --------------------------------------------------------------------------------


def test_registered_without_time_limit() -> None:
    spec = gym.spec(ENV_ID)
    assert spec.entry_point == "ttd_gym.envs.crowd_walk:CrowdWalkEnv"
    assert spec.max_episode_steps is None
    env = gym.make(ENV_ID, max_time=0.3)
    assert not any(isinstance(w, gym.wrappers.TimeLimit) for w in _wrappers(env))
    env.close()


def _wrappers(env: gym.Env) -> list:
    chain = []
    while isinstance(env, gym.Wrapper):
        chain.append(env)
        env = env.env
    return chain


def test_module_colon_id_works_without_importing_the_package() -> None:
    code = (
        "import sys, gymnasium as gym, numpy as np\n"
        "assert 'ttd_gym' not in sys.modules\n"
        "env = gym.make('ttd_gym:CrowdWalk-v0', controller='mpc_ps', max_time=0.2)\n"
        "obs, _ = env.reset(seed=1)\n"
        "obs, r, te, tr, info = env.step(np.zeros(2, np.float32))\n"
        "print(type(env.unwrapped).__name__, obs.shape, info['time'])\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.split()[0] == "CrowdWalkEnv"


# --- API checkers --------------------------------------------------------------------------------


@pytest.mark.parametrize("preset_name", sorted(SHORT))
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_gymnasium_and_sb3_env_checkers_pass_without_warnings(controller: str, preset_name: str) -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    kwargs = dict(controller=controller, preset=preset_name, max_time=SHORT[preset_name])
    no_warnings(check_env, make(**kwargs))
    no_warnings(sb3_check_env, make(**kwargs))


def test_spaces_and_layout() -> None:
    env = make(observed_zones=5, max_time=0.5)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.observation_space.shape == (HEAD + 5 * SLOT,) == (51,)
    assert env.observation_space.dtype == np.float32
    assert np.all(env.observation_space.low < env.observation_space.high)
    assert env.max_steps == 5
    assert make(preset="paper").max_steps == 20
    assert make().max_steps == 200


# --- determinism, pickling, vectorisation ---------------------------------------------------------


def _assert_same_rollouts(a: list, b: list) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b, strict=True):
        assert len(ra) == len(rb)
        for xa, xb in zip(ra, rb, strict=True):
            np.testing.assert_equal(xa, xb)  # dicts recursively; NaN == NaN


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_same_seed_same_episode(controller: str, preset_name: str) -> None:
    max_time = {"fine": 2.0, "paper": 4.0}[preset_name]
    actions = np.random.default_rng(7).uniform(-1, 1, size=(40, 2)).astype(np.float32)
    kwargs = dict(controller=controller, preset=preset_name, max_time=max_time, position_error=0.15, velocity_error=0.05)
    a = rollout(make(**kwargs), 3, actions)
    b = rollout(make(**kwargs), 3, actions)
    _assert_same_rollouts(a, b)
    assert a[-1][3] is True  # ran to truncation: the whole episode was compared
    assert "solve_time" not in a[-1][-1]  # wall-clock values are not simulated content
    # a different seed draws a different crowd and perception errors
    c = rollout(make(**kwargs), 4, actions)
    assert not np.array_equal(a[0][0], c[0][0]) or not np.array_equal(a[-1][0], c[-1][0])


def test_solve_time_is_kept_out_of_info() -> None:
    env = make(max_time=0.3)
    _, info = env.reset(seed=0)
    assert env.unwrapped.last_timing == {"solve_time": 0.0}
    _, _, _, _, info = env.step(np.zeros(2))
    assert "solve_time" not in info
    timing = env.unwrapped.last_timing["solve_time"]
    assert isinstance(timing, float) and timing > 0.0


def test_env_pickles_mid_episode_and_continues_identically() -> None:
    env = make(max_time=1.5, position_error=0.3, velocity_error=0.1, render_mode="rgb_array")
    env.reset(seed=11)
    for _ in range(3):
        env.step(np.array([0.5, -0.2], np.float32))
    env.render()  # a live matplotlib figure must not block pickling
    clone = pickle.loads(pickle.dumps(env))
    actions = np.random.default_rng(0).uniform(-1, 1, size=(20, 2)).astype(np.float32)
    for a in actions:
        ra, rb = env.step(a), clone.step(a)
        for xa, xb in zip(ra, rb, strict=True):
            np.testing.assert_equal(xa, xb)
        if ra[2] or ra[3]:
            break
    assert ra[3] is True
    assert clone.render().shape == env.render().shape
    # the wrapped env made by gymnasium.make pickles too
    wrapped = gym.make(ENV_ID, max_time=0.3)
    wrapped.reset(seed=0)
    pickle.loads(pickle.dumps(wrapped))


def _serial_first_steps(seed: int, steps: int) -> list[np.ndarray]:
    env = make(controller="mpc_ps", max_time=1.0)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        out.append(env.step(np.zeros(2, np.float32))[0])
    return out


def test_async_vector_env_matches_serial() -> None:
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make(ENV_ID, controller="mpc_ps", max_time=1.0) for _ in range(2)]
    )
    try:
        obs, _ = envs.reset(seed=[5, 6])
        got = [obs]
        for _ in range(3):
            obs, reward, terminated, truncated, info = envs.step(np.zeros((2, 2), np.float32))
            got.append(obs)
        assert "com" in info and info["com"].shape == (2, 2)
    finally:
        envs.close()
    for i, seed in enumerate((5, 6)):
        want = _serial_first_steps(seed, 3)
        np.testing.assert_array_equal(np.array([g[i] for g in got]), np.array(want))


@pytest.mark.slow  # several seconds (worker processes): outside the inner-loop subset, in the full suite
def test_sb3_subproc_vec_env_matches_serial() -> None:
    from stable_baselines3.common.vec_env import SubprocVecEnv

    # SB3 starts workers with forkserver: they have not imported ttd_gym, so use the "module:id" form.
    vec = SubprocVecEnv([lambda: gym.make("ttd_gym:CrowdWalk-v0", controller="mpc_ps", max_time=1.0)] * 2)
    try:
        vec.seed(21)  # SB3 seeds env i with 21 + i
        got = [vec.reset()]
        for _ in range(3):
            obs, rewards, dones, infos = vec.step(np.zeros((2, 2), np.float32))
            got.append(obs)
        assert len(infos) == 2 and "cost" in infos[0]
    finally:
        vec.close()
    for i in range(2):
        want = _serial_first_steps(21 + i, 3)
        np.testing.assert_array_equal(np.array([g[i] for g in got]), np.array(want))


# --- the zero action is the MPC baseline -------------------------------------------------------------


@pytest.mark.parametrize("preset_name", ["fine", "paper"])
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_zero_action_reproduces_direct_controller_loop(controller: str, preset_name: str) -> None:
    max_time = {"fine": 3.0, "paper": 5.0}[preset_name]
    seed, errors = 2, dict(position_error=0.15, velocity_error=0.05)
    env = make(controller=controller, preset=preset_name, max_time=max_time, crowd_size=24, **errors)
    env.reset(seed=seed)
    env_states, env_zones = [env.robot_state], [env.zones]
    done = False
    while not done:
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        env_states.append(env.robot_state)
        env_zones.append(env.zones)
        done = terminated or truncated

    # The same episode written out by hand: crowd, controller, plant, perception, one rng.
    robot, sampling = RobotConfig(), preset(preset_name)
    rng, _ = seeding.np_random(seed)
    crowd = generate_crowd(CrowdConfig(size=24), rng, fov_radius=4.0)
    config = PerceptionConfig(fov_radius=4.0, **errors)
    ctrl = make_controller(controller)
    ctrl.configure(robot, sampling)
    ctrl.reset()
    plant = Plant(robot, sampling)
    state = plant.initial_state()
    zones = perceive(crowd, 0.0, state.position, config, rng)
    states, all_zones = [state], [zones]
    for _ in range(len(env_states) - 1):
        cs = ctrl.step(state, zones, np.array([0.5, 0.0]))
        state, _ = plant.step(state, cs.cop_velocity, cs.landing, cs.advance)
        zones = perceive(crowd, state.time, state.position, config, rng)
        states.append(state)
        all_zones.append(zones)

    assert env.crowd == crowd
    assert env_states == states  # exact: time, CoM state, feet, gait instant
    assert env_zones == all_zones
    if preset_name == "fine":
        assert states[-1].position[0] > 0.3  # it walked: the comparison covers a real gait
    assert any(len(z) for z in all_zones)  # and people were perceived
    assert info["ttd"] == cs.ttd and info["fallback"] == cs.fallback


# --- arguments and actions ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("controller", "mpc_tdd"),
        ("controller", 3),
        ("preset", "coarse"),
        ("preset", 0.1),
        ("crowd_size", -1),
        ("crowd_size", 2.5),
        ("position_error", -0.1),
        ("velocity_error", float("nan")),
        ("error_model", "gaussian"),
        ("max_adjustment", -0.3),
        ("reference_velocity", (0.5,)),
        ("reference_velocity", (0.5, float("inf"))),
        ("max_time", 0.0),
        ("observed_zones", -2),
        ("observed_zones", 1.5),
        ("continue_after_collision", "yes"),
        ("render_mode", "rgb"),
        ("robot", {"radius": 0.5}),
        ("crowd_config", 16),
        ("fov_radius", 0.0),
        ("reward_weights", [1.0]),
    ],
)
def test_bad_argument_raises_config_error_naming_it(name: str, value: object) -> None:
    with pytest.raises(ConfigError, match=name) as excinfo:
        CrowdWalkEnv(**{name: value})
    message = str(excinfo.value)
    assert "got" in message  # names the value received


def test_bad_argument_messages_list_the_choices() -> None:
    with pytest.raises(ConfigError, match=r"did you mean 'mpc_ttd'"):
        CrowdWalkEnv(controller="mpc_tdd")
    with pytest.raises(ConfigError, match=r"\['fine', 'paper'\]"):
        CrowdWalkEnv(preset="coarse")
    with pytest.raises(ConfigError, match=r"reward_weights key 'colision'; did you mean 'collision'"):
        CrowdWalkEnv(reward_weights={"colision": 5.0})
    with pytest.raises(ConfigError, match=r"reward_weights\['ttd'\]"):
        CrowdWalkEnv(reward_weights={"ttd": float("nan")})
    with pytest.raises(TypeError):
        CrowdWalkEnv(crowdsize=8)  # type: ignore[call-arg]


def test_controller_object_and_custom_discretisation_accepted() -> None:
    controller = make_controller("mpc_ps")
    env = CrowdWalkEnv(controller=controller, preset=preset("fine"), max_time=0.3)
    assert env.controller is controller
    env.reset(seed=0)
    assert env.step(np.zeros(2, np.float32))[4]["solver_status"] == "optimal"


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [0.0, np.inf], [0.0, -np.inf]])
def test_non_finite_action_raises(bad: list[float]) -> None:
    env = make(max_time=0.5)
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action must be finite"):
        env.step(np.array(bad, np.float32))


def test_action_shape_and_call_order_checked() -> None:
    env = CrowdWalkEnv(max_time=0.2)
    with pytest.raises(SimulationError, match="before reset"):
        env.step(np.zeros(2, np.float32))
    env.reset(seed=0)
    with pytest.raises(ConfigError, match=r"shape \(2,\)"):
        env.step(np.zeros(3, np.float32))
    env.step(np.zeros(2, np.float32))
    *_, truncated, _ = env.step(np.zeros(2, np.float32))
    assert truncated
    with pytest.raises(SimulationError, match="episode ended"):
        env.step(np.zeros(2, np.float32))
    with pytest.raises(ConfigError, match="did you mean 'crowd'"):
        env.reset(options={"crowds": Crowd.empty()})
    with pytest.raises(ConfigError, match="Crowd"):
        env.reset(options={"crowd": [[1.0, 0.0]]})


def test_actions_are_clipped_and_set_the_reference_velocity() -> None:
    kwargs = dict(controller="mpc_ps", max_time=0.6, max_adjustment=0.2)
    inside = rollout(make(**kwargs), 0, np.tile([[1.0, -1.0]], (6, 1)).astype(np.float32))
    outside = rollout(make(**kwargs), 0, np.tile([[7.0, -3.0]], (6, 1)).astype(np.float32))
    _assert_same_rollouts(inside, outside)
    info = inside[-1][-1]
    np.testing.assert_allclose(info["reference_velocity"], [0.7, -0.2])
    np.testing.assert_allclose(inside[-1][0][6:8], [0.7, -0.2], rtol=1e-6)
    assert info["rewards"]["action"] == pytest.approx(-REWARD_WEIGHTS["action"])
    # a different (in-range) action changes the walk
    other = rollout(make(**kwargs), 0, np.zeros((6, 2), np.float32))
    assert not np.array_equal(other[-1][-1]["com"], info["com"])


# --- observation contents ------------------------------------------------------------------------


def test_observation_fields_and_zone_slots() -> None:
    # Three people standing in the field of view at t = 0, one far away; K = 2 slots.
    people = [[3.0, 1.0], [1.5, -1.0], [2.0, 0.0], [12.0, 0.0]]
    crowd = Crowd.from_people(people, [[0.0, 0.0]] * 4)
    env = make(controller="mpc_ps", observed_zones=2, max_time=0.5)
    obs, info = env.reset(seed=0, options={"crowd": crowd})
    assert env.crowd is crowd
    assert obs in env.observation_space
    np.testing.assert_array_equal(obs[:8], [0, 0, 0, 0, 0, 0, 0.5, 0])  # at rest, centred, v_ref nominal
    assert obs[8] == 0.0 and obs[9] == 0.0  # double support, t = 0
    assert obs[10] == 1.0 and obs[11] == 1.0 and obs[12] == 0.0  # no plan yet: TTD reported +inf
    slots = obs[HEAD:].reshape(2, SLOT)
    # nearest first: (2, 0) at 2 m, then (1.5, -1) at 1.80 m -> order (1.5,-1), (2,0)
    np.testing.assert_allclose(slots[:, :2], [[1.5, -1.0], [2.0, 0.0]], rtol=1e-6)
    np.testing.assert_array_equal(slots[:, 4:], [[0.5, 0.0, 1.0], [0.5, 0.0, 1.0]])
    assert info["clearance"] == pytest.approx(math.hypot(1.5, 1.0) - 1.0)
    assert np.all(np.isnan(info["violations"])) and info["solver_status"] == "not_run"

    # With more slots than zones the rest are zero; all observations stay inside the space.
    env = make(controller="mpc_ttd", observed_zones=8, max_time=0.5, position_error=0.3, velocity_error=0.1)
    obs, _ = env.reset(seed=0, options={"crowd": crowd})
    slots = obs[HEAD:].reshape(8, SLOT)
    assert slots[:, 6].tolist() == [1, 1, 1, 0, 0, 0, 0, 0]
    assert np.all(slots[3:] == 0.0)
    np.testing.assert_allclose(slots[:3, 4:6], [[0.8, 0.1]] * 3, rtol=1e-6)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs in env.observation_space
        assert obs[10] == pytest.approx(min(info["ttd"], env.horizon_time) / env.horizon_time)
        assert obs[11] == float(math.isinf(info["ttd"]))
        done = terminated or truncated


# --- rewards, collisions, episode end -------------------------------------------------------------


def test_rewards_are_named_terms_that_sum_to_the_reward() -> None:
    weights = {"progress": 2.0, "ttd": 0.5}
    env = make(controller="mpc_ps", max_time=1.0, reward_weights=weights)
    env.reset(seed=0, options={"crowd": Crowd.empty()})
    x = env.robot_state.position[0]
    for _ in range(10):
        obs, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0], np.float32))
        terms = info["rewards"]
        assert set(terms) == set(REWARD_WEIGHTS)
        assert reward == pytest.approx(sum(terms.values()))
        assert terms["progress"] == pytest.approx(2.0 * (info["com"][0] - x) / (0.5 * 0.1))
        assert terms["ttd"] == 0.5  # nobody around: TTD = +inf, clipped to the horizon
        assert terms["collision"] == 0.0 and info["cost"] == 0.0
        assert terms["action"] == pytest.approx(-0.05 * 0.125)
        x = info["com"][0]
    assert truncated and not terminated
    assert x > 0.1  # it started walking (the first 0.4 s are the standing double support)


def _runner_crowd() -> Crowd:
    """One person running at the robot from behind: a collision within the first second."""
    return Crowd.from_people([[-3.0, 0.0]], [[3.0, 0.0]])


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_collision_terminates_with_details(controller: str) -> None:
    env = make(controller=controller, max_time=3.0)
    env.reset(seed=0, options={"crowd": _runner_crowd()})
    done, steps = False, 0
    while not done:
        _, reward, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        steps += 1
        done = terminated or truncated
    assert terminated and not truncated and steps < 10
    assert info["collision"] is True and info["cost"] == 1.0
    assert info["rewards"]["collision"] == -REWARD_WEIGHTS["collision"]
    assert info["time"] - 0.1 <= info["collision_time"] <= info["time"]
    assert info["person"] == 0 and info["clearance"] < 0.0
    assert info["relative_velocity"] > 1.5 and info["normal_speed"] > 0.0
    assert info["robot_speed"] >= 0.0


def test_continue_after_collision_keeps_recording_contacts() -> None:
    env = make(controller="mpc_ps", max_time=1.5, continue_after_collision=True)
    env.reset(seed=0, options={"crowd": _runner_crowd()})
    contacts, done = [], False
    while not done:
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        assert not terminated
        contacts.append(info["collision"])
        if info["collision"]:
            assert "collision_time" in info and info["cost"] == 1.0
        else:
            assert "collision_time" not in info
        done = truncated
    assert sum(contacts) >= 2  # the runner stays in contact over several steps
    assert info["collision_count"] == sum(contacts)
    assert len(contacts) == 15


# --- rendering ----------------------------------------------------------------------------------


def test_rgb_array_frames() -> None:
    env = make(render_mode="rgb_array", max_time=1.0, controller="mpc_ps")
    env.reset(seed=1, options={"crowd": Crowd.from_people([[2.5, 0.5], [9.0, 1.0]], [[-0.5, 0.0]] * 2)})
    first = env.render()
    for _ in range(5):
        env.step(np.zeros(2, np.float32))
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.shape == first.shape
    assert not np.array_equal(frame, first)  # the scene moved
    colours = {tuple(c) for c in frame.reshape(-1, 3)[::7]}
    assert len(colours) > 50  # a drawing, not a blank canvas
    env.close()
    env.close()  # idempotent


def test_no_rendering_work_without_render_mode() -> None:
    env = make(max_time=0.3, controller="mpc_ps")
    env.reset(seed=0)
    env.step(np.zeros(2, np.float32))
    assert env._renderer is None and env._cop_trail == [] and env._footsteps == []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert env.render() is None
    assert any("render_mode" in str(w.message) for w in caught)


def test_human_mode_returns_none_headless() -> None:
    env = make(render_mode="human", max_time=0.3, controller="mpc_ps")
    env.reset(seed=0)
    assert env.step(np.zeros(2, np.float32))[0].shape == env.observation_space.shape
    assert env.render() is None
    env.close()


def test_record_video(tmp_path) -> None:
    pytest.importorskip("moviepy", reason="gymnasium.wrappers.RecordVideo needs moviepy")
    videos = tmp_path / "videos"  # a folder that does not exist yet (RecordVideo warns otherwise)
    env = gym.wrappers.RecordVideo(
        gym.make(ENV_ID, render_mode="rgb_array", max_time=0.5, controller="mpc_ps"), str(videos)
    )
    env.reset(seed=0)
    done = False
    while not done:
        done = any(env.step(np.zeros(2, np.float32))[2:4])
    env.close()
    assert list(videos.glob("*.mp4"))


def test_plan_path_of_exhausted_or_empty_plans() -> None:
    from ttd_gym.envs.crowd_walk import _plan_path
    from ttd_gym.robot.gait import Support
    from ttd_gym.robot.plan import Plan

    com = np.zeros((1, 3, 2))
    com[0, 0] = (1.0, 2.0)
    empty = Plan(0.0, 0.1, Support(0, np.array([-1])), com, np.zeros((1, 2)), np.zeros((0, 2)), 3.47)
    np.testing.assert_array_equal(_plan_path(empty, 0.0), [[1.0, 2.0]])
    com = np.zeros((3, 3, 2))
    com[:, 0, 0] = (0.0, 0.1, 0.2)
    plan = Plan(0.0, 0.1, Support(0, np.array([-1, -1, -1])), com, com[:, 0, :], np.zeros((0, 2)), 3.47)
    path = _plan_path(plan, 0.05)
    np.testing.assert_array_equal(path[0], plan.trajectory().position(np.array(0.05)))  # from now on
    np.testing.assert_array_equal(path[-1], plan.trajectory().position(np.array(0.2)))
    np.testing.assert_array_equal(_plan_path(plan, 0.5), [[0.2, 0.0]])  # exhausted: its last CoM state
