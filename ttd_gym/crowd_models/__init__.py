"""Crowd models: how the true people move (``crowd_model=`` of the environment and the harness).

Registry: a name and a lazy ``"module:Class"`` entry point per model. A model class has a
``Config`` frozen dataclass (its parameters, validated, units in the field comments) and is built
as ``Class(config)``; it meets :class:`~ttd_gym.crowd_models.base.CrowdModel`. Adding a model is
one new file and one line below (see ``docs/world.md``).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

from ttd_gym.crowd_models.base import (
    MAX_INTERNAL_STEP,
    CrowdModel,
    CrowdModelConfig,
    PeopleMotion,
    ReactiveConfig,
    ReactiveCrowd,
)
from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_choice, from_mapping

__all__ = [
    "CROWD_MODELS",
    "MAX_INTERNAL_STEP",
    "CrowdModel",
    "CrowdModelConfig",
    "PeopleMotion",
    "ReactiveConfig",
    "ReactiveCrowd",
    "crowd_model_class",
    "crowd_model_config",
    "crowd_model_names",
    "make_crowd_model",
]

#: name -> "module:Class" of every crowd model.
CROWD_MODELS: dict[str, str] = {
    "blind": "ttd_gym.crowd_models.blind:BlindCrowd",
    "orca": "ttd_gym.crowd_models.orca:OrcaCrowd",
    "social_force": "ttd_gym.crowd_models.social_force:SocialForceCrowd",
}


def crowd_model_names() -> list[str]:
    """Names of the registered crowd models."""
    return list(CROWD_MODELS)


def crowd_model_class(name: str) -> type:
    """The class registered as ``name`` (ConfigError naming the known ones otherwise)."""
    check_choice("crowd_model", name, CROWD_MODELS)
    module, _, attribute = CROWD_MODELS[name].partition(":")
    return getattr(importlib.import_module(module), attribute)


def crowd_model_config(name: str, params: Mapping[str, Any] | CrowdModelConfig | None = None) -> CrowdModelConfig:
    """The validated parameters of model ``name``: defaults updated by ``params``.

    Unknown parameter names raise a ConfigError with the known ones and the closest match.
    """
    cls = crowd_model_class(name)
    if isinstance(params, CrowdModelConfig):
        if not isinstance(params, cls.Config):
            raise ConfigError(
                f"crowd_params for crowd model {name!r} must be a {cls.Config.__name__}, got {type(params).__name__}"
            )
        return params
    if params is None:
        params = {}
    if not isinstance(params, Mapping):
        raise ConfigError(f"crowd_params must be a dict of {name!r} parameters or None, got {params!r}")
    return from_mapping(cls.Config, {str(k): v for k, v in params.items()})


def make_crowd_model(name: str, params: Mapping[str, Any] | CrowdModelConfig | None = None) -> CrowdModel:
    """Build the crowd model ``name`` with ``params`` (see :func:`crowd_model_config`)."""
    config = crowd_model_config(name, params)
    return crowd_model_class(name)(config)
