"""WitMotion text exports: the vendor's PC software and SDK recorder (``imu.txt``, ``imu.csv``).

:func:`parse_imu_text` maps the header's columns (many spellings and units), merges the rows that
the SDK writes per reading, and times the readings.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_data.converters.witmotion_packets import (
    ANGLES,
    ANGULAR_VELOCITY,
    LINEAR_ACCELERATION,
    MAGNETIC,
    ORIENTATION,
    TEMPERATURE,
    G,
)
from tactile_data.converters.witmotion_samples import INT64_MAX, ImuError, ImuReport, clipped, rate_times, sample_table
from tactile_data.stamps import jump_outliers

__all__ = ["parse_imu_text"]

MISSING = ("", "None", "none", "NONE", "nan", "NaN", "NAN", "null", "NULL", "Null")
HEADER_SEARCH_LINES = 50  # preamble lines tolerated before the header
NS_PER_DAY = 86_400 * 1_000_000_000
# Normalised header name (lowercase, units in parentheses, spaces and underscores removed) ->
# column. Quaternion columns are resolved separately (Q0..Q3 or q1..q4, w first).
ALIASES: dict[str, str] = {
    **{f"{prefix}{axis}": column
       for axis, accel, gyro, angle, mag in zip("xyz", LINEAR_ACCELERATION, ANGULAR_VELOCITY,
                                                ANGLES, MAGNETIC)
       for prefixes, column in ((("a", "acc", "accel", "acceleration"), accel),
                                (("w", "g", "as", "gyro", "gyroscope", "angularvelocity"), gyro),
                                (("angle",), angle),
                                (("h", "m", "mag", "magneticfield"), mag))
       for prefix in prefixes},
    "t": TEMPERATURE, "temp": TEMPERATURE, "temperature": TEMPERATURE,
}
QUATERNION = re.compile(r"(?:q|quaternions?)([0-4])")  # Q0..Q3 or q1..q4, w first
# preferred first; t_ns / t_s are host-clock times as our recorders write them (never shifted)
TIME_COLUMNS = {"tns": "t_ns", "ts": "t_s", "chiptime": "chip time", "time": "host time"}
HOST_CLOCK = ("t_ns", "t_s")
SI_UNITS = {"m/s2", "m/s^2", "m/s²", "rad/s"}
STAMP = (r"^(?:(?P<year>\d{4})[-/.](?P<month>\d{1,2})[-/.](?P<day>\d{1,2})[ T]+)?"
         r"(?P<hour>\d{1,2}):(?P<minute>\d{1,2}):(?P<second>\d{1,2})(?:[.:,](?P<frac>\d{1,9}))?$")
CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f]+")  # never in a text export (tabs and line ends aside)
MAX_SHOWN_FIELDS = 8  # header fields an error names
CORE_COLUMNS = (*LINEAR_ACCELERATION, *ANGULAR_VELOCITY, *ANGLES, *MAGNETIC, TEMPERATURE)


@dataclass(frozen=True)
class _Header:
    """Where the mapped columns are in a text export."""

    line: int  # index of the header among the non-blank lines
    sep: str
    width: int  # number of fields
    columns: dict[str, tuple[int, float]]  # output column -> (field index, factor to SI)
    times: list[tuple[int, str]]  # time columns, preferred first: (field index, timing label)


def _decode(raw: bytes) -> str:
    """Text from bytes: UTF-8 (BOM allowed), else GBK (the vendor's degree sign), else latin-1."""
    for encoding in ("utf-8-sig", "gbk"):
        try:
            return raw.decode(encoding)
        except UnicodeDecodeError:
            pass
    return raw.decode("latin-1")


def _split_name(name: str) -> tuple[str, str]:
    """(normalised name, unit) of a header field such as ``Acceleration X(g)``."""
    unit = "".join(re.findall(r"[(（]([^)）]*)[)）]", name)).replace(" ", "").lower()
    return re.sub(r"[\s_]+", "", re.sub(r"[(（][^)）]*[)）]?", "", name).lower()), unit


def _factor(column: str, unit: str) -> float:
    """Factor from the file's unit to ours (acceleration in g, gyro in °/s unless stated SI)."""
    if unit in SI_UNITS:
        return 1.0
    if column in LINEAR_ACCELERATION:
        return G
    return float(np.deg2rad(1.0)) if column in ANGULAR_VELOCITY else 1.0


def _separator(line: str) -> str:
    """Tab, else semicolon, else comma."""
    return next((s for s in "\t;" if s in line), ",")


def _map_header(fields: list[str]) -> tuple[dict[str, tuple[int, float]], list[tuple[int, str]]]:
    """Output columns -> (field index, factor to SI), and the time columns, preferred first."""
    columns: dict[str, tuple[int, float]] = {}
    times: dict[str, int] = {}
    quaternion: dict[int, int] = {}
    for i, (name, unit) in enumerate(_split_name(f) for f in fields):
        if name in ALIASES:
            columns.setdefault(ALIASES[name], (i, _factor(ALIASES[name], unit)))
        elif match := QUATERNION.fullmatch(name):
            quaternion.setdefault(int(match[1]), i)
        elif name in TIME_COLUMNS:
            times.setdefault(name, i)
    base = 0 if 0 in quaternion else 1
    if all(base + k in quaternion for k in range(4)):
        for k, column in enumerate((ORIENTATION[3], *ORIENTATION[:3])):
            columns[column] = (quaternion[base + k], 1.0)
    return columns, [(times[n], label) for n, label in TIME_COLUMNS.items() if n in times]


def _find_header(lines: list[str]) -> _Header:
    """The first line that names an acceleration, gyro or angle column (a preamble before it is
    skipped).

    Raises:
        ImuError: none of the first lines does (the message names the first line's fields).
    """
    for number, line in enumerate(lines[:HEADER_SEARCH_LINES]):
        sep = _separator(line)
        fields = line.split(sep)
        while len(fields) > 1 and not fields[-1].strip():  # a trailing separator
            fields.pop()
        columns, times = _map_header(fields)
        if set(columns) & {*LINEAR_ACCELERATION, *ANGULAR_VELOCITY, *ANGLES}:
            return _Header(number, sep, len(fields), columns, times)
    first = lines[0] if lines else ""
    control = sum(map(len, CONTROL.findall(first)))
    if control:
        raise ImuError(f"not a text export (binary data: {control} control characters in the first line of "
                       f"{len(first)} characters)")
    fields = first.split(_separator(first))
    names = ", ".join(clipped(f.strip(), 24) for f in fields[:MAX_SHOWN_FIELDS])
    more = f" and {len(fields) - MAX_SHOWN_FIELDS} more" if len(fields) > MAX_SHOWN_FIELDS else ""
    raise ImuError(f"unknown IMU text header: no acceleration, gyro or angle column in {names}{more}")


def _table(lines: list[str], header: _Header) -> tuple[pd.DataFrame, int]:
    """The data rows that have the header's number of fields, as strings (leading spaces
    removed), and how many rows do not. Empty fields after the header's last one are a trailing
    separator, not extra fields."""
    width, sep = header.width, header.sep
    lines = list(lines)
    ok = np.array([line.count(sep) + 1 == width for line in lines], dtype=bool)
    for i in np.flatnonzero([line.count(sep) + 1 > width for line in lines]):
        fields = lines[i].split(sep, width)
        if not fields[width].replace(sep, "").strip():
            lines[i], ok[i] = sep.join(fields[:width]), True
    good = [line for line, keep in zip(lines, ok) if keep]
    if not good:
        return pd.DataFrame(columns=range(width), dtype=object), len(lines)
    table = pd.read_csv(io.StringIO("\n".join(good)), sep=sep, header=None, names=range(width),
                        dtype=object, na_filter=False, quoting=csv.QUOTE_NONE,
                        skipinitialspace=True, engine="c")
    return table, int((~ok).sum())


def _numbers(text: pd.Series) -> tuple[np.ndarray, np.ndarray]:
    """(values, bad): floats with NaN for missing tokens; bad where a token is not a number."""
    missing = text.isin(MISSING).to_numpy(copy=True)
    values = pd.to_numeric(text.where(~missing), errors="coerce").to_numpy(dtype=np.float64)
    failed = np.flatnonzero(np.isnan(values) & ~missing)
    missing[failed] = text.iloc[failed].str.strip().isin(MISSING).to_numpy()
    return values, np.isnan(values) & ~missing


def _seconds_ns(seconds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ns, valid) from float seconds: NaN, infinite and beyond-int64 values are not valid."""
    valid = np.abs(seconds) < 2.0**63 / 1e9  # False for NaN and inf
    ns = np.rint(np.where(valid, seconds, 0) * 1e9)
    valid &= np.abs(ns) < 2.0**63  # rounding at the limit
    return np.where(valid, ns, 0).astype(np.int64), valid


def _stamps_ns(text: pd.Series, start_time_ns: int | None) -> tuple[np.ndarray, np.ndarray]:
    """ns since the epoch (naive stamps are UTC) from time stamps, and where they parsed.

    Dates may be unpadded (``2022-7-5 11:58:22.115``), and the milliseconds may follow a colon
    (``11:58:22:115``). The vendor's SDK writes the milliseconds unpadded too (``23.30`` for
    23.030 s): when reading the fraction as a decimal makes the stamps go backwards and reading it
    as milliseconds does not, it is milliseconds. Time-only stamps take the date of
    ``start_time_ns`` (1970-01-01 without one) and roll over at midnight. When no row is a clock
    time, plain numbers are seconds.
    """
    codes, uniques = pd.factorize(text)  # readings repeat their stamp: parse each once
    parts = pd.Series(uniques, dtype=object).str.extract(STAMP).iloc[codes]
    valid = parts["hour"].notna().to_numpy(copy=True)
    if not valid.any():
        seconds, _ = _numbers(text.str.replace(",", ".", regex=False))
        return _seconds_ns(seconds)
    p = parts[valid]
    dated = p["year"].notna().to_numpy()
    day = pd.to_datetime(p[["year", "month", "day"]].astype(float), errors="coerce")
    day_ns = day.to_numpy(dtype="datetime64[ns]").astype(np.int64)
    default_day = 0 if start_time_ns is None else int(start_time_ns) // NS_PER_DAY * NS_PER_DAY
    hms = p[["hour", "minute", "second"]].astype(np.int64).to_numpy()
    ok = (hms < [24, 60, 60]).all(axis=1) & (~dated | day.notna().to_numpy())
    base = np.where(dated, day_ns, default_day) + (hms @ [3600, 60, 1]) * 1_000_000_000
    frac = p["frac"].fillna("")
    candidates = [base + frac.str.ljust(9, "0").astype(np.int64).to_numpy()]
    if (frac.str.len() <= 3).all():
        ms = pd.to_numeric(frac.replace("", "0")).to_numpy(np.int64)
        candidates.append(base + ms * 1_000_000)
    if not dated.any():  # time of day only: roll over at midnight
        candidates = [t + NS_PER_DAY * np.cumsum(np.diff(t, prepend=t[:1]) < -NS_PER_DAY // 2)
                      for t in candidates]
    chosen = next((t for t in candidates if np.all(np.diff(t[ok]) >= 0)), candidates[0])
    t_ns = np.zeros(len(text), dtype=np.int64)
    t_ns[valid] = chosen
    valid[valid] = ok
    return t_ns, valid


def _last_of_runs(key: pd.DataFrame) -> np.ndarray:
    """Indices of the last row of each run of consecutive rows with equal keys (NaN == NaN)."""
    previous = key.shift()
    same = (key.eq(previous) | (key.isna() & previous.isna())).all(axis=1).to_numpy(copy=True)
    same[:1] = False
    return np.append(np.flatnonzero(~same)[1:] - 1, len(key) - 1)


def _time_column(table: pd.DataFrame, header: _Header, start_time_ns: int | None
                 ) -> tuple[str, np.ndarray | None, np.ndarray]:
    """The first time column (chip time preferred) that holds stamps.

    Returns:
        The timing label (``"rate"`` without stamps), the stamps in ns (None without), and the
        rows that cannot be timed: without a stamp in a stamped file, or with a token that is
        not a stamp in the preferred time column of an unstamped one.
    """
    unreadable = np.zeros(len(table), dtype=bool)
    for rank, (index, label) in enumerate(header.times):
        text = table[index].str.strip()
        missing = text.isin(MISSING).to_numpy()
        if label == "t_ns":  # integers: float64 would round ns since the epoch
            digits = text.str.extract(r"^-?0*(\d{1,19})$", expand=False)
            # within int64: fewer than 19 digits, or 19 that compare as text like numbers
            parsed = (digits.notna() & ((digits.str.len() < 19) | (digits <= str(INT64_MAX)))).to_numpy(bool)
            t_ns = text.where(parsed, "0").astype(np.int64).to_numpy()
        elif label == "t_s":
            seconds = pd.to_numeric(text.where(~missing), errors="coerce").to_numpy(float)
            t_ns, parsed = _seconds_ns(seconds)
        else:
            t_ns, parsed = _stamps_ns(text.where(~missing, ""), start_time_ns)
        if parsed.any():
            return label, t_ns, ~parsed
        if rank == 0:
            unreadable = ~missing
    return "rate", None, unreadable


def parse_imu_text(
    path: Path, *, start_time_ns: int | None = None, rate_hz: float | None = None
) -> tuple[pd.DataFrame, ImuReport]:
    """Parses a WitMotion text export (PC software or SDK recorder) into one sample per reading.

    The SDK writes one row per update event (after the 0x54, 0x57, 0x58 and 0x59 packets of a
    cycle), so a reading spans up to four rows that repeat its time stamp and its 0x51-0x54 values
    and differ only in what arrived later (quaternion, lon/lat, GPS). Consecutive rows with the
    same time stamp and the same acceleration, gyro, angle, magnetometer and temperature are
    therefore one reading, which takes its latest row (exact repeats included). Rows with the
    wrong number of fields, or a token that is neither a number nor a missing marker (``None``,
    empty), are bad and skipped whole.

    Timing: the chip time column (else a host time column) where the file has stamps, shifted so
    that the first falls at ``start_time_ns`` when given; else ``start_time_ns + k / rate_hz``
    with k counting readings. A reading whose stamp jumps far from both neighbours is dropped
    (``outlier_stamps``); readings whose stamps go backwards are sorted by time (stable), and
    counted (``backward_stamps``).

    Returns:
        The samples (``COLUMNS``) and the report.

    Raises:
        ImuError: unknown header, no usable row, or no way to time the readings.
    """
    text = _decode(path.read_bytes()).replace("\r", "\n")
    lines = [line for line in text.split("\n") if line.strip()]
    header = _find_header(lines)
    body = lines[header.line + 1:]
    if header.sep != ",":  # decimal commas (stamps take a comma or a point before the fraction)
        body = [line.replace(",", ".") for line in body]
    if not body:
        raise ImuError("no data rows after the header")
    table, wrong_width = _table(body, header)
    bad = np.zeros(len(table), dtype=bool)
    values: dict[str, np.ndarray] = {}
    for column, (index, factor) in header.columns.items():
        numbers, not_number = _numbers(table[index])
        values[column] = numbers * factor
        bad |= not_number
    timing, stamps, unreadable = _time_column(table, header, start_time_ns)
    bad |= unreadable
    bad |= np.isnan(np.column_stack(list(values.values()))).all(axis=1)
    good = np.flatnonzero(~bad)
    bad_rows = wrong_width + int(bad.sum())
    if not len(good):
        raise ImuError(f"no usable IMU row ({len(body)} rows, {bad_rows} bad)")
    key = {c: values[c][good] for c in CORE_COLUMNS if c in values}
    if stamps is not None:
        key["t_ns"] = stamps[good]
    readings = good[_last_of_runs(pd.DataFrame(key))]
    repeats = len(good) - len(readings)
    if stamps is None:
        t_ns = rate_times(len(readings), start_time_ns, rate_hz)
    else:
        readings = readings[~jump_outliers(stamps[readings])]
        t_ns = stamps[readings]
        if start_time_ns is not None and timing not in HOST_CLOCK:
            if float(t_ns.max()) - float(t_ns.min()) + int(start_time_ns) >= INT64_MAX:
                raise ImuError(f"{timing} stamps span {(float(t_ns.max()) - float(t_ns.min())) / 1e9:.3g} s: from "
                               "start_time_ns that ends beyond int64 ns")
            t_ns = t_ns - t_ns.min() + int(start_time_ns)
    backward = np.flatnonzero(np.diff(t_ns) < 0)
    frame = sample_table(t_ns, {c: v[readings] for c, v in values.items()}, len(readings))
    return frame, ImuReport(kind="text", samples=len(frame), timing=timing, rows=len(body), duplicate_rows=repeats,
                            bad_rows=bad_rows, outlier_stamps=len(good) - repeats - len(readings),
                            backward_stamps=len(backward))
