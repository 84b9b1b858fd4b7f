"""What determines an episode besides its scenario, as a digest stored with every row.

A row of ``episodes.csv`` is a deterministic function of (policy, preset, scenario) *and* of the
settings of the run: the policy's identity (a baseline's name, a saved model's file hash, an
object's class), the env controller it runs on, the environment arguments (``max_time`` ...) and
the grid's base seed. :func:`episode_settings` describes them as a JSON-able dict and digests it
into the 16-hex-digit ``settings`` column; the harness refuses to add rows to a directory whose
rows of the same (policy, preset) carry another digest, naming both settings.

Environment arguments equal to the environment's defaults are dropped before digesting, so
``max_time=20`` (the default) and no ``max_time`` are the same settings. The crowd model
(``crowd_model``, ``crowd_params``) enters only when it is not the default blind crowd, with its
full validated parameters (so blind rows keep their digests). The MPC's solver backend
(``controller_options={"solver": ...}``) enters whenever it is not ``"daqp"`` (the solver of
every result made before the exact ``"sequential"`` backend became the default), so rows of the
two solvers never share a digest.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["digest", "episode_settings", "policy_identity", "standard_json"]


def standard_json(value: Any) -> Any:
    """``value`` with non-finite floats turned into the strings ``"inf"``, ``"-inf"``, ``"nan"``
    and tuples into lists, so that ``json.dumps(..., allow_nan=False)`` writes standard JSON."""
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return value
    if isinstance(value, Mapping):
        return {str(k): standard_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [standard_json(v) for v in value]
    if isinstance(value, (str, int, bool)) or value is None:
        return value
    try:  # numpy scalars
        return standard_json(value.item())
    except AttributeError:
        return str(value)


def _file_sha256(path: Path) -> str:
    digest_ = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest_.update(block)
    return digest_.hexdigest()


def policy_identity(spec: Any, policy: Any) -> dict[str, Any]:
    """How the policy of ``spec`` (resolved as ``policy``) is identified in the settings.

    A baseline name: ``{"baseline": name}``; a saved model: ``{"model_sha256": ...}`` of its
    archive and ``{"metadata_sha256": ...}`` of its ``model.json`` (a retrained model at the same
    path is another policy); an object: its class ``module.qualname``.
    """
    model_path = getattr(policy, "path", None)
    if model_path is not None and hasattr(policy, "metadata"):
        from agents.policy import metadata_path

        zip_path = Path(model_path)
        return {
            "model_sha256": _file_sha256(zip_path),
            "metadata_sha256": _file_sha256(metadata_path(zip_path)),
        }
    if isinstance(spec, (str, os.PathLike)):
        return {"baseline": os.fspath(spec)}
    cls = type(policy)
    return {"object": f"{cls.__module__}.{cls.__qualname__}"}


def _env_defaults() -> dict[str, Any]:
    from ttd_gym.envs.crowd_walk import CrowdWalkEnv

    parameters = inspect.signature(CrowdWalkEnv.__init__).parameters
    return {n: p.default for n, p in parameters.items() if p.default is not inspect.Parameter.empty}


def _plain_number(value: Any) -> Any:
    value = standard_json(value)
    if isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    return value


def _same(a: Any, b: Any) -> bool:
    a, b = _plain_number(a), _plain_number(b)
    return type(a) is type(b) and a == b


def _canonical_crowd(kept: dict[str, Any]) -> dict[str, Any]:
    """The crowd model's part of the settings: a non-blind model with *all* its parameters.

    ``crowd_model="blind"`` (the default) and no parameters are dropped like any default, so the
    blind crowd's rows keep the digest they had before crowd models existed; any other model is
    described by its name and its full validated parameters (``{"awareness": 1.0}`` and no
    parameters are then the same settings, and a parameter's default is pinned in the digest).
    """
    if "crowd_model" not in kept and "crowd_params" not in kept:
        return kept
    from ttd_gym.crowd_models import crowd_model_config

    name = kept.get("crowd_model", "blind")
    params = crowd_model_config(name, kept.get("crowd_params")).as_dict()
    kept = {k: v for k, v in kept.items() if k not in ("crowd_model", "crowd_params")}
    if name != "blind" or params:
        kept["crowd_model"] = name
        if params:
            kept["crowd_params"] = params
    return dict(sorted(kept.items()))


#: The MPC's solver when every result before 2026-12-16 was made: rows made with it keep the
#: digest they had before the solver became a setting.
LEGACY_SOLVER = "daqp"


def _default_solver() -> str:
    from baselines.mpc.controller import MPCController

    return str(inspect.signature(MPCController.__init__).parameters["solver"].default)


def _canonical_controller(kept: dict[str, Any]) -> dict[str, Any]:
    """The MPC's solver enters the settings whenever it is not :data:`LEGACY_SOLVER`, *including*
    when it is the default (so results made with the old default and the new one never mix, and
    ``controller_options={"solver": "daqp"}`` resumes the older results). The other controller
    options enter as given."""
    options = dict(kept.pop("controller_options", None) or {})
    solver = options.pop("solver", _default_solver())
    if solver != LEGACY_SOLVER:
        kept["solver"] = solver
    if options:
        kept["controller_options"] = options
    return dict(sorted(kept.items()))


def episode_settings(
    identity: Mapping[str, Any],
    controller: str,
    env_kwargs: Mapping[str, Any],
    base_seed: int | None = None,
) -> dict[str, Any]:
    """The settings description of one policy's episodes (JSON values only)."""
    defaults = _env_defaults()
    kept = {
        k: v for k, v in sorted(env_kwargs.items())
        if not (k in defaults and _same(standard_json(v), standard_json(defaults[k])))
    }
    kept = _canonical_controller(_canonical_crowd(kept))
    settings: dict[str, Any] = {
        "policy": dict(identity),
        "controller": controller,
        "env_kwargs": {k: _plain_number(v) for k, v in kept.items()},
    }
    if base_seed is not None:
        settings["base_seed"] = int(base_seed)
    return settings


def digest(settings: Mapping[str, Any]) -> str:
    """The 16-hex-digit digest of a settings description (canonical JSON, SHA-256)."""
    text = json.dumps(standard_json(settings), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]
