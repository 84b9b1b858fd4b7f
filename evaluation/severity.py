"""Collision severity (SPEC 9): impact energy and the ISO/TS 15066 transient-contact speed.

Pure functions over a results table (columns of :data:`evaluation.results.COLUMNS`), from the
closing speed along the contact normal recorded at the first contact (``normal_speed``):

* impact energy ``E = 0.5 mu v_n^2`` with the reduced mass ``mu = m_R m_H / (m_R + m_H)`` of the
  robot (HRP-2, ``m_R = 58 kg``) and the body region's effective mass ``m_H``: the kinetic energy
  of the relative motion along the normal that a fully inelastic contact dissipates;
* ISO/TS 15066:2016, Annex A (eq. A.6): the largest permissible relative speed of a transient
  contact with a body region, ``v_max = F_T / sqrt(mu k)``, from the region's transient force
  limit ``F_T`` (twice its quasi-static limit), its effective spring constant ``k`` and
  effective mass ``m_H``. For the chest (F_T = 280 N, k = 25 N/mm, m_H = 40 kg) and HRP-2,
  ``v_max`` = 0.36 m/s.

Only the chest is built in (the region the issue and SPEC 9 name, with those values); any other
region is a :class:`BodyRegion` with the values of the standard's Table A.2 that the user cites.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from evaluation.metrics import wilson_interval
from ttd_gym.errors import ConfigError

__all__ = ["BodyRegion", "CHEST", "HRP2_MASS", "reduced_mass", "impact_energy", "permissible_speed",
           "severity_table"]

HRP2_MASS = 58.0  # [kg] HRP-2 (Kaneko et al. 2004)


@dataclass(frozen=True)
class BodyRegion:
    """A body region of the ISO/TS 15066 body model (Annex A)."""

    name: str
    transient_force: float  # [N] F_T, twice the quasi-static force limit
    spring_constant: float  # [N/m] k (the standard gives N/mm)
    effective_mass: float  # [kg] m_H

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError(f"BodyRegion.name must be a non-empty string, got {self.name!r}")
        for field in ("transient_force", "spring_constant", "effective_mass"):
            value = getattr(self, field)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"BodyRegion.{field} must be a finite number > 0, got {value!r}")


#: The chest: quasi-static limit 140 N (transient 280 N), k = 25 N/mm, effective mass 40 kg.
CHEST = BodyRegion("chest", transient_force=280.0, spring_constant=25e3, effective_mass=40.0)


def _mass(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"{name} must be a finite mass > 0 [kg], got {value!r}")
    return float(value)


def reduced_mass(robot_mass: float = HRP2_MASS, human_mass: float = CHEST.effective_mass) -> float:
    """``m_R m_H / (m_R + m_H)`` [kg]."""
    m_r, m_h = _mass("robot_mass", robot_mass), _mass("human_mass", human_mass)
    return m_r * m_h / (m_r + m_h)


def impact_energy(normal_speed: float | np.ndarray, robot_mass: float = HRP2_MASS,
                  human_mass: float = CHEST.effective_mass) -> float | np.ndarray:
    """``0.5 mu v_n^2`` [J] for closing speeds ``v_n`` [m/s] (NaN stays NaN)."""
    v = np.asarray(normal_speed, dtype=float)
    if np.any(v[np.isfinite(v)] < 0):
        raise ConfigError("normal_speed must be >= 0 (a closing speed)")
    out = 0.5 * reduced_mass(robot_mass, human_mass) * v**2
    return float(out) if out.ndim == 0 else out


def permissible_speed(region: BodyRegion = CHEST, robot_mass: float = HRP2_MASS) -> float:
    """ISO/TS 15066 eq. (A.6): ``F_T / sqrt(mu k)`` [m/s], ``mu`` with the region's mass."""
    if not isinstance(region, BodyRegion):
        raise ConfigError(f"region must be an evaluation.severity.BodyRegion, got {region!r}")
    mu = reduced_mass(robot_mass, region.effective_mass)
    return region.transient_force / math.sqrt(mu * region.spring_constant)


def severity_table(df: pd.DataFrame, region: BodyRegion = CHEST, robot_mass: float = HRP2_MASS,
                   confidence: float = 0.95) -> pd.DataFrame:
    """Per policy: collisions, impact energy (mean, median, max [J]) and the share of collisions
    whose closing speed is above the region's permissible speed, with its Wilson interval [%]."""
    missing = {"policy", "collided", "normal_speed"} - set(df.columns)
    if missing:
        raise ConfigError(f"severity_table needs columns {sorted(missing)}; the table has {sorted(df.columns)}")
    limit = permissible_speed(region, robot_mass)
    rows = []
    for policy, group in df.groupby("policy", sort=False):
        v = group.loc[group["collided"].astype(bool), "normal_speed"].to_numpy(dtype=float)
        v = v[np.isfinite(v)]
        energy = impact_energy(v, robot_mass, region.effective_mass) if v.size else np.zeros(0)
        above = int(np.sum(v > limit))
        low, high = wilson_interval(above, int(v.size), confidence) if v.size else (math.nan, math.nan)
        rows.append({
            "policy": policy,
            "collisions": int(v.size),
            "mean energy [J]": float(np.mean(energy)) if v.size else math.nan,
            "median energy [J]": float(np.median(energy)) if v.size else math.nan,
            "max energy [J]": float(np.max(energy)) if v.size else math.nan,
            f"above {limit:.2f} m/s [%]": 100.0 * above / v.size if v.size else math.nan,
            "95 % low": 100.0 * low,
            "95 % high": 100.0 * high,
        })
    return pd.DataFrame(rows).set_index("policy")
