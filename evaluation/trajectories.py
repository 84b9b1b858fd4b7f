"""Per-episode trajectories (``ttd-gym evaluate --store-trajectories``): record, save, load, replay.

With ``evaluate(..., out=DIR, store_trajectories=True)`` every episode run writes
``DIR/trajectories/<policy>/<scenario id>.npz`` (``numpy.savez_compressed``), one entry per
sampling instant ``i = 0..S`` (the reset, then after each step):

========================  ==============  ===============================================
array                     shape           meaning
========================  ==============  ===============================================
``time``                  (S+1,)          [s]
``com``, ``com_velocity`` (S+1, 2)        robot CoM position [m] and velocity [m/s]
``cop``                   (S+1, 2)        CoP [m]
``feet``, ``stance``      (S+1, 2, 2)/()  foot centres [m]; stance foot (0 left, 1 right, -1 double)
``people``                (S+1, Z, 2)     true people's centres [m]
``people_velocities``     (S+1, Z, 2)     true people's velocities [m/s]
``zone_centres``          (S+1, P, 2)     danger zones perceived at the instant (padded with nan)
``zone_radii``            (S+1, P)        their radii now [m] (nan padding)
``zone_velocities``       (S+1, P, 2)     their estimated velocities [m/s] (nan padding)
``plan_path``             (S+1, L, 2)     CoM path of the followed plan from the instant (nan padding)
``action``                (S+1, 2)        the policy's action applied after the instant (nan at S)
``reference_velocity``    (S+1, 2)        [m/s] the reference given to the MPC over the step ending here
``ttd``                   (S+1,)          [s] TTD of the followed plan (inf: none)
``collision``             (S+1,)          a contact in the step ending at the instant
``fallback``              (S+1,)          the controller kept its previous plan in that step
``clearance``             (S+1,)          [m] the step's sampled minimum surface distance
========================  ==============  ===============================================

and ``meta`` (a JSON string: policy, scenario, preset, radii, field of view, sole size,
controller). :func:`recompute` derives episode metrics from a trajectory alone, and
:func:`scenes` the renderer's frames (``ttd-gym render --from DIR --episode POLICY/SCENARIO``).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from evaluation.errors import StorageError
from ttd_gym.errors import ConfigError

__all__ = ["TrajectoryRecorder", "load_trajectory", "recompute", "scenes", "trajectory_path"]

DIRECTORY = "trajectories"


def trajectory_path(out: str | os.PathLike, policy: str, scenario: str) -> Path:
    """Where the trajectory of ``policy`` on ``scenario`` is stored under the evaluation ``out``."""
    if not re.fullmatch(r"[^/\\\0]+", policy) or policy in (".", ".."):
        raise ConfigError(f"policy name {policy!r} cannot name a trajectory file")
    return Path(out) / DIRECTORY / policy / f"{scenario}.npz"


class TrajectoryRecorder:
    """Collects the instants of one episode from the environment (see the module docstring)."""

    def __init__(self, meta: dict[str, Any]) -> None:
        self.meta = dict(meta)
        self._rows: list[dict[str, Any]] = []

    def record(self, env: Any, info: dict[str, Any], action: np.ndarray | None) -> None:
        """Add the instant now (after a reset or a step); ``action``: the one that led here."""
        from ttd_gym.rendering import Scene

        scene = env._scene(Scene)
        last = env.last_control
        if self._rows and action is not None:
            self._rows[-1]["action"] = np.asarray(action, dtype=np.float64).reshape(2)
        self._rows.append({
            "time": float(info["time"]),
            "com": np.asarray(info["com"], dtype=np.float64),
            "com_velocity": np.asarray(info["com_velocity"], dtype=np.float64),
            "cop": np.asarray(info["cop"], dtype=np.float64),
            "feet": np.asarray(scene.feet, dtype=np.float64),
            "stance": int(scene.stance),
            "people": np.asarray(scene.people, dtype=np.float64),
            "people_velocities": np.asarray(scene.people_velocities, dtype=np.float64),
            "zone_centres": np.asarray(scene.zone_centres, dtype=np.float64),
            "zone_radii": np.asarray(scene.zone_radii, dtype=np.float64),
            "zone_velocities": np.asarray(scene.zone_velocities, dtype=np.float64).reshape(-1, 2),
            "plan_path": (np.asarray(scene.plan_path, dtype=np.float64) if scene.plan_path is not None
                          else np.zeros((0, 2))),
            "action": np.full(2, np.nan),
            "reference_velocity": np.asarray(info["reference_velocity"], dtype=np.float64),
            "ttd": float(info["ttd"]),
            "collision": bool(info["collision"]),
            "fallback": bool(last.fallback) if last is not None else False,
            "clearance": float(info["clearance"]),
        })
        if len(self._rows) == 1:
            self.meta.update(robot_radius=float(scene.robot_radius), fov_radius=float(scene.fov_radius),
                             person_radius=float(scene.person_radius), sole_size=list(scene.sole_size),
                             controller=str(scene.controller))

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded instants as arrays (zones and plan paths padded with nan)."""
        rows = self._rows
        out: dict[str, np.ndarray] = {}
        for key in ("time", "com", "com_velocity", "cop", "feet", "stance", "people", "people_velocities",
                    "action", "reference_velocity", "ttd", "collision", "fallback", "clearance"):
            out[key] = np.stack([np.asarray(r[key]) for r in rows])
        for key, width in (("zone_centres", 2), ("zone_radii", 0), ("zone_velocities", 2), ("plan_path", 2)):
            longest = max(len(r[key]) for r in rows)
            shape = (len(rows), longest) + ((width,) if width else ())
            padded = np.full(shape, np.nan)
            for i, r in enumerate(rows):
                padded[i, : len(r[key])] = r[key]
            out[key] = padded
        return out

    def save(self, path: str | os.PathLike) -> Path:
        """Write the trajectory to ``path`` (compressed ``.npz``, written atomically)."""
        path = Path(path)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(tmp, meta=np.array(json.dumps(self.meta, sort_keys=True)), **self.arrays())
            os.replace(tmp, path)
        except OSError as error:
            tmp.unlink(missing_ok=True)
            raise StorageError(f"cannot write the trajectory {path}: {error.strerror or error}") from error
        return path


def load_trajectory(path: str | os.PathLike) -> dict[str, Any]:
    """A stored trajectory: its arrays and ``meta`` (a dict)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no stored trajectory at {os.fspath(path)!r} (run ttd-gym evaluate --store-trajectories)")
    try:
        with np.load(path, allow_pickle=False) as data:
            out: dict[str, Any] = {key: data[key] for key in data.files}
    except (OSError, ValueError) as error:
        raise StorageError(f"cannot read the trajectory {path}: {error}") from error
    out["meta"] = json.loads(str(out["meta"]))
    return out


def recompute(trajectory: dict[str, Any]) -> dict[str, Any]:
    """Episode metrics from a stored trajectory alone: ``collided``, ``episode_length``,
    ``distance_walked`` (the same sum as the harness), ``min_distance`` (the steps' clearances),
    ``fallbacks``, ``min_ttd`` and ``mean_ttd`` (capped at ``horizon`` when the meta has it)."""
    com = trajectory["com"]
    steps = len(com) - 1
    distance = 0.0
    for i in range(steps):
        distance += float(np.linalg.norm(com[i + 1] - com[i]))
    ttd = trajectory["ttd"][1:]
    horizon = float(trajectory["meta"].get("horizon_time", math.inf))
    capped = np.minimum(ttd, horizon)
    return {
        "collided": bool(trajectory["collision"][1:].any()),
        "episode_length": int(steps),
        "distance_walked": distance,
        "min_distance": float(np.min(trajectory["clearance"][1:])) if steps else math.inf,
        "fallbacks": int(trajectory["fallback"][1:].sum()),
        "min_ttd": float(np.min(capped)) if steps else math.nan,
        "mean_ttd": float(np.mean(capped)) if steps else math.nan,
    }


def scenes(trajectory: dict[str, Any]) -> Iterator[Any]:
    """The renderer's :class:`~ttd_gym.rendering.Scene` of every stored instant."""
    from ttd_gym.rendering import Scene

    meta = trajectory["meta"]
    footsteps: list[np.ndarray] = []
    for i in range(len(trajectory["time"])):
        for foot in trajectory["feet"][i]:
            if not any(np.array_equal(foot, f) for f in footsteps):
                footsteps.append(foot.copy())
        keep = ~np.isnan(trajectory["zone_radii"][i])
        plan = trajectory["plan_path"][i]
        plan = plan[~np.isnan(plan[:, 0])] if plan.size else plan
        yield Scene(
            time=float(trajectory["time"][i]),
            com=trajectory["com"][i],
            feet=trajectory["feet"][i],
            stance=int(trajectory["stance"][i]),
            robot_radius=float(meta["robot_radius"]),
            fov_radius=float(meta["fov_radius"]),
            cop_trail=trajectory["cop"][: i + 1],
            footsteps=np.array(footsteps).reshape(-1, 2),
            sole_size=tuple(meta["sole_size"]),
            people=trajectory["people"][i],
            people_velocities=trajectory["people_velocities"][i],
            person_radius=float(meta["person_radius"]),
            zone_centres=trajectory["zone_centres"][i][keep],
            zone_radii=trajectory["zone_radii"][i][keep],
            zone_velocities=trajectory["zone_velocities"][i][keep],
            plan_path=plan if i > 0 and len(plan) else None,
            reference_velocity=trajectory["reference_velocity"][i],
            ttd=float(trajectory["ttd"][i]),
            collision_count=int(trajectory["collision"][: i + 1].sum()),
            controller=str(meta["controller"]),
        )
