"""WitMotion raw serial bytes (``imu.bin``) and their arrival log (``imu.bin.times.csv``).

:func:`parse_imu_bin` reads the stream as a byte-by-byte resynchronising reader would (packets in
:mod:`.witmotion_packets`), groups the packets into update cycles and times them.
"""

from __future__ import annotations

import re
from bisect import bisect_right
from pathlib import Path

import numpy as np
import pandas as pd

from tactile_data.converters.witmotion_packets import (
    ACCEL,
    DECODED_TYPES,
    HEADER,
    KNOWN_TYPES,
    PACKET_SIZE,
    TEMP_SCALE,
    TEMPERATURE,
    TIME,
    VALUE_COLUMNS,
    VALUE_PACKETS,
    VALUE_TYPES,
)
from tactile_data.converters.witmotion_samples import INT64_MAX, ImuError, ImuReport, clipped, rate_times, sample_table
from tactile_data.stamps import jump_outliers

__all__ = ["cycle_starts", "forward_rows", "parse_imu_bin", "read_times_csv"]


TIMES_ROW = re.compile(r"(\d+)\s*,\s*(\d+)")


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
        raise ImuError(f"times file header must be 'offset,t_ns', got {clipped(lines[0][1])} (line {lines[0][0]})")
    rows: list[tuple[int, int]] = []
    numbers: list[int] = []
    for number, line in lines[1:]:
        match = TIMES_ROW.fullmatch(line)
        if match is None:
            raise ImuError(f"times file has a row that is not two integers 'offset,t_ns' (line {number}: "
                           f"{clipped(line)})")
        row = (int(match[1]), int(match[2]))
        if max(row) > INT64_MAX:
            raise ImuError(f"times file has a value beyond int64 (line {number}: {clipped(line)})")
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


def cycle_starts(data: bytes) -> tuple[np.ndarray, int]:
    """Where the update cycles of raw WitMotion bytes begin, as :func:`parse_imu_bin` cuts them
    (byte offsets), and how many packets failed their checksum: for readers of a live stream,
    which decode the whole cycles (all but the last) as the bytes come."""
    buf = np.frombuffer(data, dtype=np.uint8)
    starts, bad_checksum = _scan(buf)
    if not len(starts):
        return starts, bad_checksum
    return starts[_cycle_starts(buf[starts + 1].astype(np.int64))], bad_checksum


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
    return rate_times(n_cycles, start_time_ns, rate_hz), "rate", 0, NO_ROWS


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
    frame = sample_table(t_ns[has_value], {c: v[has_value] for c, v in values.items()},
                   int(has_value.sum()))
    return frame, ImuReport(
        kind="bin", samples=len(frame), timing=timing, packets=int(decoded.sum()),
        bad_checksum=bad_checksum, unknown_type=int((~decoded).sum()),
        skipped_bytes=len(buf) - PACKET_SIZE * len(starts) - bad_checksum,
        partial_samples=_count_partial(ptype[decoded], cycle[decoded], has_value), outlier_stamps=outliers,
        backward_stamps=len(backward), first_backward=int(backward[0]) if len(backward) else None)
