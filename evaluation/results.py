"""Episode results on disk: the ``episodes.csv`` schema, an append-only store, and loading.

One row per (policy, preset, scenario) episode. The store is append-only and crash-tolerant:

* the header is written once, when the file is created;
* each row is written with a single ``write`` of one complete line, then flushed and fsynced,
  so an interrupted run loses at most the episode in flight;
* on opening, a last line without its newline (a run killed mid-write) is cut off, and the keys
  of the complete rows are read so that a resumed run repeats nothing.

Floats are written with Python's ``repr`` (shortest round-tripping form), ``nan`` for missing
values and ``inf`` for infinite ones, so a table read back is bit-identical to the one written.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ttd_gym.errors import ConfigError

__all__ = [
    "COLUMNS",
    "KEY_COLUMNS",
    "SORT_COLUMNS",
    "ResultStore",
    "format_row",
    "key_of",
    "load_results",
    "rows_to_frame",
    "sort_results",
]

#: Columns of ``episodes.csv``, in order, with their meaning and unit.
COLUMNS: dict[str, str] = {
    "policy": "policy name (str)",
    "preset": "discretisation preset, 'fine' or 'paper' (str)",
    "scenario": "scenario id, see evaluation.scenarios.Scenario.id (str)",
    "crowd_size": "number of people Z [-]",
    "position_error": "perception position error |z~| [m]",
    "velocity_error": "perception velocity error |z~dot| [m/s]",
    "crowd_index": "index of the crowd in its condition [-]",
    "seed": "seed given to env.reset [-]",
    "collided": "a collision ended the episode (bool)",
    "collision_time": "time of first contact [s]; nan without collision",
    "relative_velocity": "|c_dot - z_dot| at first contact [m/s]; nan without collision",
    "robot_speed": "|c_dot| at first contact [m/s]; nan without collision",
    "normal_speed": "closing speed along the contact normal [m/s]; nan without collision",
    "min_distance": "minimum clearance (surface distance) to the true people [m]; inf if none met",
    "distance_walked": "length of the CoM path [m]",
    "mean_speed": "distance_walked / duration [m/s]",
    "mean_ttd": "mean over steps of the TTD, each capped at the MPC horizon N T [s]",
    "min_ttd": "minimum over steps of the TTD, each capped at the MPC horizon N T [s]",
    "fallbacks": "steps on which the controller kept its previous plan [-]",
    "solver_failures": "steps whose solver status was not 'optimal' [-]",
    "episode_length": "number of env steps [-]",
    "duration": "simulated time at the end of the episode [s]",
    "wall_time": "wall-clock time of the episode [s] (not deterministic)",
}

#: A row is identified by these columns.
KEY_COLUMNS: tuple[str, ...] = ("policy", "preset", "scenario")
#: The canonical order of a results table.
SORT_COLUMNS: tuple[str, ...] = (
    "policy",
    "preset",
    "crowd_size",
    "position_error",
    "velocity_error",
    "crowd_index",
    "seed",
)

_INT_COLUMNS = ("crowd_size", "crowd_index", "seed", "fallbacks", "solver_failures", "episode_length")
_STR_COLUMNS = ("policy", "preset", "scenario")
_BOOL_COLUMNS = ("collided",)


def _format_value(name: str, value: Any) -> str:
    if name in _STR_COLUMNS:
        text = str(value)
        if not text or any(c in text for c in ",\n\r\""):
            raise ConfigError(f"results column {name!r} must be a plain non-empty string, got {value!r}")
        return text
    if name in _BOOL_COLUMNS:
        return "True" if bool(value) else "False"
    if name in _INT_COLUMNS:
        return str(int(value))
    value = float(value)
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return repr(value)


def format_row(row: Mapping[str, Any]) -> str:
    """One CSV line (with its newline) for ``row``, which must hold every column of COLUMNS."""
    missing = [c for c in COLUMNS if c not in row]
    if missing:
        raise ConfigError(f"result row lacks columns {missing}; it has {sorted(row)}")
    return ",".join(_format_value(c, row[c]) for c in COLUMNS) + "\n"


_HEADER = ",".join(COLUMNS) + "\n"


def _read_frame(text: str) -> pd.DataFrame:
    dtypes = {c: str for c in _STR_COLUMNS}
    dtypes.update({c: np.int64 for c in _INT_COLUMNS})
    options: dict[str, Any] = {}
    if int(pd.__version__.split(".")[0]) < 3:  # pandas 3 parses floats exactly by default
        options["float_precision"] = "round_trip"
    frame = pd.read_csv(
        io.StringIO(text),
        dtype=dtypes,
        keep_default_na=False,
        na_values={c: ["nan"] for c in COLUMNS if c not in _STR_COLUMNS},
        **options,
    )
    for c in _BOOL_COLUMNS:
        if frame[c].dtype != bool:
            frame[c] = frame[c].map({"True": True, "False": False, True: True, False: False}).astype(bool)
    return frame


class ResultStore:
    """The append-only ``episodes.csv`` of one evaluation directory."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._file: io.TextIOWrapper | None = None

    def open(self) -> pd.DataFrame:
        """Create or repair the file, open it for appending and return the rows already there."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        if not self.path.exists() or self.path.stat().st_size == 0:
            with open(self.path, "w", encoding="utf-8", newline="") as f:
                f.write(_HEADER)
                f.flush()
                os.fsync(f.fileno())
        else:
            self._repair()
        existing = self.read()
        self._file = open(self.path, "a", encoding="utf-8", newline="")
        return existing

    def _repair(self) -> None:
        """Cut a last line left without its newline by a killed writer; check the header."""
        with open(self.path, "rb+") as f:
            data = f.read()
            cut = data.rfind(b"\n") + 1
            if cut < len(data):
                f.seek(cut)
                f.truncate()
        with open(self.path, encoding="utf-8", newline="") as f:
            header = f.readline()
        if header == "":
            with open(self.path, "w", encoding="utf-8", newline="") as f:
                f.write(_HEADER)
        elif header != _HEADER:
            raise ConfigError(
                f"{self.path} has columns {header.strip().split(',')}, expected {list(COLUMNS)}: "
                "it was written by another version; use another output directory"
            )

    def read(self) -> pd.DataFrame:
        """Every complete row of the file (an empty table with the columns if none)."""
        return load_results(self.path)

    def append(self, row: Mapping[str, Any]) -> None:
        """Write one row durably (single write of a complete line, flush, fsync)."""
        if self._file is None:
            raise ConfigError("ResultStore.append called before open()")
        self._file.write(format_row(row))
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> ResultStore:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def load_results(path: str | os.PathLike) -> pd.DataFrame:
    """Read an ``episodes.csv`` (or the one inside a directory) into a typed DataFrame.

    A last line without its newline (an interrupted write) is ignored. Duplicate keys keep the
    first row.
    """
    path = Path(path)
    if path.is_dir():
        path = path / "episodes.csv"
    if not path.exists():
        raise ConfigError(f"no results at {path}: run `ttd-gym evaluate --out {path.parent}` first")
    text = path.read_text(encoding="utf-8")
    cut = text.rfind("\n") + 1
    text = text[:cut]
    if not text:
        text = _HEADER
    first = text.split("\n", 1)[0] + "\n"
    if first != _HEADER:
        raise ConfigError(f"{path} is not an episodes.csv of this version (header {first.strip()!r})")
    frame = _read_frame(text)
    return frame.drop_duplicates(subset=list(KEY_COLUMNS), keep="first").reset_index(drop=True)


def sort_results(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` in the canonical order (policy, preset, condition, crowd index), fresh index."""
    return frame.sort_values(list(SORT_COLUMNS), kind="mergesort").reset_index(drop=True)


def rows_to_frame(rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """A typed DataFrame of in-memory rows, exactly as if written to and read from a CSV."""
    return _read_frame(_HEADER + "".join(format_row(r) for r in rows))


def key_of(row: Mapping[str, Any]) -> tuple[str, str, str]:
    """The (policy, preset, scenario) key of a row."""
    return (str(row["policy"]), str(row["preset"]), str(row["scenario"]))
