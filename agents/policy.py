"""Saved models: metadata (``model.json``), :func:`load` and :class:`LearnedPolicy`.

A trained model is ``DIR/model.zip`` (stable-baselines3's archive) next to ``DIR/model.json``::

    {"format": "ttd-gym-agent/1", "name": "ppo_mpc_ttd", "algo": "ppo", "controller": "mpc_ttd",
     "preset": "fine", "env_id": "ttd_gym/CrowdWalk-v0", "env_kwargs": {...},
     "observation": {"shape": [72], "layout_id": "crowd_walk-v0/k8/...", "observed_zones": 8,
                     "fields": [...]},
     "action_space": {"shape": [2], "low": [-1, -1], "high": [1, 1]},
     "policy_kwargs": {...}, "algo_kwargs": {...}, "seed": 0, "timesteps": 1000,
     "num_timesteps": 1024, "n_envs": 2, "validation": {...}, "training": {...},
     "versions": {"ttd_gym": ..., "stable_baselines3": ..., "torch": ..., "gymnasium": ...,
                  "numpy": ..., "python": ...}}

Loading is safe by default: SB3 stores some entries of the archive's ``data`` as cloudpickle
(``:serialized:``), and unpickling them would run whatever code a crafted file holds. :func:`load`
never unpickles them: it rebuilds each one it knows (the policy and buffer classes from the
algorithm, the spaces from ``model.json`` and the environment, schedules from their recorded
constants, run-time buffers as None) and refuses an archive with any other serialized entry. The
weights (``*.pth``) are read by ``torch.load(weights_only=True)``, which admits tensors only. An
archive that needs real unpickling (e.g. a custom policy class) loads only with ``trust=True``
(``ttd-gym evaluate --trust-model``), with a warning.

Only this module and :mod:`agents.training` import torch / stable-baselines3, lazily.
"""

from __future__ import annotations

import json
import os
import re
import warnings
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.errors import ModelLoadError, ModelMismatchError
from agents.layout import ObservationLayout, layout_of_env
from ttd_gym.errors import ConfigError

__all__ = ["FORMAT", "ALGOS", "ON_POLICY", "POLICIES", "LearnedPolicy", "load", "read_metadata", "metadata_path"]

FORMAT = "ttd-gym-agent/1"
#: Supported algorithms: name -> the class (``module:Class``) implementing it.
ALGOS: dict[str, str] = {
    "ppo": "stable_baselines3:PPO",
    "sac": "stable_baselines3:SAC",
    "recurrent_ppo": "sb3_contrib:RecurrentPPO",
    "ppo_lagrangian": "agents.lagrangian:LagrangianPPO",
}
#: The policy alias each algorithm trains with (an MLP; an LSTM for RecurrentPPO).
POLICIES: dict[str, str] = {"ppo": "MlpPolicy", "sac": "MlpPolicy", "recurrent_ppo": "MlpLstmPolicy", "ppo_lagrangian": "MlpPolicy"}
#: The algorithms that learn from rollouts (on-policy); the others keep a replay buffer.
ON_POLICY = ("ppo", "recurrent_ppo", "ppo_lagrangian")


def algo_class(algo: str) -> Any:
    """The class of ``algo`` (one of :data:`ALGOS`), imported on demand.

    ``recurrent_ppo`` needs ``sb3-contrib`` (in the ``rl`` extra); without it a
    :class:`ConfigError` says how to install it.
    """
    if algo not in ALGOS:
        raise ConfigError(f"algo must be one of {sorted(ALGOS)}, got {algo!r}")
    import importlib

    module, name = ALGOS[algo].split(":")
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError as error:
        raise ConfigError(f"algo {algo!r} needs the package {module!r} ({error}); install it with pip install -e '.[rl]'") from None


def _zip_path(path: str | os.PathLike) -> Path:
    p = Path(path)
    if p.is_dir():
        p = p / "model.zip"
    elif p.suffix != ".zip":
        raise ModelLoadError(f"{os.fspath(path)!r} is neither a model directory nor a .zip file")
    if not p.is_file():
        raise ModelLoadError(f"no saved model at {os.fspath(p)!r}")
    return p


def metadata_path(zip_path: str | os.PathLike) -> Path:
    """Where the metadata of a model archive is: ``X.json`` next to ``X.zip``, else ``model.json``
    in the same directory, else in the parent directory (checkpoints under ``DIR/checkpoints``)."""
    z = Path(zip_path)
    for candidate in (z.with_suffix(".json"), z.parent / "model.json", z.parent.parent / "model.json"):
        if candidate.is_file():
            return candidate
    raise ModelLoadError(f"no metadata for {os.fspath(z)!r}: expected {z.with_suffix('.json').name} next to it")


def read_metadata(path: str | os.PathLike) -> dict[str, Any]:
    """The metadata of a saved model (``path`` = its .zip, its directory or its .json)."""
    p = Path(path)
    meta_file = p if p.suffix == ".json" else metadata_path(_zip_path(p))
    try:
        meta = json.loads(meta_file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ModelLoadError(f"cannot read model metadata {os.fspath(meta_file)!r}: {error}") from error
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise ModelLoadError(f"{os.fspath(meta_file)!r} is not ttd-gym model metadata (format {found!r}, expected {FORMAT!r})")
    for key in ("algo", "controller", "preset", "observation", "env_kwargs"):
        if key not in meta:
            raise ModelLoadError(f"model metadata {os.fspath(meta_file)!r} lacks the field {key!r}")
    return meta


def _stored_layout(meta: Mapping[str, Any]) -> tuple[str, tuple[int, ...], Any]:
    obs = meta["observation"]
    try:
        return str(obs["layout_id"]), tuple(int(n) for n in obs["shape"]), obs.get("observed_zones")
    except (KeyError, TypeError, ValueError) as error:
        raise ModelLoadError(f"model metadata has a malformed 'observation' entry: {obs!r}") from error


def check_layout(meta: Mapping[str, Any], expected: ObservationLayout, where: str) -> None:
    """Raise :class:`ModelMismatchError` unless the stored layout is ``expected``."""
    layout_id, shape, zones = _stored_layout(meta)
    if layout_id != expected.layout_id or shape != expected.shape:
        raise ModelMismatchError(
            f"model {where!r} was trained on observation layout {layout_id} (shape {shape}, "
            f"observed_zones={zones}), but the environment produces {expected.describe()}; "
            "retrain the model, or run it in an environment with the same observed_zones and "
            "the ttd-gym version it was trained with"
        )


class LearnedPolicy:
    """A trained stable-baselines3 model behind the ``PolicyPredictor`` protocol of the harness.

    Attributes: ``name``, ``controller`` (the MPC the env must run), ``preset``, ``algo``,
    ``metadata`` (the ``model.json`` dict), ``path`` (the .zip), ``model`` (the SB3 model, CPU).
    Pickling stores the path only; unpickling loads the model again.
    """

    def __init__(self, model: Any, metadata: Mapping[str, Any], path: str | os.PathLike | None = None, name: str | None = None) -> None:
        self.model = model
        self.metadata: dict[str, Any] = dict(metadata)
        self.path = None if path is None else Path(path)
        self.algo: str = str(self.metadata["algo"])
        self.controller: str = str(self.metadata["controller"])
        self.preset: str = str(self.metadata["preset"])
        self.name: str = name or str(self.metadata.get("name") or f"{self.algo}_{self.controller}")
        self._shape = tuple(int(n) for n in self.metadata["observation"]["shape"])
        self._layout_id = str(self.metadata["observation"]["layout_id"])
        self.trusted = False  # loaded with trust=True (full unpickling)

    def __repr__(self) -> str:
        return f"LearnedPolicy({self.name!r}, algo={self.algo!r}, controller={self.controller!r}, preset={self.preset!r})"

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        if self.path is None:
            raise ConfigError(f"policy {self.name!r} has no saved file and cannot be pickled; save it first")
        return (load, (os.fspath(self.path), None, self.name, self.trusted))

    def reset(self, seed: int | None = None) -> None:
        """Seed the model's random generators (used by ``deterministic=False`` only)."""
        if seed is not None:
            self.model.set_random_seed(int(seed) % 2**32)

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The model's action for one observation ``(D,)`` or a batch ``(n, D)``."""
        obs = np.asarray(observation, dtype=np.float32)
        if obs.ndim not in (1, 2) or obs.shape[-1:] != self._shape:
            raise ModelMismatchError(
                f"policy {self.name!r} expects observations of layout {self._layout_id} (shape "
                f"{self._shape} or (n, {self._shape[0]})), got shape {obs.shape}"
            )
        return self.model.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)


_CONSTANT = re.compile(r"val=([-+0-9.eE]+)")


def _schedule(entry: Mapping[str, Any], fallback: float) -> Any:
    from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule

    match = _CONSTANT.search(str(entry.get("value_schedule", "")))
    return FloatSchedule(ConstantSchedule(float(match.group(1)) if match else float(fallback)))


def _train_freq(meta: Mapping[str, Any]) -> Any:
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    value = dict(meta.get("algo_kwargs") or {}).get("train_freq", 1)
    frequency, unit = (value, "step") if isinstance(value, int) else (value[0], value[1])
    return TrainFreq(int(frequency), TrainFrequencyUnit(unit))


def _safe_objects(zip_path: Path, meta: Mapping[str, Any], cls: Any) -> dict[str, Any]:
    """Replacements for every ``:serialized:`` entry of the archive, built without unpickling."""
    import gymnasium
    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer

    algo = str(meta["algo"])

    try:
        with zipfile.ZipFile(zip_path) as archive:
            data = json.loads(archive.read("data").decode("utf-8"))
    except (OSError, KeyError, UnicodeDecodeError, ValueError, zipfile.BadZipFile) as error:
        raise ModelLoadError(f"cannot load model {os.fspath(zip_path)!r} ({type(error).__name__}: {error})") from error
    if not isinstance(data, dict):
        raise ModelLoadError(f"model {os.fspath(zip_path)!r}: its 'data' entry is not a JSON object")

    def observation_space() -> Any:
        import ttd_gym  # noqa: F401  (registers the environment)

        kwargs = {k: v for k, v in dict(meta.get("env_kwargs") or {}).items() if k != "render_mode"}
        if meta.get("grid"):  # trained across a grid: the union of the conditions' spaces
            from agents.grid import CONDITION_KEYS, GridCrowdWalkEnv

            kwargs = {k: v for k, v in kwargs.items() if k not in CONDITION_KEYS}
            grid_env = GridCrowdWalkEnv(grid=meta["grid"], controller=meta["controller"], preset=meta["preset"], **kwargs)
            try:
                return grid_env.observation_space
            finally:
                grid_env.close()
        env = gymnasium.make(str(meta.get("env_id", "ttd_gym/CrowdWalk-v0")), controller=meta["controller"], preset=meta["preset"], **kwargs)
        try:
            return env.observation_space
        finally:
            env.close()

    def action_space() -> Any:
        spec = meta.get("action_space") or {}
        return gymnasium.spaces.Box(
            low=np.asarray(spec["low"], dtype=np.float32), high=np.asarray(spec["high"], dtype=np.float32), dtype=np.float32
        )

    rate = float(data.get("learning_rate", 3e-4)) if isinstance(data.get("learning_rate"), (int, float)) else 3e-4
    builders: dict[str, Callable[[Mapping[str, Any]], Any]] = {
        "policy_class": lambda _: cls.policy_aliases[POLICIES.get(algo, "MlpPolicy")],
        "observation_space": lambda _: observation_space(),
        "action_space": lambda _: action_space(),
        "rollout_buffer_class": lambda _: RolloutBuffer,
        "replay_buffer_class": lambda _: ReplayBuffer,
        "lr_schedule": lambda e: _schedule(e, rate),
        "clip_range": lambda e: _schedule(e, 0.2),
        "_last_obs": lambda _: None,
        "_last_episode_starts": lambda _: None,
        "_last_original_obs": lambda _: None,
        "ep_info_buffer": lambda _: None,
        "ep_success_buffer": lambda _: None,
        "train_freq": lambda _: _train_freq(meta),
        "target_entropy": lambda _: float(
            dict(meta.get("algo_kwargs") or {}).get("target_entropy", -float(np.prod(meta["action_space"]["shape"])))
        ),
    }
    objects: dict[str, Any] = {}
    for key, entry in data.items():
        if isinstance(entry, dict) and ":serialized:" in entry:
            if key not in builders:
                raise ModelLoadError(
                    f"model {os.fspath(zip_path)!r} stores {key!r} as pickled code, which ttd-gym does not "
                    "unpickle; if you trust the file's origin, load it with trust=True (ttd-gym "
                    "evaluate --trust-model)"
                )
            try:
                objects[key] = builders[key](entry)
            except (KeyError, TypeError, ValueError) as error:
                raise ModelLoadError(f"model {os.fspath(zip_path)!r}: cannot rebuild {key!r} from model.json ({error})") from error
    return objects


def load(
    path: str | os.PathLike,
    env_kwargs: Mapping[str, Any] | None = None,
    name: str | None = None,
    trust: bool = False,
) -> LearnedPolicy:
    """Load a saved model (its .zip or its directory) on the CPU, without unpickling anything.

    The model's stored observation layout must be the one that ``CrowdWalk-v0`` produces now with
    ``env_kwargs`` (default: the environment's defaults, which is what the evaluation harness
    runs, e.g. ``observed_zones=8``); otherwise :class:`ModelMismatchError`. A missing or corrupt
    archive or metadata raises :class:`ModelLoadError`. ``name`` overrides the recorded name.
    ``trust=True`` lets stable-baselines3 unpickle the archive's serialized entries (this runs
    code from the file: only for archives you trust) and warns.
    """
    if not isinstance(trust, bool):
        raise ConfigError(f"trust must be True or False, got {trust!r}")
    zip_path = _zip_path(path)
    meta = read_metadata(metadata_path(zip_path))
    check_layout(meta, layout_of_env(env_kwargs), os.fspath(zip_path))
    cls = algo_class(str(meta["algo"]))
    if trust:
        warnings.warn(
            f"loading {os.fspath(zip_path)!r} with trust=True: stable-baselines3 unpickles its serialized "
            "entries, which runs any code the file holds",
            UserWarning,
            stacklevel=2,
        )
        custom: dict[str, Any] | None = None
    else:
        custom = _safe_objects(zip_path, meta, cls)
    try:
        model = cls.load(os.fspath(zip_path), device="cpu", custom_objects=custom)
    except Exception as error:  # SB3 raises zipfile, pickle, torch and key errors alike
        hint = "" if trust else "; if it needs its pickled entries and you trust its origin, load it with trust=True"
        raise ModelLoadError(f"cannot load model {os.fspath(zip_path)!r} ({type(error).__name__}: {error}){hint}") from error
    space = model.observation_space
    if tuple(space.shape) != tuple(meta["observation"]["shape"]):
        raise ModelMismatchError(
            f"model {os.fspath(zip_path)!r}: its network takes observations of shape {tuple(space.shape)} "
            f"but its metadata says {meta['observation']['layout_id']} (shape {tuple(meta['observation']['shape'])})"
        )
    policy = LearnedPolicy(model, meta, zip_path, name=name)
    policy.trusted = trust
    return policy
