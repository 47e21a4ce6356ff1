"""Trajectories from anywhere — this project's MCAP runs or other rigs' CSV files — in one shape.

  rec = load_recording("runs/sq/run.mcap")                                  # a run of ours
  rec = load_recording("data.csv", "examples/mappings/gkeiel_dc_servo.toml")  # someone else's
  rec = load_recording("run.mat", mapping)            # MATLAB v5/v7: variables by name, same mapping
  rec.time, rec.command, rec.angle, rec.reference     # s, V (after the mapping), rad, rad
  rec.inputs["excitation"]                            # a mapped extra column, for a controller to read

A CSV or .mat needs a `ColumnMapping` (TOML, examples/mappings/, or `mapping_from_args`; its
formulas: docs/ARCHITECTURE.md, "Column mappings")."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import numpy as np

from srarm_twin.core.userinput import close_match, finite_number, load_toml, read_text, refuse_unknown


class RecordingError(ValueError):
    """A recording (or its column mapping) cannot be loaded as asked."""


def _vector(name: str, values: Any, n: int | None) -> np.ndarray:
    arr = np.array(values, dtype=float)
    if arr.ndim != 1:
        raise RecordingError(f"Recording.{name} must be 1-D, got shape {arr.shape}")
    if n is not None and len(arr) != n:
        raise RecordingError(f"Recording.{name} has {len(arr)} samples, time has {n}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if len(bad):
        raise RecordingError(f"Recording.{name} is not finite at sample {bad[0]} ({arr[bad[0]]!r})")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True)
class Recording:
    """A trajectory from any source in the project's units.

    time: (n,) s, strictly increasing (irregular allowed). command: (n,) V at the DAQ seam
    (meta["units"]["command"] otherwise). angle: (n,) rad. reference: (n,) rad or None.
    velocity: (n,) rad/s or None. meta: source, mapping, units, notes (and an MCAP run's "srarm"
    metadata record). inputs: name -> (n,) extra signals a controller may read (`Controller.inputs`),
    in the mapping's unit."""

    name: str
    time: np.ndarray
    command: np.ndarray
    angle: np.ndarray
    reference: np.ndarray | None = None
    velocity: np.ndarray | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)
    inputs: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = _vector("time", self.time, None)
        if len(t) == 0:
            raise RecordingError(f"recording {self.name!r} has no samples")
        bad = np.flatnonzero(np.diff(t) <= 0)
        if len(bad):
            i = int(bad[0]) + 1
            raise RecordingError(f"recording {self.name!r}: time is not strictly increasing at sample {i} "
                                 f"(t = {float(t[i])!r} s after {float(t[i - 1])!r} s)")
        set_ = object.__setattr__
        set_(self, "time", t)
        for name in ("command", "angle", "reference", "velocity"):
            if name in ("command", "angle") or getattr(self, name) is not None:
                set_(self, name, _vector(name, getattr(self, name), len(t)))
        set_(self, "meta", MappingProxyType(dict(self.meta)))
        set_(self, "inputs", MappingProxyType({str(k): _vector(f"inputs[{k!r}]", v, len(t))
                                               for k, v in self.inputs.items()}))

    def __len__(self) -> int:
        return len(self.time)

    @property
    def duration(self) -> float:
        """Last minus first time, s."""
        return float(self.time[-1] - self.time[0])

    @property
    def period(self) -> float:
        """Median sample spacing, s (nan for a single sample)."""
        return float(np.median(np.diff(self.time))) if len(self.time) > 1 else math.nan

    @property
    def rate(self) -> float:
        """Median sample rate, Hz."""
        return 1.0 / self.period

    def window(self, t0: float, t1: float) -> Recording:
        """The samples with t0 <= time <= t1 (s)."""
        if not t1 >= t0:
            raise RecordingError(f"window end ({t1!r} s) must not be before its start ({t0!r} s)")
        keep = (self.time >= t0) & (self.time <= t1)
        if not keep.any():
            raise RecordingError(f"recording {self.name!r} has no samples in [{t0}, {t1}] s "
                                 f"(it spans {self.time[0]:g}–{self.time[-1]:g} s)")
        cut = {k: None if getattr(self, k) is None else getattr(self, k)[keep]
               for k in ("time", "command", "angle", "reference", "velocity")}
        return dataclasses.replace(self, **cut, meta={**self.meta, "window": [float(t0), float(t1)]},
                                   inputs={k: v[keep] for k, v in self.inputs.items()})


AngleUnit = Literal["rad", "deg"]
_TO_RAD = {"rad": 1.0, "deg": math.pi / 180.0}


@dataclass(frozen=True)
class ColumnMapping:
    """How a CSV's columns (or a .mat's variables) become a Recording: each value scale · raw + offset
    (velocity: no offset; reference and velocity default to angle's), then time s, command in
    command_unit ("V" unless e.g. "N*m"), angle and reference rad (angle_unit: the unit after the
    scale), velocity rad/s.

    time: the time column, or None with `period` (s per row, after dropped padding rows). command,
    angle: required. reference, velocity: optional. drop_leading_zero_rows: drop all-zero top rows.
    delimiter: CSV separator. inputs: name -> column; input_scale, input_offset: name -> map
    (default 1, 0). In a .mat a column is a variable, "struct.field" or "matrix[k]" (0-based)."""

    time: str | None
    command: str
    angle: str
    reference: str | None = None
    velocity: str | None = None
    period: float | None = None
    time_scale: float = 1.0
    command_scale: float = 1.0
    command_offset: float = 0.0
    angle_scale: float = 1.0
    angle_offset: float = 0.0
    reference_scale: float | None = None
    reference_offset: float | None = None
    velocity_scale: float | None = None
    angle_unit: AngleUnit = "rad"
    command_unit: str = "V"
    drop_leading_zero_rows: bool = False
    delimiter: str = ","
    inputs: Mapping[str, str] = field(default_factory=dict)
    input_scale: Mapping[str, float] = field(default_factory=dict)
    input_offset: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("command", "angle", "time", "reference", "velocity"):
            value, required = getattr(self, name), name in ("command", "angle")
            if (required or value is not None) and (not isinstance(value, str) or not value):
                also = "" if required else " or be omitted"
                raise RecordingError(f"column mapping: {name} must name a column{also}, got {value!r}")
        if self.time is None and self.period is None:
            raise RecordingError("column mapping: give a time column or a row period (s)")
        if self.time is not None and self.period is not None:
            raise RecordingError(f"column mapping: give a time column ({self.time!r}) or a period "
                                 f"({self.period!r} s), not both")
        if self.period is not None and not (finite_number(self.period) and self.period > 0):
            raise RecordingError(f"column mapping: period must be > 0 s, got {self.period!r}")
        for f in dataclasses.fields(self):
            if f.name.endswith(("_scale", "_offset")) and not f.name.startswith("input_"):
                value = getattr(self, f.name)
                if value is None and f.name.startswith(("reference", "velocity")):
                    continue
                if not finite_number(value) or (f.name.endswith("_scale") and value == 0):
                    raise RecordingError(f"column mapping: {f.name} must be a finite"
                                         f"{' nonzero' if f.name.endswith('_scale') else ''} number, got {value!r}")
        if self.angle_unit not in _TO_RAD:
            raise RecordingError(f"column mapping: angle_unit must be 'rad' or 'deg', got {self.angle_unit!r}")
        if not isinstance(self.drop_leading_zero_rows, bool):
            raise RecordingError(f"column mapping: drop_leading_zero_rows must be true or false, "
                                 f"got {self.drop_leading_zero_rows!r}")
        if not isinstance(self.delimiter, str) or len(self.delimiter) != 1:
            raise RecordingError(f"column mapping: delimiter must be one character, got {self.delimiter!r}")
        self._check_inputs()

    def _check_inputs(self) -> None:
        for name in ("inputs", "input_scale", "input_offset"):
            if not isinstance(getattr(self, name), Mapping):
                raise RecordingError(f"column mapping: {name} must be a table of input name -> "
                                     f"{'column' if name == 'inputs' else 'number'}, got {getattr(self, name)!r}")
            object.__setattr__(self, name, MappingProxyType(dict(getattr(self, name))))
        for name, column in self.inputs.items():
            if not (isinstance(name, str) and name.isidentifier()):
                raise RecordingError(f"column mapping: input name {name!r} must be a Python identifier "
                                     "(the name a controller asks for)")
            if not isinstance(column, str) or not column:
                raise RecordingError(f"column mapping: inputs.{name} must name a column, got {column!r}")
        for table in ("input_scale", "input_offset"):
            for name, value in getattr(self, table).items():
                if name not in self.inputs:
                    raise RecordingError(f"column mapping: {table}.{name} has no input {name!r} "
                                         f"(inputs: {', '.join(self.inputs) or 'none'})")
                if not finite_number(value) or (table == "input_scale" and value == 0):
                    raise RecordingError(f"column mapping: {table}.{name} must be a finite"
                                         f"{' nonzero' if table == 'input_scale' else ''} number, got {value!r}")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], *, origin: str = "column mapping") -> ColumnMapping:
        known = [f.name for f in dataclasses.fields(cls)]
        refuse_unknown(data, known, where=origin, error=RecordingError, label="keys")
        missing = [k for k in ("command", "angle") if k not in data]
        if missing:
            raise RecordingError(f"{origin}: missing {' and '.join(repr(k) for k in missing)} (the column names)")
        try:
            return cls(**{"time": None, **data})
        except RecordingError as exc:
            raise RecordingError(f"{origin}: {str(exc).removeprefix('column mapping: ')}") from None

    @classmethod
    def from_toml(cls, path_or_text: str | Path) -> ColumnMapping:
        """From a TOML file (or TOML text): the fields above as top-level keys."""
        text, origin = str(path_or_text), "column mapping"
        path = Path(text)
        if "\n" not in text and ("=" not in text or path.suffix == ".toml"):
            text, origin = read_text(path, what="column mapping", error=RecordingError), str(path)
        return cls.from_mapping(load_toml(text, origin=origin, error=RecordingError), origin=origin)

    def to_mapping(self) -> dict[str, Any]:
        """The non-default fields (what a TOML file would hold)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, Mapping):
                if v:
                    out[f.name] = dict(v)
            elif v is not None and v != f.default:
                out[f.name] = v
        return out


# --------------------------------------------------------------------------- loading
def load_recording(path: str | Path, mapping: ColumnMapping | str | Path | None = None) -> Recording:
    """A recording from an .mcap run of this project, or a .csv or .mat (v5/v7; v7.3 refused) with a
    column mapping (required: a ColumnMapping or a TOML file).

    .mcap: command = /srarm/command V (the stop's 0 V dropped), angle and reference = V /
    sensor.volts_per_rad (offset kept), velocity = /srarm/twin qdot where logged. Raises
    RecordingError (one line): missing or empty file, a missing column (those present named), a
    cell not a number, time not strictly increasing (the first bad line named)."""
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"recording {str(path)!r} does not exist")
    if path.suffix.lower() == ".mcap":
        if mapping is not None:
            raise RecordingError(f"{path}: a column mapping is for CSV files; an .mcap run maps itself")
        return _from_mcap(path)
    kind = "a .mat file" if path.suffix.lower() == ".mat" else "a CSV"
    if mapping is None:
        raise RecordingError(f"{path}: {kind} needs a column mapping (a TOML file or ColumnMapping)")
    if not isinstance(mapping, ColumnMapping):
        mapping = ColumnMapping.from_toml(mapping)
    if path.suffix.lower() == ".mat":
        return _from_table(path, mapping, *_read_mat(path, mapping), fmt="mat")
    header, rows, lines = _read_csv(path, mapping.delimiter)
    _column_index(path, mapping, header)
    return _from_table(path, mapping, header, _csv_values(path, header, rows, lines), lines, fmt="csv")


def _from_mcap(path: Path) -> Recording:
    from srarm_twin.logs.foxglove import ArmGeometry
    from srarm_twin.logs.reader import LogError, load_run

    try:
        run = load_run(path, topics=("/srarm/measurement", "/srarm/command", "/srarm/reference", "/srarm/twin"),
                       if_present=True)
        y = run["/srarm/measurement"]["volts"]
        t = run.time("/srarm/measurement")
        u = run["/srarm/command"]["volts"][: len(y)]
        r = run["/srarm/reference"]["volts"][: len(y)] if "/srarm/reference" in run else None
    except LogError as exc:
        raise RecordingError(str(exc)) from None
    if y.ndim != 1:
        raise RecordingError(f"{path}: a batch run ({y.shape[1]} variants) is not one recording")
    try:
        geom = ArmGeometry.from_params(run.params())
        scale_note = "the run's sensor parameters"
    except LogError:
        geom, scale_note = ArmGeometry(), "the default potentiometer scale (±10 V = ±π rad): the log has no params"
    velocity, vnote = None, "not recorded"
    if "/srarm/twin" in run and "qdot" in run["/srarm/twin"]:
        velocity, vnote = run["/srarm/twin"]["qdot"][: len(y)], "/srarm/twin qdot (the twin's ground truth)"
    meta = {"source": str(path), "format": "mcap", "srarm": dict(run.metadata.get("srarm", {})),
            "units": {"time": "s", "command": "V", "angle": "rad", "reference": "rad", "velocity": "rad/s"},
            "notes": [f"angle = volts / {geom.volts_per_rad!r} from {scale_note} (the sensor's reading)",
                      f"velocity: {vnote}"]}
    if run.recovery is not None:
        meta["notes"].append(run.recovery.note)
    name = path.parent.name if path.stem == "run" else path.stem
    return Recording(name, t, u, y / geom.volts_per_rad, None if r is None else r / geom.volts_per_rad, velocity, meta)


def _read_csv(path: Path, delimiter: str) -> tuple[list[str], list[list[str]], list[int]]:
    """Header, rows and their line numbers (1-based, as an editor shows them)."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:
            reader = csv.reader(f, delimiter=delimiter)
            header = next(reader, None)
            rows, lines = [], []
            for row in reader:
                if row and any(cell.strip() for cell in row):
                    rows.append(row)
                    lines.append(reader.line_num)
    except UnicodeDecodeError as exc:
        raise RecordingError(f"{path}: not a text CSV file ({exc})") from None
    except csv.Error as exc:
        raise RecordingError(f"{path}: not a readable CSV file ({exc})") from None
    if header is None or not any(h.strip() for h in header):
        raise RecordingError(f"{path}: empty file (no header row)")
    return [h.strip() for h in header], rows, lines


def _wanted(m: ColumnMapping) -> dict[str, str]:
    """Role (time, command, ..., "input NAME") -> the column that holds it."""
    roles = {"time": m.time, "command": m.command, "angle": m.angle, "reference": m.reference,
             "velocity": m.velocity, **{f"input {n}": c for n, c in m.inputs.items()}}
    return {role: column for role, column in roles.items() if column is not None}


def _column_index(path: Path, m: ColumnMapping, header: list[str]) -> dict[str, int]:
    """Role -> its column's position in header; a missing column is named, with the nearest."""
    index = {}
    for role, column in _wanted(m).items():
        if column not in header:
            near = close_match(column, header)
            hint = f" (did you mean {near!r}?)" if near is not None else ""
            raise RecordingError(f"{path}: no {role} column {column!r}{hint}; the columns are: "
                                 f"{', '.join(repr(h) for h in header)}")
        index[role] = header.index(column)
    return index


def _csv_values(path: Path, header: list[str], rows: list[list[str]], lines: list[int]) -> np.ndarray:
    """The (n, columns) numbers of a CSV's data rows; a cell that is not one is named."""
    if not rows:
        raise RecordingError(f"{path}: no data rows after the header")
    values = []
    for row, line in zip(rows, lines):
        if len(row) != len(header):
            raise RecordingError(f"{path}: line {line} has {len(row)} fields, the header has {len(header)}")
        for col, cell in zip(header, row):
            try:
                values.append(float(cell))
            except ValueError:
                raise RecordingError(f"{path}: line {line}, column {col!r}: {cell!r} is not a number") from None
    return np.array(values, dtype=float).reshape(len(rows), len(header))


def _read_mat(path: Path, m: ColumnMapping) -> tuple[list[str], np.ndarray, list[int]]:
    """The mapped variables of a MATLAB v5/v7 file as a table: (names, (n, k) values, sample numbers)."""
    import scipy.io

    try:
        data = scipy.io.loadmat(path, simplify_cells=True)
    except NotImplementedError:
        raise RecordingError(f"{path}: a MATLAB v7.3 file (HDF5) is not supported; save it with "
                             "save(FILE, ..., '-v7') or as CSV") from None
    except (ValueError, TypeError, OSError) as exc:
        raise RecordingError(f"{path}: not a readable MATLAB .mat file ({exc})") from None
    variables = sorted(k for k in data if not k.startswith("__"))
    columns, names = [], []
    for role, column in _wanted(m).items():
        if column in names:
            continue
        vector = _mat_column(path, data, column, role, variables)
        if columns and len(vector) != len(columns[0]):
            raise RecordingError(f"{path}: {role} variable {column!r} has {len(vector)} samples, "
                                 f"{names[0]!r} has {len(columns[0])}")
        columns.append(vector)
        names.append(column)
    if not len(columns[0]):
        raise RecordingError(f"{path}: no samples in {names[0]!r}")
    return names, np.stack(columns, axis=1), list(range(1, len(columns[0]) + 1))


def _mat_column(path: Path, data: Mapping[str, Any], column: str, role: str, variables: list[str]) -> np.ndarray:
    """One variable as a vector: "name", "struct.field" or "matrix[k]" (column k of an (n, m) matrix)."""
    base, _, index = column.partition("[")
    value: Any = data
    for part in base.split("."):
        if not isinstance(value, Mapping) or part not in value:
            where = variables if value is data else sorted(value) if isinstance(value, Mapping) else []
            near = close_match(part, where)
            hint = f" (did you mean {near!r}?)" if near is not None else ""
            raise RecordingError(f"{path}: no {role} variable {column!r}{hint}; the variables are: "
                                 f"{', '.join(repr(v) for v in variables)}")
        value = value[part]
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise RecordingError(f"{path}: {role} variable {column!r} is not numeric ({type(value).__name__})") from None
    if index:
        k = index.rstrip("]")
        if not k.isdigit() or arr.ndim != 2 or int(k) >= arr.shape[1]:
            raise RecordingError(f"{path}: {role} column {column!r} needs a matrix with more than {k} columns "
                                 f"(0-based), {base!r} has shape {arr.shape}")
        return arr[:, int(k)]
    if arr.ndim != 1 and not (arr.ndim == 2 and 1 in arr.shape):
        raise RecordingError(f"{path}: {role} variable {column!r} has shape {arr.shape}; give a vector, "
                             f"or a matrix column as {base}[k]")
    return arr.ravel()


def _from_table(path: Path, m: ColumnMapping, header: list[str], values: np.ndarray, lines: list[int],
                *, fmt: str) -> Recording:
    """A Recording from a table of numbers, (n, len(header)); lines: where each row is in the
    file (CSV line numbers, or 1-based sample numbers of a .mat)."""
    where = "line" if fmt == "csv" else "sample"
    index = _column_index(path, m, header)
    padding = 0
    if m.drop_leading_zero_rows:
        nonzero = np.flatnonzero(np.any(values != 0.0, axis=1))
        padding = int(nonzero[0]) if len(nonzero) else len(values)
        values, lines = values[padding:], lines[padding:]
        if not len(values):
            raise RecordingError(f"{path}: every row is zero padding ({padding} rows)")
    bad = np.flatnonzero(~np.isfinite(values[:, list(index.values())]).all(axis=1))
    if len(bad):
        raise RecordingError(f"{path}: {where} {lines[bad[0]]} holds a value that is not finite")
    if m.time is not None:
        t = m.time_scale * values[:, index["time"]]
        back = np.flatnonzero(np.diff(t) <= 0)
        if len(back):
            i = int(back[0]) + 1
            now, before = float(values[i, index["time"]]), float(values[i - 1, index["time"]])
            raise RecordingError(f"{path}: time is not strictly increasing at {where} {lines[i]} "
                                 f"({m.time!r} = {now!r} after {before!r})")
    else:
        t = np.arange(len(values)) * float(m.period)
    to_rad = _TO_RAD[m.angle_unit]
    ref_scale = m.angle_scale if m.reference_scale is None else m.reference_scale
    ref_offset = m.angle_offset if m.reference_offset is None else m.reference_offset
    vel_scale = m.angle_scale if m.velocity_scale is None else m.velocity_scale
    col = (lambda role: values[:, index[role]])
    command = m.command_scale * col("command") + m.command_offset
    angle = to_rad * (m.angle_scale * col("angle") + m.angle_offset)
    reference = to_rad * (ref_scale * col("reference") + ref_offset) if m.reference else None
    velocity = to_rad * vel_scale * col("velocity") if m.velocity else None
    inputs = {n: m.input_scale.get(n, 1.0) * col(f"input {n}") + m.input_offset.get(n, 0.0) for n in m.inputs}
    meta = {"source": str(path), "format": fmt, "mapping": m.to_mapping(), "rows": len(values),
            "padding_rows": padding, "first_line": lines[0],
            "units": {"time": "s", "command": m.command_unit, "angle": "rad", "reference": "rad", "velocity": "rad/s"},
            "notes": [f"time = row index × {m.period} s" if m.time is None else f"time from column {m.time!r}"]}
    name = f"{path.parent.name}/{path.stem}" if path.stem in ("data", "data_measured", "data_desired") else path.stem
    return Recording(name, t, command, angle, reference, velocity, meta, inputs)


# --------------------------------------------------------------------------- command line
_CLI = (("time-column", "time", str, "CSV column with time (omit and give --period for none)"),
        ("command-column", "command", str, "CSV column with the command"),
        ("angle-column", "angle", str, "CSV column with the link angle"),
        ("reference-column", "reference", str, "CSV column with the reference angle (optional)"),
        ("velocity-column", "velocity", str, "CSV column with the angular velocity (optional)"),
        ("period", "period", float, "row period, s, when there is no time column"),
        ("time-scale", "time_scale", float, "seconds per time unit (e.g. 0.001 for ms)"),
        ("command-scale", "command_scale", float, "command = scale·raw + offset (e.g. 0.1: ±100 %% → ±10 V)"),
        ("command-offset", "command_offset", float, "added to the scaled command"),
        ("angle-scale", "angle_scale", float, "angle = scale·raw + offset, in --angle-unit (negative: flip sign)"),
        ("angle-offset", "angle_offset", float, "added to the scaled angle, in --angle-unit"),
        ("reference-scale", "reference_scale", float, "as --angle-scale for the reference (default: the same)"),
        ("reference-offset", "reference_offset", float, "as --angle-offset for the reference (default: the same)"),
        ("velocity-scale", "velocity_scale", float, "as --angle-scale for the velocity (default: the same)"),
        ("angle-unit", "angle_unit", str, "unit of angle and reference after scaling: rad or deg"),
        ("command-unit", "command_unit", str, "unit of the scaled command (default V)"))


def add_mapping_arguments(parser: argparse.ArgumentParser) -> None:
    """Options that build a ColumnMapping (with --mapping FILE as the base, options override it)."""
    g = parser.add_argument_group("CSV column mapping (see examples/mappings/*.toml)")
    g.add_argument("--mapping", metavar="FILE", help="column mapping TOML file; the options below override it")
    for flag, dest, kind, text in _CLI:
        g.add_argument(f"--{flag}", dest=f"map_{dest}", type=kind, metavar="X", help=text)
    g.add_argument("--input", dest="map_inputs", action="append", metavar="NAME=COLUMN",
                   help="an extra column a controller reads as input NAME (repeatable)")
    g.add_argument("--drop-leading-zero-rows", dest="map_drop_leading_zero_rows", action="store_true",
                   default=None, help="drop the all-zero padding rows at the top of the file")


def mapping_from_args(args: argparse.Namespace) -> ColumnMapping | None:
    """The ColumnMapping the options describe (None when none was given)."""
    base = ColumnMapping.from_toml(args.mapping).to_mapping() if getattr(args, "mapping", None) else {}
    given = {dest: getattr(args, f"map_{dest}") for dest in [*(c[1] for c in _CLI), "drop_leading_zero_rows"]
             if getattr(args, f"map_{dest}", None) is not None}
    for item in getattr(args, "map_inputs", None) or ():
        name, sep, column = item.partition("=")
        if not sep or not name or not column:
            raise RecordingError(f"--input must look like NAME=COLUMN, got {item!r}")
        given.setdefault("inputs", dict(base.get("inputs", {})))[name.strip()] = column.strip()
    if not base and not given:
        return None
    data = {**base, **given}
    if "period" in given:
        data.pop("time", None)
    if "time" in given:
        data.pop("period", None)
    return ColumnMapping.from_mapping(data, origin="column mapping options")


__all__ = ["ColumnMapping", "Recording", "RecordingError", "add_mapping_arguments", "load_recording",
           "mapping_from_args"]
