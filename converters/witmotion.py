"""WitMotion IMUs (BWT901CL / JY901 family): raw serial bytes and the vendor's text exports.

Both parsers return one row per update cycle (sample) with the columns of the Parquet ``imu``
table (``schemas/tables/imu.json``) minus ``episode_id``: SI units, Euler angles and magnetometer
counts as recorded, NaN where the device did not send a value.
"""

from __future__ import annotations

import csv
import io
import re
from bisect import bisect_right
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_data.stamps import jump_outliers
from tactile_data.units import STANDARD_GRAVITY

__all__ = ["COLUMNS", "ImuError", "ImuReport", "encode_imu_bin", "forward_rows", "parse_imu_bin", "parse_imu_text",
           "read_times_csv"]

G = STANDARD_GRAVITY  # m/s² per g
HEADER = 0x55
PACKET_SIZE = 11
KNOWN_TYPES = range(0x50, 0x5B)  # a failed checksum on these counts as a bad packet
TIME, ACCEL, GYRO, ANGLE, MAG, LONLAT, QUAT = 0x50, 0x51, 0x52, 0x53, 0x54, 0x57, 0x59
ACCEL_SCALE = 16 * G / 32768  # m/s² per count
GYRO_SCALE = np.deg2rad(2000) / 32768  # rad/s per count
ANGLE_SCALE = 180 / 32768  # degree per count
QUAT_SCALE = 1 / 32768
TEMP_SCALE = 1 / 100  # °C per count
INT64_MAX = 2**63 - 1

ORIENTATION = ("orientation_x", "orientation_y", "orientation_z", "orientation_w")
ANGULAR_VELOCITY = ("angular_velocity_x", "angular_velocity_y", "angular_velocity_z")
LINEAR_ACCELERATION = ("linear_acceleration_x", "linear_acceleration_y", "linear_acceleration_z")
ANGLES = ("angle_x_deg", "angle_y_deg", "angle_z_deg")
MAGNETIC = ("magnetic_x", "magnetic_y", "magnetic_z")
TEMPERATURE = "temperature_c"
COLUMNS: tuple[str, ...] = ("t_ns", *ORIENTATION, *ANGULAR_VELOCITY, *LINEAR_ACCELERATION,
                            *ANGLES, *MAGNETIC, TEMPERATURE)
VALUE_COLUMNS = COLUMNS[1:]
# Value packets in device order: type, the columns it carries (quaternion in device order w, x,
# y, z), and counts per unit of those columns.
VALUE_PACKETS: tuple[tuple[int, tuple[str, ...], float], ...] = (
    (ACCEL, LINEAR_ACCELERATION, 1 / ACCEL_SCALE),
    (GYRO, ANGULAR_VELOCITY, 1 / GYRO_SCALE),
    (ANGLE, ANGLES, 1 / ANGLE_SCALE),
    (MAG, MAGNETIC, 1.0),
    (QUAT, (ORIENTATION[3], *ORIENTATION[:3]), 1 / QUAT_SCALE),
)
VALUE_TYPES = tuple(p for p, _, _ in VALUE_PACKETS)
DECODED_TYPES = (TIME, *VALUE_TYPES, LONLAT)  # other known types count as unknown_type


class ImuError(ValueError):
    """An IMU recording cannot be turned into samples (one line naming the problem)."""


@dataclass(frozen=True)
class ImuReport:
    """What a parser found. ``kind`` is ``"bin"`` or ``"text"``; the other kind's fields stay 0.

    For raw bytes every byte is accounted for:
    ``len(data) == 11 * (packets + unknown_type) + bad_checksum + skipped_bytes``
    (a packet that fails its checksum counts its 0x55 as the bad packet; the bytes after it are
    scanned again and count as skipped unless they form a good packet). For text, every row is:
    ``rows == samples + duplicate_rows + bad_rows + outlier_stamps``.

    ``outlier_stamps`` counts the time stamps that jump far from both neighbours
    (:func:`tactile_data.stamps.jump_outliers`): raw bytes leave out such times.csv rows and chip
    times (placing their cycles by the others), text drops such readings.

    ``backward_stamps`` counts the time stamps that go backwards. Raw bytes leave out the
    times.csv rows that do (the fewest that leave the others in time order, see
    :func:`forward_rows`; ``first_backward`` is the byte offset of the first), so that the samples
    keep the order of their bytes; text sorts its readings by time (stable). Neither is in
    :meth:`summary`: they are repairs, reported apart.
    """

    kind: str
    samples: int
    timing: str  # "times.csv" | "chip time" | "host time" | "rate"
    packets: int = 0
    bad_checksum: int = 0
    skipped_bytes: int = 0
    unknown_type: int = 0
    partial_samples: int = 0
    rows: int = 0
    duplicate_rows: int = 0
    bad_rows: int = 0
    outlier_stamps: int = 0
    backward_stamps: int = 0
    first_backward: int | None = None  # raw bytes: offset of the first times.csv row left out

    def summary(self) -> str:
        """One line, e.g. ``"4020 packets, 312 bad checksum, 57 bytes skipped, ..."``."""
        if self.kind == "bin":
            parts = [f"{self.packets} packets", f"{self.bad_checksum} bad checksum",
                     f"{self.skipped_bytes} bytes skipped", f"{self.unknown_type} of unknown type",
                     f"{self.samples} samples ({self.partial_samples} partial)"]
        else:
            parts = [f"{self.rows} rows", f"{self.duplicate_rows} repeated",
                     f"{self.bad_rows} bad", f"{self.samples} samples"]
        if self.outlier_stamps:
            parts.append(f"{self.outlier_stamps} time stamps far from both neighbours dropped")
        return ", ".join(parts) + f", timed by {self.timing}"


# --------------------------------------------------------------------------------------------
# Encoder (synthetic data and tests)


def _packets(ptype: int, payload: np.ndarray) -> np.ndarray:
    """Full packets (n, 11) from (n, 8) payload bytes, checksum included."""
    out = np.empty((len(payload), PACKET_SIZE), dtype=np.uint8)
    out[:, 0] = HEADER
    out[:, 1] = ptype
    out[:, 2:10] = payload
    out[:, 10] = out[:, :10].sum(axis=1, dtype=np.int64) & 0xFF
    return out


def _int16_payload(values: np.ndarray) -> np.ndarray:
    """(n, 8) bytes of four int16 LE from (n, k<=4) values in counts, rounded and clipped."""
    words = np.zeros((len(values), 4), dtype="<i2")
    words[:, :values.shape[1]] = np.clip(np.rint(values), -32768, 32767)
    return words.view(np.uint8).reshape(len(values), 8)


def _chip_time_payload(t_ns: np.ndarray) -> np.ndarray:
    """(n, 8) bytes of 0x50 chip time (UTC) from ns since the epoch."""
    t = t_ns.astype("datetime64[ns]")
    day = t.astype("datetime64[D]")
    month = t.astype("datetime64[M]")
    ms_of_day = (t - day).astype("timedelta64[ms]").astype(np.int64)
    out = np.empty((len(t_ns), 8), dtype=np.uint8)
    out[:, 0] = t.astype("datetime64[Y]").astype(np.int64) + 1970 - 2000
    out[:, 1] = month.astype(np.int64) % 12 + 1
    out[:, 2] = (day - month.astype("datetime64[D]")).astype(np.int64) + 1
    out[:, 3] = ms_of_day // 3_600_000
    out[:, 4] = ms_of_day // 60_000 % 60
    out[:, 5] = ms_of_day // 1000 % 60
    out[:, 6:8] = (ms_of_day % 1000).astype("<u2").view(np.uint8).reshape(-1, 2)
    return out


def encode_imu_bin(samples: pd.DataFrame, *, chip_time: bool = True) -> tuple[bytes, np.ndarray]:
    """Encodes samples as the byte stream a WitMotion IMU sends (inverse of ``parse_imu_bin``).

    Each row becomes one update cycle in device order: 0x50 chip time (when ``chip_time``, from
    ``t_ns`` as UTC), 0x51 acceleration (+ temperature, 0 when missing), 0x52 gyro, 0x53 angle,
    0x54 magnetometer, 0x59 quaternion. A packet is sent only when all its values are present
    (a missing column counts as NaN). Values are quantised with the device's scales and clipped.

    Args:
        samples: ``t_ns`` and any subset of the other ``COLUMNS``.
        chip_time: whether to send 0x50 chip time packets.

    Returns:
        The bytes, and the byte offset (int64) at which each row's first packet starts.

    Raises:
        ValueError: a row would send no value packet, or ``t_ns`` is missing.
    """
    if "t_ns" not in samples:
        raise ValueError("samples need a t_ns column")
    n = len(samples)
    frame = samples.reindex(columns=list(VALUE_COLUMNS)).astype(np.float64)
    blocks: list[np.ndarray] = []  # (n, 11) packets per type, in device order
    present: list[np.ndarray] = []
    for ptype, columns, counts_per_unit in VALUE_PACKETS:
        values = frame[list(columns)].to_numpy()
        present.append(~np.isnan(values).any(axis=1))
        counts = values * counts_per_unit
        if ptype == ACCEL:
            counts = np.column_stack([counts, frame[TEMPERATURE].to_numpy() / TEMP_SCALE])
        blocks.append(_packets(ptype, _int16_payload(np.nan_to_num(counts))))
    empty = ~np.any(present, axis=0)
    if empty.any():
        raise ValueError(f"row {int(np.argmax(empty))} has no value to send")
    if chip_time:
        t_ns = samples["t_ns"].to_numpy(dtype=np.int64)
        blocks.insert(0, _packets(TIME, _chip_time_payload(t_ns)))
        present.insert(0, np.ones(n, dtype=bool))
    stacked = np.stack(blocks, axis=1)  # (n, types, 11)
    mask = np.stack(present, axis=1)
    per_row = mask.sum(axis=1)
    offsets = (np.concatenate([[0], np.cumsum(per_row)[:-1]]) * PACKET_SIZE).astype(np.int64)
    return stacked[mask].tobytes(), offsets


# --------------------------------------------------------------------------------------------
# Shared helpers


def _euler_to_quaternion(angles_deg: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions x, y, z, w from (n, 3) roll, pitch, yaw in degrees (q = Rz·Ry·Rx)."""
    half = np.deg2rad(angles_deg) / 2
    cr, cp, cy = np.cos(half).T
    sr, sp, sy = np.sin(half).T
    return np.column_stack([sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy,
                            cr * cp * sy - sr * sp * cy,
                            cr * cp * cy + sr * sp * sy])


def _frame(t_ns: np.ndarray, values: dict[str, np.ndarray], n: int) -> pd.DataFrame:
    """The output table: ``COLUMNS`` in order, orientation filled from the angles where the
    quaternion is missing, sorted by time (stable)."""
    columns = {c: np.asarray(values.get(c, np.full(n, np.nan)), dtype=np.float64)
               for c in VALUE_COLUMNS}
    quaternion = np.column_stack([columns[c] for c in ORIENTATION])
    angles = np.column_stack([columns[c] for c in ANGLES])
    from_angles = np.isnan(quaternion).any(axis=1) & ~np.isnan(angles).any(axis=1)
    quaternion[from_angles] = _euler_to_quaternion(angles[from_angles])
    quaternion[np.isnan(quaternion).any(axis=1)] = np.nan
    columns.update(zip(ORIENTATION, quaternion.T))
    frame = pd.DataFrame({"t_ns": np.asarray(t_ns, dtype=np.int64), **columns})
    return frame.sort_values("t_ns", kind="stable", ignore_index=True)


def _interp_ns(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    """Piecewise-linear ns times at ``x`` through (xp strictly increasing, fp int64 ns), extended
    linearly past both ends; exact at the given points (computed relative to fp[0])."""
    x = np.asarray(x, dtype=np.float64)
    xp = np.asarray(xp, dtype=np.float64)
    rel = (np.asarray(fp, dtype=np.int64) - fp[0]).astype(np.float64)
    y = np.interp(x, xp, rel)
    if len(xp) >= 2:
        lo, hi = x < xp[0], x > xp[-1]
        y[lo] = rel[0] + (x[lo] - xp[0]) * (rel[1] - rel[0]) / (xp[1] - xp[0])
        y[hi] = rel[-1] + (x[hi] - xp[-1]) * (rel[-1] - rel[-2]) / (xp[-1] - xp[-2])
    return int(fp[0]) + np.rint(y).astype(np.int64)


def _rate_times(count: int, start_time_ns: int | None, rate_hz: float | None) -> np.ndarray:
    """``start_time_ns + k / rate_hz`` for k in 0..count-1.

    Raises:
        ImuError: no rate, or no start time to count from.
    """
    if rate_hz is None:
        raise ImuError("no time stamps in the file and no imu_rate_hz to time the samples")
    if not rate_hz > 0:
        raise ImuError(f"imu_rate_hz must be positive, got {rate_hz}")
    if start_time_ns is None:
        raise ImuError("timing by imu_rate_hz needs start_time_ns (in trial.json)")
    if int(start_time_ns) + max(count - 1, 0) * 1e9 / rate_hz >= INT64_MAX:
        raise ImuError(f"{count} samples at imu_rate_hz {rate_hz} from start_time_ns {start_time_ns} end "
                       "beyond int64 ns")
    return int(start_time_ns) + np.rint(np.arange(count) * (1e9 / rate_hz)).astype(np.int64)


# --------------------------------------------------------------------------------------------
# Raw bytes


TIMES_ROW = re.compile(r"(\d+)\s*,\s*(\d+)")


def _clipped(text: str, limit: int = 40) -> str:
    """A piece of an input as an error shows it: quoted, escaped, at most ``limit`` characters."""
    return repr(text if len(text) <= limit else text[:limit - 3] + "...")


def read_times_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Reads ``imu.bin.times.csv`` (``offset,t_ns``: host time at which that byte arrived).

    UTF-8 text (a byte order mark is fine), blank lines ignored; both columns are non-negative
    int64 integers. Times that go backwards are not refused here: :func:`parse_imu_bin` leaves
    those rows out.

    Returns:
        Offsets and times, both int64, offsets strictly increasing.

    Raises:
        ImuError: unreadable or not UTF-8 text, wrong header, a row that is not two integers (the
            message names its line), fewer than two rows, or offsets that do not increase.
    """
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ImuError(f"times file cannot be read ({error.strerror or error})") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        raise ImuError(f"times file is not text (byte 0x{raw[error.start]:02x} at offset {error.start} is not "
                       "UTF-8); expected rows of 'offset,t_ns'") from None
    lines = [(number, line.strip()) for number, line in
             enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=1) if line.strip()]
    if not lines:
        raise ImuError("times file is empty; expected the header 'offset,t_ns' and rows")
    if lines[0][1].replace(" ", "") != "offset,t_ns":
        raise ImuError(f"times file header must be 'offset,t_ns', got {_clipped(lines[0][1])} (line {lines[0][0]})")
    rows: list[tuple[int, int]] = []
    numbers: list[int] = []
    for number, line in lines[1:]:
        match = TIMES_ROW.fullmatch(line)
        if match is None:
            raise ImuError(f"times file has a row that is not two integers 'offset,t_ns' (line {number}: "
                           f"{_clipped(line)})")
        row = (int(match[1]), int(match[2]))
        if max(row) > INT64_MAX:
            raise ImuError(f"times file has a value beyond int64 (line {number}: {_clipped(line)})")
        rows.append(row)
        numbers.append(number)
    if len(rows) < 2:
        raise ImuError("times file needs at least two rows of 'offset,t_ns'")
    table = np.array(rows, dtype=np.int64)
    offsets, t_ns = table[:, 0], table[:, 1]
    if np.any(np.diff(offsets) <= 0):
        first = int(np.argmax(np.diff(offsets) <= 0)) + 1
        raise ImuError(f"times file offsets do not increase (line {numbers[first]})")
    return offsets, t_ns


def forward_rows(t_ns: np.ndarray) -> np.ndarray:
    """Returns a mask of the rows to keep so that the times never go backwards: the longest
    non-decreasing subsequence (the fewest rows left out).

    Two swapped times lose one of the two; one time off into the past (or the future) loses only
    itself; a clock stepped back loses the rows on the shorter side of the step.
    """
    t = np.asarray(t_ns, dtype=np.int64)
    keep = np.ones(len(t), dtype=bool)
    if len(t) < 2 or np.all(np.diff(t) >= 0):
        return keep
    tails: list[int] = []  # tails[k]: the smallest last time of a kept run of k + 1 rows ...
    tail_rows: list[int] = []  # ... and its row
    previous = np.full(len(t), -1, dtype=np.int64)
    for row, value in enumerate(t.tolist()):
        k = bisect_right(tails, value)
        if k == len(tails):
            tails.append(value)
            tail_rows.append(row)
        else:
            tails[k], tail_rows[k] = value, row
        previous[row] = tail_rows[k - 1] if k else -1
    keep[:] = False
    row = tail_rows[-1]
    while row >= 0:
        keep[row] = True
        row = int(previous[row])
    return keep


def _resolve_overlaps(starts: np.ndarray) -> np.ndarray:
    """Greedy left-to-right choice among valid packet starts: one that begins inside an accepted
    packet is a false start. Only starts within 11 bytes of their predecessor are looped over."""
    keep = np.ones(len(starts), dtype=bool)
    for i in np.flatnonzero(np.diff(starts) < PACKET_SIZE) + 1:
        j = i - 1
        while not keep[j]:
            j -= 1
        keep[i] = starts[i] >= starts[j] + PACKET_SIZE
    return starts[keep]


def _scan(buf: np.ndarray) -> tuple[np.ndarray, int]:
    """Finds the good packets, as a byte-by-byte resynchronising reader would.

    A 0x55 followed by a known type and a matching checksum is a packet (its 11 bytes are
    consumed); a 0x55 whose known-type packet fails its checksum is a bad packet and reading goes
    on at the next byte; everything else is skipped.

    Returns:
        Start offsets of the good packets, and the number of bad-checksum packets.
    """
    if len(buf) < PACKET_SIZE:
        return np.zeros(0, dtype=np.int64), 0
    cand = np.flatnonzero(buf[: len(buf) - PACKET_SIZE + 1] == HEADER)
    checksum = np.zeros(len(cand), dtype=np.uint8)  # uint8 sums wrap: the sum & 0xFF
    for k in range(PACKET_SIZE - 1):
        checksum += buf[cand + k]
    checksum_ok = checksum == buf[cand + PACKET_SIZE - 1]
    ptype = buf[cand + 1]
    known = (ptype >= KNOWN_TYPES.start) & (ptype < KNOWN_TYPES.stop)
    good = _resolve_overlaps(cand[known & checksum_ok])
    bad = cand[known & ~checksum_ok]
    if len(good):
        j = np.maximum(np.searchsorted(good, bad, side="right") - 1, 0)
        bad = bad[~((bad >= good[j]) & (bad < good[j] + PACKET_SIZE))]
    return good, len(bad)


def _cycle_starts(ptype: np.ndarray) -> np.ndarray:
    """Whether each packet starts an update cycle: an 0x51 (with the 0x50 right before it, which
    then starts the cycle instead), or a packet whose type already occurred in the cycle."""
    n = len(ptype)
    prev_type = np.concatenate([[-1], ptype[:-1]])
    next_type = np.concatenate([ptype[1:], [-1]])
    starts = ((ptype == ACCEL) & (prev_type != TIME)) | ((ptype == TIME) & (next_type == ACCEL))
    starts[:1] = True
    # Repeats: the previous packet of the same type lies in the same segment.
    order = np.lexsort((np.arange(n), ptype))
    prev_same = np.full(n, -1)
    same = ptype[order[1:]] == ptype[order[:-1]]
    prev_same[order[1:][same]] = order[:-1][same]
    segment_start = np.flatnonzero(starts)[np.cumsum(starts) - 1]
    repeated_segments = np.unique(segment_start[prev_same >= segment_start])
    bounds = np.append(np.flatnonzero(starts), n)
    for first in repeated_segments:
        last = bounds[np.searchsorted(bounds, first, side="right")]
        seen = 0
        for i in range(first, last):
            bit = 1 << int(ptype[i] - KNOWN_TYPES.start)
            if seen & bit:
                starts[i] = True
                seen = 0
            seen |= bit
    return starts


def _chip_time_ns(payload: np.ndarray) -> np.ndarray:
    """ns since the epoch (UTC) from (n, 8) 0x50 payloads; -1 where the date is not valid."""
    fields = payload[:, :6].astype(np.int64)
    ms = payload[:, 6:8].copy().view("<u2")[:, 0].astype(np.int64)
    year, month, day, hour, minute, second = fields.T
    valid = ((month >= 1) & (month <= 12) & (day >= 1) & (day <= 31) & (hour < 24)
             & (minute < 60) & (second < 60) & (ms < 1000))
    months = (year + 2000 - 1970) * 12 + np.clip(month, 1, 12) - 1
    days = months.astype("datetime64[M]").astype("datetime64[D]").astype(np.int64) + day - 1
    t = (((days * 24 + hour) * 60 + minute) * 60 + second) * 1_000_000_000 + ms * 1_000_000
    return np.where(valid, t, -1)


def _count_partial(ptype: np.ndarray, cycle: np.ndarray, has_value: np.ndarray) -> int:
    """Samples lacking a packet type that most samples have (a stray packet, e.g. one false start
    among garbage, does not make every other sample partial)."""
    type_bits = np.zeros(len(has_value), dtype=np.int64)
    np.bitwise_or.at(type_bits, cycle, 1 << (ptype - KNOWN_TYPES.start))
    bits = type_bits[has_value]
    common = [1 << k for k in range(len(KNOWN_TYPES))
              if 2 * np.count_nonzero(bits & (1 << k)) > len(bits)]
    expected = int(np.bitwise_or.reduce(common)) if common else 0
    return int(np.count_nonzero((bits & expected) != expected))


def _cycle_values(payload: np.ndarray, ptype: np.ndarray, cycle: np.ndarray,
                  n_cycles: int) -> dict[str, np.ndarray]:
    """Decoded values per cycle (NaN where its packet did not arrive), from (n, 8) payloads."""
    words = payload.view("<i2").astype(np.float64)  # (n, 4) int16
    values = {c: np.full(n_cycles, np.nan) for c in VALUE_COLUMNS}
    for p, columns, counts_per_unit in VALUE_PACKETS:
        rows = np.flatnonzero(ptype == p)
        target, block = cycle[rows], words[rows]
        for k, column in enumerate(columns):
            values[column][target] = block[:, k] / counts_per_unit
        if p == ACCEL:
            values[TEMPERATURE][target] = block[:, 3] * TEMP_SCALE
    return values


NO_ROWS = np.zeros(0, dtype=np.int64)


def _cycle_times(
    starts: np.ndarray, payload: np.ndarray, ptype: np.ndarray, cycle: np.ndarray,
    offset_times: tuple[np.ndarray, np.ndarray] | None, start_time_ns: int | None,
    rate_hz: float | None,
) -> tuple[np.ndarray, str, int, np.ndarray]:
    """Time of every cycle, the timing used (see ``parse_imu_bin``), how many stamps were
    dropped as outliers, and the byte offsets of the times.csv rows left out as going backwards."""
    n_cycles = int(cycle[-1]) + 1
    if offset_times is not None:
        offsets, times = (np.asarray(a, dtype=np.int64) for a in offset_times)
        if len(offsets) < 2 or len(offsets) != len(times) or np.any(np.diff(offsets) <= 0):
            raise ImuError("offset_times need two or more rows with increasing offsets")
        keep = ~jump_outliers(times)
        dropped = int((~keep).sum())
        backward = keep.copy()
        keep[keep] = forward_rows(times[keep])
        backward &= ~keep
        if keep.sum() < 2:
            raise ImuError("times.csv: fewer than two rows left once those whose time goes backwards or jumps "
                           "far are left out")
        first_byte = starts[np.flatnonzero(np.diff(cycle, prepend=-1))]
        return (_interp_ns(first_byte, offsets[keep], times[keep]), "times.csv", dropped,
                offsets[backward])
    is_time = ptype == TIME
    chip_ns = _chip_time_ns(payload[is_time])
    valid = chip_ns >= 0
    outliers = jump_outliers(chip_ns[valid])
    valid[valid] = ~outliers
    if valid.sum() >= 2:
        chip_cycles, chip_ns = cycle[is_time][valid], chip_ns[valid]
        t_ns = _interp_ns(np.arange(n_cycles), chip_cycles, chip_ns)
        if start_time_ns is not None:
            t_ns += int(start_time_ns) - int(chip_ns[0])
        return t_ns, "chip time", int(outliers.sum()), NO_ROWS
    return _rate_times(n_cycles, start_time_ns, rate_hz), "rate", 0, NO_ROWS


def parse_imu_bin(
    data: bytes,
    *,
    offset_times: tuple[np.ndarray, np.ndarray] | None = None,
    start_time_ns: int | None = None,
    rate_hz: float | None = None,
) -> tuple[pd.DataFrame, ImuReport]:
    """Parses raw WitMotion serial bytes (``imu.bin``) into one sample per update cycle.

    Timing, the first that applies: ``offset_times`` (from ``imu.bin.times.csv``, interpolated at
    each cycle's first byte, extended linearly past its ends; rows whose time goes backwards are
    left out, see :func:`forward_rows`, so that samples keep the order of their bytes); 0x50 chip time (at least two
    cycles carry a valid one; cycles whose time packet was lost are placed by cycle count between
    them), shifted so that the first time packet falls at ``start_time_ns`` (taken as UTC when
    it is None); else ``start_time_ns + k / rate_hz`` with k counting every cycle, so lost
    packets never shift later samples. Cycles without any value packet give no sample. A
    times.csv row or chip time that jumps far from both neighbours is left out (``outlier_stamps``).

    Returns:
        The samples (``COLUMNS``) and the report.

    Raises:
        ImuError: no good packet or no sample, bad ``offset_times``, or no way to time samples.
    """
    buf = np.frombuffer(data, dtype=np.uint8)
    starts, bad_checksum = _scan(buf)
    if not len(starts):
        raise ImuError(f"no valid WitMotion packet in {len(buf)} bytes "
                       f"({bad_checksum} failed their checksum)")
    ptype = buf[starts + 1].astype(np.int64)
    decoded = np.isin(ptype, DECODED_TYPES)
    cycle = np.cumsum(_cycle_starts(ptype)) - 1
    n_cycles = int(cycle[-1]) + 1
    has_value = np.zeros(n_cycles, dtype=bool)
    has_value[cycle[np.isin(ptype, VALUE_TYPES)]] = True
    if not has_value.any():
        raise ImuError(f"no IMU sample in {len(starts)} good packets (no value packet)")
    payload = np.lib.stride_tricks.sliding_window_view(buf, PACKET_SIZE)[starts, 2:10]
    values = _cycle_values(payload, ptype, cycle, n_cycles)
    t_ns, timing, outliers, backward = _cycle_times(starts, payload, ptype, cycle, offset_times,
                                                    start_time_ns, rate_hz)
    frame = _frame(t_ns[has_value], {c: v[has_value] for c, v in values.items()},
                   int(has_value.sum()))
    return frame, ImuReport(
        kind="bin", samples=len(frame), timing=timing, packets=int(decoded.sum()),
        bad_checksum=bad_checksum, unknown_type=int((~decoded).sum()),
        skipped_bytes=len(buf) - PACKET_SIZE * len(starts) - bad_checksum,
        partial_samples=_count_partial(ptype[decoded], cycle[decoded], has_value), outlier_stamps=outliers,
        backward_stamps=len(backward), first_backward=int(backward[0]) if len(backward) else None)


# --------------------------------------------------------------------------------------------
# Text exports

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
    names = ", ".join(_clipped(f.strip(), 24) for f in fields[:MAX_SHOWN_FIELDS])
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
        t_ns = _rate_times(len(readings), start_time_ns, rate_hz)
    else:
        readings = readings[~jump_outliers(stamps[readings])]
        t_ns = stamps[readings]
        if start_time_ns is not None and timing not in HOST_CLOCK:
            if float(t_ns.max()) - float(t_ns.min()) + int(start_time_ns) >= INT64_MAX:
                raise ImuError(f"{timing} stamps span {(float(t_ns.max()) - float(t_ns.min())) / 1e9:.3g} s: from "
                               "start_time_ns that ends beyond int64 ns")
            t_ns = t_ns - t_ns.min() + int(start_time_ns)
    backward = np.flatnonzero(np.diff(t_ns) < 0)
    frame = _frame(t_ns, {c: v[readings] for c, v in values.items()}, len(readings))
    return frame, ImuReport(kind="text", samples=len(frame), timing=timing, rows=len(body), duplicate_rows=repeats,
                            bad_rows=bad_rows, outlier_stamps=len(good) - repeats - len(readings),
                            backward_stamps=len(backward))
