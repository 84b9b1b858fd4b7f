"""Episode results on disk: the ``episodes.csv`` schema, an append-only store, and loading.

One row per (policy, preset, scenario, settings) episode. The store is append-only and
crash-tolerant:

* the header is written once, when the file is created;
* each row is written with a single ``write`` of one complete line, then fsynced, so an
  interrupted run loses at most the episode in flight; a failed write (disk full) is undone
  (the file is cut back to its previous length) and raised as :class:`StorageError`;
* on opening, a last line without its newline (a run killed mid-write) is cut off, and the keys
  of the complete rows are read so that a resumed run repeats nothing.

Every line is validated on reading against :data:`SCHEMA` (type, range, allowed values, the
scenario id agreeing with the scenario columns, ``collided`` agreeing with ``collision_time``);
a bad line raises :class:`CorruptResultsError` naming the file, the line and the column, and
leaves the file untouched. :func:`drop_bad_lines` (``ttd-gym repair DIR``) moves bad lines to
``episodes.rejected.csv``.

Columns added after a file was written: a :class:`Column` with a ``default`` may be missing from
a file's header; its rows read with the default, and :meth:`ResultStore.open` rewrites such a
file (atomically, values unchanged) with the current header before appending. ``settings`` is one
(default ``""``: *not recorded*, files written before settings were recorded).

Floats are written with Python's ``repr`` (shortest round-tripping form), ``nan`` for missing
values and ``inf`` for infinite ones, so a table read back is bit-identical to the one written.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from evaluation.errors import CorruptResultsError, StorageError
from ttd_gym.errors import ConfigError

__all__ = [
    "COLUMNS",
    "Column",
    "KEY_COLUMNS",
    "SCHEMA",
    "SORT_COLUMNS",
    "ResultStore",
    "drop_bad_lines",
    "format_row",
    "key_of",
    "load_results",
    "rows_to_frame",
    "sort_results",
]

_REQUIRED = object()


@dataclass(frozen=True)
class Column:
    """One column of ``episodes.csv``: its type, the values allowed, and a default for old files.

    Attributes
    ----------
    name : str
        The header name.
    kind : str
        ``"str"``, ``"int"``, ``"float"`` or ``"bool"`` (written ``True``/``False``).
    meaning : str
        Meaning and unit (documentation).
    minimum, maximum : float or None
        Inclusive bounds of numeric values (``nan`` and ``inf`` are governed by ``nan``/``inf``).
    nan : bool
        ``nan`` is allowed (float columns).
    inf : bool
        ``+inf`` is allowed (float columns; ``-inf`` never is).
    pattern : str or None
        A regular expression a ``str`` value must match in full.
    default : Any
        The value of rows of files written before this column existed; without one the column is
        required in every file.
    """

    name: str
    kind: str
    meaning: str
    minimum: float | None = None
    maximum: float | None = None
    nan: bool = False
    inf: bool = False
    pattern: str | None = None
    default: Any = _REQUIRED

    @property
    def required(self) -> bool:
        """Whether every file must have this column."""
        return self.default is _REQUIRED


_NAME = r"[^\s,\"][^,\"\r\n]*"
_SCENARIO = r"z(\d+)-p(\d+\.\d{3})-v(\d+\.\d{3})-k(\d{4,})-s([0-9a-f]{16})"
_NONNEG = {"minimum": 0.0}

#: The columns of ``episodes.csv``, in order. Adding a column is one entry (with a ``default``,
#: so that files written before it still load).
SCHEMA: tuple[Column, ...] = (
    Column("policy", "str", "policy name (str)", pattern=_NAME),
    Column("preset", "str", "discretisation preset, 'fine' or 'paper' (str)", pattern=_NAME),
    Column("scenario", "str", "scenario id, see evaluation.scenarios.Scenario.id (str)", pattern=_SCENARIO),
    Column(
        "settings", "str",
        "digest of the settings that determine the episode besides the scenario (policy identity "
        "incl. a model's hash, controller, env arguments, base seed); '' = not recorded (str)",
        pattern=r"([0-9a-f]{16})?", default="",
    ),
    Column("crowd_size", "int", "number of people Z [-]", **_NONNEG),
    Column("position_error", "float", "perception position error |z~| [m]", **_NONNEG),
    Column("velocity_error", "float", "perception velocity error |z~dot| [m/s]", **_NONNEG),
    Column("crowd_index", "int", "index of the crowd in its condition [-]", **_NONNEG),
    Column("seed", "int", "seed given to env.reset [-]", minimum=0, maximum=2**63 - 1),
    Column("collided", "bool", "a collision ended the episode (bool)"),
    Column("collision_time", "float", "time of first contact [s]; nan without collision", nan=True, **_NONNEG),
    Column("relative_velocity", "float", "|c_dot - z_dot| at first contact [m/s]; nan without collision", nan=True, **_NONNEG),
    Column("robot_speed", "float", "|c_dot| at first contact [m/s]; nan without collision", nan=True, **_NONNEG),
    Column("normal_speed", "float", "closing speed along the contact normal [m/s]; nan without collision", nan=True, **_NONNEG),
    Column("min_distance", "float", "minimum clearance (surface distance) to the true people [m]; inf if none met", inf=True),
    Column("distance_walked", "float", "length of the CoM path [m]", **_NONNEG),
    Column("mean_speed", "float", "distance_walked / duration [m/s]", nan=True, **_NONNEG),
    Column("mean_ttd", "float", "mean over steps of the TTD, each capped at the MPC horizon N T [s]", nan=True, **_NONNEG),
    Column("min_ttd", "float", "minimum over steps of the TTD, each capped at the MPC horizon N T [s]", nan=True, inf=True, **_NONNEG),
    Column("fallbacks", "int", "steps on which the controller kept its previous plan [-]", **_NONNEG),
    Column("solver_failures", "int", "steps whose solver failed (status neither 'optimal' nor 'stopped') [-]", **_NONNEG),
    Column("solver_retries", "float", "steps on which the MPC's first solver failed and its retry backend "
           "(the safety net) ran [-]; nan: not recorded (files written before the column existed)",
           nan=True, default=float("nan"), **_NONNEG),
    Column("episode_length", "int", "number of env steps [-]", **_NONNEG),
    Column("duration", "float", "simulated time at the end of the episode [s]", **_NONNEG),
    Column("wall_time", "float", "wall-clock time of the episode [s] (not deterministic)", **_NONNEG),
    Column("crowd_model", "str", "how the true people moved: 'blind' (the paper), 'orca', 'social_force' (str)",
           pattern=_NAME, default="blind"),
    Column("people_mean_deviation", "float",
           "mean over people of each one's largest distance from their free (blind) motion [m]; 0 for blind",
           default=0.0, **_NONNEG),
    Column("people_max_deviation", "float", "largest distance of anyone from their free motion [m]; 0 for blind",
           default=0.0, **_NONNEG),
    Column("people_mean_delay", "float",
           "mean over people of their delay at the end, lost progress along the preferred direction / "
           "preferred speed [s] (negative: ahead); 0 for blind", default=0.0),
    Column("people_affected", "int", "people who deviated more than 1e-9 m from their free motion [-]; 0 for blind",
           default=0, **_NONNEG),
    Column("progress_speed", "float", "progress along +x (the reference direction) / duration [m/s]; nan: not "
           "recorded (files written before the column existed)", nan=True, default=float("nan")),
    Column("after_contact", "str", "'stop': the episode ended at the first contact (the paper's protocol); "
           "'continue': it ran to the time limit through every contact (str)",
           pattern=r"stop|continue", default="stop"),
    Column("contact_count", "float", "contacts that began in the episode [-] (stop mode: 0 or 1); nan: not "
           "recorded (files written before the column existed)", nan=True, default=float("nan"), **_NONNEG),
    Column("contact_time", "float", "total time in contact with anyone [s] (continue mode, 10 ms grid); nan in "
           "stop mode and in files written before the column existed", nan=True, default=float("nan"), **_NONNEG),
    Column("worst_closing_speed", "float", "largest closing speed along the line of centres over the episode's "
           "contacts [m/s] (stop mode: the first contact's normal_speed); nan without contact or not recorded",
           nan=True, default=float("nan"), **_NONNEG),
)

_BY_NAME: dict[str, Column] = {c.name: c for c in SCHEMA}

#: Columns of ``episodes.csv``, in order, with their meaning and unit.
COLUMNS: dict[str, str] = {c.name: c.meaning for c in SCHEMA}

#: A row is identified by these columns.
KEY_COLUMNS: tuple[str, ...] = ("policy", "preset", "scenario", "settings")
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

_HEADER = ",".join(COLUMNS) + "\n"
_REJECTED = "episodes.rejected.csv"


# --- writing -----------------------------------------------------------------------------------


def _format_value(column: Column, value: Any) -> str:
    kind = column.kind
    if kind == "str":
        text = str(value)
        if any(c in text for c in ",\n\r\""):
            raise ConfigError(f"results column {column.name!r} must not contain commas, quotes or newlines, got {value!r}")
        return text
    if kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ConfigError(f"results column {column.name!r} must be True or False, got {value!r}")
        return "True" if bool(value) else "False"
    if kind == "int":
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            if not (isinstance(value, (float, np.floating)) and float(value).is_integer()):
                raise ConfigError(f"results column {column.name!r} must be an integer, got {value!r}")
        return str(int(value))
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"results column {column.name!r} must be a number, got {value!r}") from None
    if math.isnan(number):
        return "nan"
    if math.isinf(number):
        return "inf" if number > 0 else "-inf"
    return repr(number)


def format_row(row: Mapping[str, Any]) -> str:
    """One CSV line (with its newline) for ``row``.

    ``row`` must hold every column of :data:`SCHEMA` except those with a default (filled in).
    The line is validated as it will be read back, so the store never writes a row that
    :func:`load_results` would refuse.
    """
    missing = [c.name for c in SCHEMA if c.required and c.name not in row]
    if missing:
        raise ConfigError(f"result row lacks columns {missing}; it has {sorted(row)}")
    fields = [_format_value(c, row.get(c.name, c.default)) for c in SCHEMA]
    problem = _check_fields(SCHEMA, fields)
    if problem is not None:
        raise ConfigError(f"refusing to write an invalid result row: {problem[1]} (row {dict(row)!r})")
    return ",".join(fields) + "\n"


# --- reading and validation ------------------------------------------------------------------------


class _Bad(Exception):
    """A field or row that breaks the schema (internal: turned into CorruptResultsError)."""


_INT = re.compile(r"[+-]?\d+")
_FLOAT = re.compile(r"[+-]?(\d+\.?\d*([eE][+-]?\d+)?|\.\d+([eE][+-]?\d+)?|nan|inf)")
_PATTERNS: dict[str, re.Pattern[str]] = {c.name: re.compile(c.pattern) for c in SCHEMA if c.pattern}
_SCENARIO_RE = re.compile(_SCENARIO)


def _parse_value(column: Column, text: str) -> Any:
    kind = column.kind
    if kind == "str":
        if not text:
            if column.default == "":
                return text
            raise _Bad("is empty")
        pattern = _PATTERNS.get(column.name)
        if pattern is not None and not pattern.fullmatch(text):
            raise _Bad(f"{text!r} is not a valid {column.name}")
        return text
    if kind == "bool":
        if text == "True":
            return True
        if text == "False":
            return False
        raise _Bad(f"{text!r} is not True or False")
    if kind == "int":
        if not _INT.fullmatch(text):
            raise _Bad(f"{text!r} is not an integer")
        value: Any = int(text)
    else:
        if not _FLOAT.fullmatch(text):
            raise _Bad(f"{text!r} is not a number")
        value = float(text)
        if math.isnan(value):
            if not column.nan:
                raise _Bad("is nan, which this column does not allow")
            return value
        if math.isinf(value):
            if value < 0 or not column.inf:
                raise _Bad(f"is {text}, which this column does not allow")
            return value
    if column.minimum is not None and value < column.minimum:
        raise _Bad(f"{text} is below the minimum {column.minimum:g}")
    if column.maximum is not None and value > column.maximum:
        raise _Bad(f"{text} is above the maximum {column.maximum:g}")
    return value


def _preset_names() -> tuple[str, ...]:
    import ttd_gym

    return tuple(ttd_gym.preset_names())


def _check_row(values: Mapping[str, Any], presets: Sequence[str]) -> tuple[str, str] | None:
    """Cross-column checks of one parsed row: ``(column, problem)`` or None."""
    if values["preset"] not in presets:
        return "preset", f"{values['preset']!r} is not a preset (known: {list(presets)})"
    expected = (
        f"z{values['crowd_size']:02d}-p{values['position_error']:.3f}-v{values['velocity_error']:.3f}"
        f"-k{values['crowd_index']:04d}-s{values['seed']:016x}"
    )
    if values["scenario"] != expected:
        return "scenario", f"{values['scenario']!r} disagrees with the scenario columns (expected {expected!r})"
    if values["collided"] == math.isnan(values["collision_time"]):
        state = "True" if values["collided"] else "False"
        return "collision_time", f"collided is {state} but collision_time is {values['collision_time']!r}"
    return None


def _check_fields(
    columns: Sequence[Column], fields: Sequence[str], presets: Sequence[str] | None = None
) -> tuple[str, str] | tuple[str, str, dict[str, Any]] | None:
    """Validate one line's fields; ``(column, problem)`` if bad, else ``("", "", values)``."""
    if len(fields) != len(columns):
        return "", f"has {len(fields)} fields, expected {len(columns)}"
    values: dict[str, Any] = {}
    for column, text in zip(columns, fields, strict=True):
        try:
            values[column.name] = _parse_value(column, text)
        except _Bad as bad:
            return column.name, f"column {column.name!r}: {bad}"
    for column in SCHEMA:
        if column.name not in values:
            values[column.name] = column.default
    problem = _check_row(values, presets if presets is not None else _preset_names())
    if problem is not None:
        return problem[0], f"column {problem[0]!r}: {problem[1]}"
    return None if presets is None else ("", "", values)


@dataclass(frozen=True)
class _Parsed:
    columns: tuple[Column, ...]  # the file's header
    rows: list[dict[str, Any]]  # the valid complete rows
    good: list[bytes]  # their raw lines (without newline)
    bad: list[tuple[int, bytes, str]]  # (line number, raw line, problem)
    partial: bytes  # a last line without its newline (a killed writer), cut off


def _header_columns(path: Path, line: bytes) -> tuple[Column, ...]:
    try:
        names = line.decode("utf-8").rstrip("\r").split(",")
    except UnicodeDecodeError:
        names = [repr(line[:40])]
    unknown = [n for n in names if n not in _BY_NAME]
    missing = [c.name for c in SCHEMA if c.required and c.name not in names]
    if unknown or missing or len(set(names)) != len(names):
        raise ConfigError(
            f"{path} has columns {names}, expected {list(COLUMNS)}: it is not an episodes.csv of "
            "this version (unknown columns: "
            f"{unknown}, missing: {missing}); use another output directory"
        )
    return tuple(_BY_NAME[n] for n in names)


def _read_bytes(path: Path) -> bytes:
    try:
        return path.read_bytes()
    except OSError as error:
        raise StorageError(f"cannot read {path}: {error.strerror or error}") from error


def _parse(path: Path, data: bytes) -> _Parsed:
    cut = data.rfind(b"\n") + 1
    partial = data[cut:]
    lines = data[:cut].split(b"\n")[:-1]
    if not lines:
        return _Parsed(SCHEMA, [], [], [], partial)
    columns = _header_columns(path, lines[0])
    presets = _preset_names()
    rows: list[dict[str, Any]] = []
    good: list[bytes] = []
    bad: list[tuple[int, bytes, str]] = []
    for number, raw in enumerate(lines[1:], start=2):
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as error:
            bad.append((number, raw, f"is not UTF-8 text (byte {error.start})"))
            continue
        result = _check_fields(columns, text.split(","), presets)
        if result is None or result[0] or len(result) == 2:
            bad.append((number, raw, result[1] if result else "is invalid"))
            continue
        rows.append(result[2])  # type: ignore[misc]
        good.append(raw)
    return _Parsed(columns, rows, good, bad, partial)


def _dtype(column: Column) -> Any:
    return {"str": str, "int": np.int64, "float": np.float64, "bool": bool}[column.kind]


def _frame(rows: Sequence[Mapping[str, Any]]) -> pd.DataFrame:
    return pd.DataFrame(
        {c.name: pd.Series([r[c.name] for r in rows], dtype=_dtype(c)) for c in SCHEMA}
    )


def _results_path(path: str | os.PathLike) -> Path:
    path = Path(path)
    if path.is_dir() or path.suffix != ".csv":
        path = path / "episodes.csv"
    return path


def _bad_lines_error(path: Path, bad: Sequence[tuple[int, bytes, str]]) -> CorruptResultsError:
    number, _, problem = bad[0]
    more = f" ({len(bad) - 1} more bad line(s) after it)" if len(bad) > 1 else ""
    return CorruptResultsError(
        f"{path}, line {number}: {problem}{more}. The file was not changed; to move the bad lines "
        f"to {_REJECTED} and keep the rest, run `ttd-gym repair {path.parent}`"
    )


def load_results(path: str | os.PathLike) -> pd.DataFrame:
    """Read an ``episodes.csv`` (or the one inside a directory) into a typed, validated DataFrame.

    A last line without its newline (an interrupted write) is ignored. Duplicate keys keep the
    first row. Columns missing from an older file get their schema default.

    Raises
    ------
    ConfigError
        No file there, or a header that is not an ``episodes.csv`` one.
    CorruptResultsError
        A line breaks :data:`SCHEMA`; the message names the file, line and column.
    StorageError
        The file cannot be read.
    """
    path = _results_path(path)
    if not path.is_file():
        raise ConfigError(f"no results at {path}: run `ttd-gym evaluate --out {path.parent}` first")
    parsed = _parse(path, _read_bytes(path))
    if parsed.bad:
        raise _bad_lines_error(path, parsed.bad)
    frame = _frame(parsed.rows)
    return frame.drop_duplicates(subset=list(KEY_COLUMNS), keep="first").reset_index(drop=True)


def drop_bad_lines(path: str | os.PathLike) -> list[tuple[int, str]]:
    """Move the lines of ``episodes.csv`` that break the schema to ``episodes.rejected.csv``.

    The rejected lines are appended, byte for byte, to ``episodes.rejected.csv`` next to it (so
    nothing is destroyed); the file is then replaced atomically by its header and valid lines.
    A last line without its newline is moved as well. Returns ``[(line number, problem), ...]``.
    """
    path = _results_path(path)
    if not path.is_file():
        raise ConfigError(f"no results at {path}")
    parsed = _parse(path, _read_bytes(path))
    moved = [(n, raw) for n, raw, _ in parsed.bad] + ([(0, parsed.partial)] if parsed.partial else [])
    if not moved:
        return []
    header = ",".join(c.name for c in parsed.columns).encode() + b"\n"
    try:
        with open(path.parent / _REJECTED, "ab") as rejected:
            rejected.write(b"".join(raw + b"\n" for _, raw in moved))
            rejected.flush()
            os.fsync(rejected.fileno())
        _atomic_write(path, header + b"".join(raw + b"\n" for raw in parsed.good))
    except OSError as error:
        raise StorageError(f"cannot repair {path}: {error.strerror or error}") from error
    return [(n, problem) for n, _, problem in parsed.bad] + (
        [(0, "a last line without its newline")] if parsed.partial else []
    )


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# --- the store -----------------------------------------------------------------------------------


class ResultStore:
    """The append-only ``episodes.csv`` of one evaluation directory."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._fd: int | None = None

    def open(self) -> pd.DataFrame:
        """Create, repair or upgrade the file, open it for appending; return the rows there.

        Raises :class:`CorruptResultsError` (file untouched) if a line is invalid and
        :class:`StorageError` if the directory or file cannot be written.
        """
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if not self.path.exists() or self.path.stat().st_size == 0:
                _atomic_write(self.path, _HEADER.encode())
            else:
                self._repair()
            existing = self.read()
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
        except OSError as error:
            if isinstance(error, StorageError):
                raise
            raise StorageError(
                f"cannot write the results file {self.path}: {error.strerror or error}; choose a "
                "writable output directory"
            ) from error
        return existing

    def _repair(self) -> None:
        """Cut a last line left without its newline; rewrite an older header with defaults."""
        data = _read_bytes(self.path)
        parsed = _parse(self.path, data)
        if parsed.bad:
            raise _bad_lines_error(self.path, parsed.bad)
        if parsed.partial:
            with open(self.path, "rb+") as f:
                f.truncate(len(data) - len(parsed.partial))
                f.flush()
                os.fsync(f.fileno())
        if data.split(b"\n", 1)[0] + b"\n" != _HEADER.encode():
            # an older file: the missing columns get their defaults, the values are unchanged
            _atomic_write(self.path, (_HEADER + "".join(format_row(r) for r in parsed.rows)).encode())

    def read(self) -> pd.DataFrame:
        """Every complete row of the file (an empty table with the columns if none)."""
        return load_results(self.path)

    def append(self, row: Mapping[str, Any]) -> None:
        """Write one row durably (one ``write`` of a complete line, then fsync).

        A failed write is undone (the file is cut back to its previous length) and raised as
        :class:`StorageError`; the rows written before stay.
        """
        if self._fd is None:
            raise ConfigError("ResultStore.append called before open()")
        line = format_row(row).encode("utf-8")
        size = os.fstat(self._fd).st_size
        try:
            view = memoryview(line)
            while view:
                view = view[os.write(self._fd, view):]
            os.fsync(self._fd)
        except OSError as error:
            with _suppress_os_error():
                os.ftruncate(self._fd, size)
            raise StorageError(
                f"cannot write a row to {self.path}: {error.strerror or error}; the rows written "
                "before are kept, rerun the same command to resume once this is fixed"
            ) from error

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._fd is not None:
            fd, self._fd = self._fd, None
            with _suppress_os_error():
                os.close(fd)

    def __enter__(self) -> ResultStore:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _suppress_os_error:
    def __enter__(self) -> None:
        return None

    def __exit__(self, kind: Any, value: Any, traceback: Any) -> bool:
        return kind is not None and issubclass(kind, OSError)


def sort_results(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` in the canonical order (policy, preset, condition, crowd index), fresh index."""
    return frame.sort_values(list(SORT_COLUMNS), kind="mergesort").reset_index(drop=True)


def rows_to_frame(rows: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """A typed DataFrame of in-memory rows, exactly as if written to and read from a CSV."""
    text = "".join(format_row(r) for r in rows)
    parsed = _parse(Path("<memory>"), (_HEADER + text).encode("utf-8"))
    if parsed.bad:
        raise _bad_lines_error(Path("<memory>"), parsed.bad)
    return _frame(parsed.rows)


def key_of(row: Mapping[str, Any]) -> tuple[str, str, str, str]:
    """The (policy, preset, scenario, settings) key of a row."""
    return (str(row["policy"]), str(row["preset"]), str(row["scenario"]), str(row.get("settings", "")))
