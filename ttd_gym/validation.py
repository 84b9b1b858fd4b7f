"""Small helpers that validate user input and raise :class:`~ttd_gym.errors.ConfigError`.

Each helper names the field, the value received and what is allowed, so that a bad value never
surfaces as a crash deep in numpy. They are used by every configuration dataclass of the project.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

import numpy as np

from ttd_gym.errors import ConfigError

__all__ = [
    "check_value_list",
    "check_finite",
    "check_positive",
    "check_nonnegative",
    "check_int",
    "check_interval",
    "check_pair",
    "check_choice",
    "check_array",
    "unknown_key_error",
    "from_mapping",
]

T = TypeVar("T")


def _is_real(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def check_finite(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise if it is not a finite real number."""
    if type(value) is float and math.isfinite(value):  # the common case, answered at once
        return value
    if not _is_real(value):
        raise ConfigError(f"{name} must be a finite real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be a finite real number, got {value!r}")
    return value


def check_positive(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise unless it is finite and > 0."""
    value = check_finite(name, value)
    if value <= 0.0:
        raise ConfigError(f"{name} must be > 0, got {value!r}")
    return value


def check_nonnegative(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise unless it is finite and >= 0."""
    value = check_finite(name, value)
    if value < 0.0:
        raise ConfigError(f"{name} must be >= 0, got {value!r}")
    return value


def check_int(name: str, value: Any, minimum: int | None = None, maximum: int | None = None) -> int:
    """Return ``value`` as an int, or raise unless it is an integer within [minimum, maximum]."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ConfigError(f"{name} must be an integer, got {value!r}")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ConfigError(f"{name} must be >= {minimum}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{name} must be <= {maximum}, got {value!r}")
    return value


def check_pair(name: str, value: Any, *, positive: bool = False) -> tuple[float, float]:
    """Return ``value`` as a pair of finite floats (each > 0 if ``positive``)."""
    try:
        first, second = value
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a pair of numbers, got {value!r}") from None
    check = check_positive if positive else check_finite
    return (check(f"{name}[0]", first), check(f"{name}[1]", second))


def check_interval(name: str, value: Any, *, strict: bool = False) -> tuple[float, float]:
    """Return ``value`` as a ``(low, high)`` pair of finite floats with ``low <= high``."""
    try:
        low, high = value
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a pair (low, high), got {value!r}") from None
    low = check_finite(f"{name}[0]", low)
    high = check_finite(f"{name}[1]", high)
    if low > high or (strict and low == high):
        relation = "<" if strict else "<="
        raise ConfigError(f"{name} must satisfy low {relation} high, got {value!r}")
    return (low, high)


def check_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """Return ``value`` if it is one of ``choices``; else raise with the list and a close match."""
    choices = list(choices)
    if isinstance(value, str) and value in choices:
        return value
    hint = ""
    if isinstance(value, str):
        close = difflib.get_close_matches(value, choices, n=1)
        if close:
            hint = f"; did you mean {close[0]!r}?"
    raise ConfigError(f"{name} must be one of {choices}, got {value!r}{hint}")


def finite_pair(u: np.ndarray) -> bool:
    """Whether both entries of a real array of shape (2,) are finite (the per-step checks of
    velocities and footsteps: ``np.isfinite(u).all()`` costs ~2 us on two numbers)."""
    return math.isfinite(u[0]) and math.isfinite(u[1])


def check_array(
    name: str, value: Any, shape: tuple[int | None, ...], *, finite: bool = True, copy: bool = True
) -> np.ndarray:
    """Return ``value`` as a float64 array of the given shape (``None`` = any length); with
    ``copy=False`` a float64 array is returned as it is (for callers that only read it)."""
    try:
        array = np.array(value, dtype=np.float64) if copy else np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a numeric array of shape {shape}, got {value!r}") from None
    have = array.shape
    if len(have) != len(shape):
        raise ConfigError(f"{name} must have shape {shape}, got shape {have}")
    for size, want in zip(have, shape):
        if want is not None and size != want:
            raise ConfigError(f"{name} must have shape {shape}, got shape {have}")
    if finite and not np.isfinite(array).all():
        raise ConfigError(f"{name} must contain only finite values, got {array.tolist()!r}")
    return array


def unknown_key_error(kind: str, key: str, known: Iterable[str]) -> ConfigError:
    """The error for an unknown keyword, with the known ones and the closest match."""
    known = sorted(known)
    close = difflib.get_close_matches(key, known, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    return ConfigError(f"unknown {kind} {key!r}{hint} (known: {', '.join(known)})")


def from_mapping(cls: type[T], mapping: Mapping[str, Any]) -> T:
    """Build the dataclass ``cls`` from a mapping, refusing unknown keys with a suggestion."""
    names = {field.name for field in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for key in mapping:
        if key not in names:
            raise unknown_key_error(f"{cls.__name__} field", key, names)
    return cls(**mapping)


def check_value_list(name: str, values: tuple, *, integer: bool) -> tuple:
    """A non-empty tuple of distinct values, each an int >= 0 (``integer``) or a finite float >= 0
    (a grid axis: crowd sizes, perception errors)."""
    if not values:
        raise ConfigError(f"{name} must not be empty")
    check = (lambda i, v: check_int(f"{name}[{i}]", v, minimum=0)) if integer else (
        lambda i, v: check_nonnegative(f"{name}[{i}]", v))
    out = tuple(check(i, v) for i, v in enumerate(values))
    if len(set(out)) != len(out):
        raise ConfigError(f"{name} has repeated values: {list(values)!r}")
    return out
