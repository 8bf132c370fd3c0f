"""WitMotion IMU: binary encoder/parser round trips, resynchronisation properties, text exports
(the vendor's real SDK recordings and synthetic variants of the other exports)."""

from __future__ import annotations

import os
import tempfile
import warnings
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tactile_data.converters import witmotion, witmotion_binary, witmotion_packets, witmotion_samples, witmotion_text
from tactile_data.converters.witmotion import (
    COLUMNS,
    ImuError,
    encode_imu_bin,
    forward_rows,
    parse_imu_bin,
    parse_imu_text,
    read_times_csv,
)
from tactile_data.converters.witmotion_packets import checksum_ok
from tactile_data.synth import exo

G = 9.80665
T0 = 1_657_022_302_115_000_000  # 2022-07-05 11:58:22.115 UTC, on a whole millisecond
RATE_HZ = 100.0
PERIOD_NS = 10_000_000
ACCEL = [f"linear_acceleration_{a}" for a in "xyz"]
GYRO = [f"angular_velocity_{a}" for a in "xyz"]
ANGLES = [f"angle_{a}_deg" for a in "xyz"]
MAG = [f"magnetic_{a}" for a in "xyz"]
QUAT = [f"orientation_{a}" for a in "xyzw"]
# Half a quantisation step of each column (plus float slack).
HALF_STEP = {**dict.fromkeys(ACCEL, 8 * G / 32768), **dict.fromkeys(GYRO, np.deg2rad(1000) / 32768),
             **dict.fromkeys(ANGLES, 90 / 32768), **dict.fromkeys(MAG, 0.5),
             **dict.fromkeys(QUAT, 0.5 / 32768), "temperature_c": 0.005}
DECODED_TYPES = {0x50, 0x51, 0x52, 0x53, 0x54, 0x57, 0x59}

REAL = Path(os.environ.get("TACTILE_DATA_REAL",
                           Path(__file__).parents[2] / ".." / "shared" / "real"))
REAL_WITMOTION = REAL / "witmotion"
# SDK recordings: rows the recorder writes per reading (one after each of 0x54, 0x57, 0x58, 0x59
# when the device sends them), and whether the quaternion columns hold values.
REAL_FILES = {
    "20220705190138.txt": (4, True),
    "20220706095740.txt": (1, False),
    "20220706095954.txt": (4, True),
    "20220706101809.txt": (4, True),
    "20220706101915.txt": (4, True),
    "20220706103542.txt": (4, True),
    "20220714084918.txt": (3, False),
}


# --------------------------------------------------------------------------------------------
# Independent helpers (written from the protocol, not from the module)


def packet(ptype: int, payload: bytes) -> bytes:
    body = bytes([0x55, ptype]) + payload
    return body + bytes([sum(body) & 0xFF])


def reference_scan(data: bytes) -> tuple[list[int], int, int]:
    """Byte-by-byte resynchronising reader: (good packet starts, bad checksums, skipped bytes)."""
    good, bad, skipped, i = [], 0, 0, 0
    while i < len(data):
        if data[i] == 0x55 and i + 11 <= len(data) and 0x50 <= data[i + 1] <= 0x5A:
            if sum(data[i:i + 10]) & 0xFF == data[i + 10]:
                good.append(i)
                i += 11
                continue
            bad += 1
        else:
            skipped += 1
        i += 1
    return good, bad, skipped


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions given as x, y, z, w."""
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])


def euler_quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """x, y, z, w of Rz(yaw)·Ry(pitch)·Rx(roll), angles in degrees, as a product of turns."""
    def turn(axis: int, deg: float) -> np.ndarray:
        q = np.zeros(4)
        q[axis], q[3] = np.sin(np.deg2rad(deg) / 2), np.cos(np.deg2rad(deg) / 2)
        return q
    return quat_mul(quat_mul(turn(2, yaw), turn(1, pitch)), turn(0, roll))


def rotation_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    r, p, y = np.deg2rad([roll, pitch, yaw])
    rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    conjugate = q * [-1, -1, -1, 1]
    return quat_mul(quat_mul(q, np.append(v, 0)), conjugate)[:3]


def same_rotation(q1: np.ndarray, q2: np.ndarray, tol: float = 1e-3) -> bool:
    return abs(abs(float(np.dot(q1, q2))) - 1) < tol


def synthetic_samples(n: int, seed: int = 0, *, orientation: bool = True) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    df = pd.DataFrame({"t_ns": T0 + np.arange(n, dtype=np.int64) * PERIOD_NS})
    df[ACCEL] = rng.normal(0, 3, (n, 3)) + [0, 0, G]
    df[GYRO] = rng.normal(0, 1, (n, 3))
    df[ANGLES] = rng.uniform(-60, 60, (n, 3))
    df[MAG] = rng.integers(-3000, 3000, (n, 3)).astype(float)
    df["temperature_c"] = rng.uniform(20, 40, n).round(2)
    if orientation:
        q = rng.normal(size=(n, 4))
        df[QUAT] = q / np.linalg.norm(q, axis=1, keepdims=True)
    return df


def assert_values_close(out: pd.DataFrame, expected: pd.DataFrame) -> None:
    assert list(out.columns) == list(COLUMNS)
    assert out["t_ns"].dtype == np.int64
    for column, tol in HALF_STEP.items():
        if column in expected:
            np.testing.assert_allclose(out[column], expected[column], atol=tol * 1.0001, rtol=0,
                                       err_msg=column)


def drop_bytes(data: bytes, start: int, length: int = 11) -> bytes:
    return data[:start] + data[start + length:]


# --------------------------------------------------------------------------------------------
# The modules: protocol and encoder, shared results, binary and text parsers, the public face


def test_one_public_face_over_modules_that_do_one_job_each() -> None:
    assert sorted(witmotion.__all__) == ["COLUMNS", "ImuError", "ImuReport", "encode_imu_bin", "forward_rows",
                                         "parse_imu_bin", "parse_imu_text", "read_times_csv"]
    assert witmotion.encode_imu_bin is witmotion_packets.encode_imu_bin is exo.encode_imu_bin  # the synthesiser's
    assert witmotion.parse_imu_bin is witmotion_binary.parse_imu_bin
    assert witmotion.parse_imu_text is witmotion_text.parse_imu_text
    assert witmotion.ImuError is witmotion_samples.ImuError and witmotion.COLUMNS is witmotion_packets.COLUMNS
    assert witmotion_packets.COLUMNS == ("t_ns", *witmotion_packets.VALUE_COLUMNS)
    assert {p for p, _, _ in witmotion_packets.VALUE_PACKETS} < set(witmotion_packets.DECODED_TYPES)
    assert set(witmotion_packets.DECODED_TYPES) <= set(witmotion_packets.KNOWN_TYPES)


def test_checksum_ok_is_the_protocol_checksum() -> None:
    good = packet(0x51, bytes(range(8)))
    data = b"\x00" + good + good[:7]
    assert checksum_ok(data, 1)
    assert not checksum_ok(data, 0)  # not at a packet start
    assert not checksum_ok(data, 12)  # cut short
    assert not checksum_ok(b"\x00" + good[:5] + bytes([good[5] ^ 1]) + good[6:], 1)


# --------------------------------------------------------------------------------------------
# Binary: round trips and timing


def test_round_trip_in_every_timing_mode(tmp_path: Path) -> None:
    samples = synthetic_samples(50)
    data, offsets = encode_imu_bin(samples)
    assert len(data) == 50 * 6 * 11 and list(offsets) == list(range(0, len(data), 66))

    out, report = parse_imu_bin(data, start_time_ns=T0)  # chip time, first packet at T0
    assert_values_close(out, samples)
    assert (out["t_ns"] == samples["t_ns"]).all()
    assert (report.timing, report.samples, report.packets) == ("chip time", 50, 300)
    assert (report.bad_checksum, report.skipped_bytes, report.partial_samples) == (0, 0, 0)

    out, _ = parse_imu_bin(data)  # chip time as UTC
    assert (out["t_ns"] == samples["t_ns"]).all()

    times = tmp_path / "imu.bin.times.csv"
    times.write_text("offset,t_ns\n" + "".join(f"{o},{t}\n" for o, t in zip(offsets, samples.t_ns)))
    out, report = parse_imu_bin(data, offset_times=read_times_csv(times), start_time_ns=0)
    assert report.timing == "times.csv" and (out["t_ns"] == samples["t_ns"]).all()

    data, _ = encode_imu_bin(samples, chip_time=False)
    out, report = parse_imu_bin(data, start_time_ns=T0, rate_hz=RATE_HZ)
    assert report.timing == "rate" and (out["t_ns"] == samples["t_ns"]).all()
    assert_values_close(out, samples)


def test_times_csv_is_interpolated_between_and_beyond_its_rows() -> None:
    samples = synthetic_samples(10)
    data, offsets = encode_imu_bin(samples, chip_time=False)
    # one row per 3 samples; the last samples lie past the last row
    rows = slice(0, 8, 3)
    out, _ = parse_imu_bin(data, offset_times=(offsets[rows], samples.t_ns.to_numpy()[rows]))
    assert (out["t_ns"] == samples["t_ns"]).all()


def test_outlying_times_csv_rows_and_chip_times_are_dropped() -> None:
    samples = synthetic_samples(30)
    data, offsets = encode_imu_bin(samples)
    times = samples.t_ns.to_numpy().copy()
    times[12] += 10**15  # some 11 days late
    out, report = parse_imu_bin(data, offset_times=(offsets, times))
    assert (out["t_ns"] == samples["t_ns"]).all() and report.outlier_stamps == 1
    assert "1 time stamps far from both neighbours dropped, timed by times.csv" in report.summary()
    glitched = bytearray(data)
    start = 20 * 66  # cycle 20's 0x50 packet: its hour two hours on
    glitched[start + 5] += 2
    glitched[start + 10] = sum(glitched[start:start + 10]) & 0xFF
    out, report = parse_imu_bin(bytes(glitched))
    assert (out["t_ns"] == samples["t_ns"]).all() and (report.timing, report.outlier_stamps) == ("chip time", 1)


def test_missing_values_send_no_packet_and_come_back_nan() -> None:
    samples = synthetic_samples(4)
    samples.loc[1, GYRO[0]] = np.nan  # one missing gyro value: no 0x52 in cycle 1
    samples.loc[2, QUAT] = np.nan
    samples = samples.drop(columns=["temperature_c"])  # temperature not sent: 0 in the 0x51
    data, _ = encode_imu_bin(samples)
    assert len(data) == (4 * 6 - 2) * 11
    out, report = parse_imu_bin(data, start_time_ns=T0)
    assert out.loc[1, GYRO].isna().all() and out.loc[1, ACCEL].notna().all()
    expected = euler_quaternion(*samples.loc[2, ANGLES])
    assert same_rotation(out.loc[2, QUAT].to_numpy(float), expected)  # from the angles
    assert (out["temperature_c"] == 0).all()
    assert report.partial_samples == 2


def test_encoder_refuses_a_row_without_values() -> None:
    samples = synthetic_samples(3)
    samples.loc[1, list(COLUMNS[1:])] = np.nan
    with pytest.raises(ValueError, match="row 1"):
        encode_imu_bin(samples)


@pytest.mark.parametrize("chip_time", [False, True])
def test_lost_accel_packet_keeps_the_sample_and_later_times(chip_time: bool) -> None:
    samples = synthetic_samples(6)
    data, offsets = encode_imu_bin(samples, chip_time=chip_time)
    accel_at = offsets[2] + (11 if chip_time else 0)
    assert data[accel_at + 1] == 0x51
    out, report = parse_imu_bin(drop_bytes(data, accel_at), start_time_ns=T0, rate_hz=RATE_HZ)
    assert len(out) == 6 and report.partial_samples == 1
    assert out.loc[2, [*ACCEL, "temperature_c"]].isna().all()
    assert out.loc[2, [*GYRO, *ANGLES, *MAG, *QUAT]].notna().all()
    assert (out["t_ns"] == samples["t_ns"]).all()  # nothing after the loss is shifted
    assert_values_close(out.drop(index=2), samples.drop(index=2))


def test_lost_or_corrupt_chip_time_is_placed_by_cycle_count() -> None:
    samples = synthetic_samples(8)
    data, offsets = encode_imu_bin(samples)
    corrupt = bytearray(drop_bytes(data, offsets[3]))  # row 3 loses its 0x50 ...
    corrupt[offsets[6] - 11 + 4] ^= 0xFF  # ... row 6's 0x50 fails its checksum
    out, report = parse_imu_bin(bytes(corrupt), start_time_ns=T0)
    assert report.timing == "chip time" and report.bad_checksum == 1
    assert (out["t_ns"] == samples["t_ns"]).all()


def test_lost_chip_time_after_the_first_keeps_first_at_start_time() -> None:
    samples = synthetic_samples(5)
    data, offsets = encode_imu_bin(samples)
    out, _ = parse_imu_bin(drop_bytes(data, offsets[0]), start_time_ns=5_000)
    assert list(out["t_ns"]) == [5_000 + (k - 1) * PERIOD_NS for k in range(5)]


def test_orientation_from_angles_when_no_quaternion_is_sent() -> None:
    samples = synthetic_samples(20, orientation=False)
    samples.loc[0, ANGLES] = [179.9, -89.9, -179.9]  # near the ends of the ranges
    out, _ = parse_imu_bin(encode_imu_bin(samples)[0])
    for row in range(20):
        q = out.loc[row, QUAT].to_numpy(float)
        matrix = rotation_matrix(*out.loc[row, ANGLES])
        for axis in np.eye(3):
            np.testing.assert_allclose(rotate(q, axis), matrix @ axis, atol=1e-12)


def test_unknown_types_lon_lat_and_truncation_are_counted() -> None:
    data, _ = encode_imu_bin(synthetic_samples(2))
    extra = packet(0x57, bytes(8)) + packet(0x56, bytes(8)) + packet(0x60, bytes(8))
    stream = b"\x00\x55\x01" + data[:66] + extra + data[66:] + data[:5]
    out, report = parse_imu_bin(stream, start_time_ns=T0)
    assert len(out) == 2 and report.partial_samples == 0
    assert report.packets == 12 + 1 and report.unknown_type == 1  # 0x57 is decoded, 0x56 not
    assert report.skipped_bytes == 3 + 11 + 5  # leading garbage, the 0x60 "packet", the tail
    assert report.bad_checksum == 0
    assert "13 packets" in report.summary()


def test_packet_lookalikes_inside_a_good_packet_are_its_bytes() -> None:
    # A good packet whose payload holds 0x55 0x53 (a bad-checksum lookalike at byte 6) and 0x55
    # 0x52 at byte 8, where the garbage after it completes a lookalike with a valid checksum.
    good = packet(0x51, bytes([1, 2, 3, 0x55, 0x53, 4, 0x55, 0x52]))
    garbage = bytearray(b"\x01\x02\x03\x04\x05\x06\x07\x00")
    garbage[7] = (sum(good[8:11]) + sum(garbage[:7])) & 0xFF
    assert sum(good[8:11] + garbage[:7]) & 0xFF == garbage[7]  # a valid window at byte 8
    stream = good + bytes(garbage) + packet(0x52, bytes(8))
    _, report = parse_imu_bin(stream, start_time_ns=T0, rate_hz=RATE_HZ)
    assert (report.packets, report.bad_checksum, report.skipped_bytes) == (2, 0, 8)
    assert reference_scan(stream) == ([0, 19], 0, 8)


def test_rate_timing_counts_cycles_without_values() -> None:
    samples = synthetic_samples(6)
    data, offsets = encode_imu_bin(samples, chip_time=False)
    cycles = [data[a:b] for a, b in zip(offsets, [*offsets[1:], len(data)])]
    pressure = packet(0x56, bytes(8))
    cycles = [c + pressure for c in cycles]
    cycles[2] = pressure  # every value packet of cycle 2 lost; its pressure packet arrived
    out, report = parse_imu_bin(b"".join(cycles), start_time_ns=T0, rate_hz=RATE_HZ)
    assert report.unknown_type == 6 and len(out) == 5
    assert list(out["t_ns"]) == list(samples["t_ns"].drop(index=2))


def test_errors() -> None:
    with pytest.raises(ImuError, match="no valid WitMotion packet"):
        parse_imu_bin(b"\x55\x51" + bytes(30), start_time_ns=0, rate_hz=RATE_HZ)
    data, _ = encode_imu_bin(synthetic_samples(3), chip_time=False)
    with pytest.raises(ImuError, match="imu_rate_hz"):
        parse_imu_bin(data, start_time_ns=T0)
    with pytest.raises(ImuError, match="start_time_ns"):
        parse_imu_bin(data, rate_hz=RATE_HZ)
    with pytest.raises(ImuError, match="no IMU sample"):
        parse_imu_bin(packet(0x50, bytes(8)) * 3, rate_hz=RATE_HZ, start_time_ns=0)


@pytest.mark.parametrize("text", ["offset,t\n0,1\n5,2\n", "offset,t_ns\n0,1\n",
                                  "offset,t_ns\n0,1\n0,2\n", "offset,t_ns\n0,1\n5,x\n"])
def test_bad_times_csv(tmp_path: Path, text: str) -> None:
    path = tmp_path / "imu.bin.times.csv"
    path.write_text(text)
    with pytest.raises(ImuError, match="times file"):
        read_times_csv(path)


@pytest.mark.parametrize("data, message", [
    (b"", "times file is empty"),
    (b"\xb4\x00\x9f garbage", "times file is not text (byte 0xb4 at offset 0 is not UTF-8)"),
    (b"offset,t_ns\n0,1\n\xff\xfe\n", "times file is not text (byte 0xff at offset 16 is not UTF-8)"),
    (b"offset,t_ns\n0,1\n\n5,2,7\n", "times file has a row that is not two integers 'offset,t_ns' (line 4: '5,2,7')"),
    (b"offset,t_ns\n0,1\n5,\x00\n", "times file has a row that is not two integers 'offset,t_ns' (line 3: '5,\\x00')"),
    (b"offset,t_ns\n0,1\n5,-2\n", "(line 3: '5,-2')"),
    (b"offset,t_ns\n0,1\n5,1_000\n", "(line 3: '5,1_000')"),
    (b"offset,t_ns\n0,1\n5,99999999999999999999\n", "times file has a value beyond int64 (line 3:"),
    (b"offset,t_ns\r\n0,1\r\n\r\n0,2\r\n", "times file offsets do not increase (line 4)"),
    (b"\x00\x01" + bytes(range(32, 127)) * 40, "times file header must be 'offset,t_ns', got '\\x00\\x01"),
])
def test_garbage_times_csv_is_one_line_naming_the_problem(tmp_path: Path, data: bytes, message: str) -> None:
    path = tmp_path / "imu.bin.times.csv"
    path.write_bytes(data)
    with pytest.raises(ImuError) as error:
        read_times_csv(path)
    assert message in str(error.value) and "\n" not in str(error.value) and len(str(error.value)) < 200


def test_random_bytes_as_times_csv_are_an_imu_error(tmp_path: Path) -> None:
    path = tmp_path / "imu.bin.times.csv"
    rng = np.random.default_rng(3)
    for size in (1, 11, 3000):
        path.write_bytes(rng.integers(0, 256, size, dtype=np.uint8).tobytes())
        with pytest.raises(ImuError, match="^times file "):
            read_times_csv(path)


def test_times_csv_blank_lines_and_a_byte_order_mark_are_fine(tmp_path: Path) -> None:
    path = tmp_path / "imu.bin.times.csv"
    path.write_bytes("\ufeffoffset, t_ns\r\n\r\n0,10\r\n 66 , 20 \r\n".encode())
    offsets, t_ns = read_times_csv(path)
    assert list(offsets) == [0, 66] and list(t_ns) == [10, 20] and t_ns.dtype == np.int64


def test_forward_rows_leaves_out_the_fewest_rows() -> None:
    def kept(times):
        return list(np.flatnonzero(forward_rows(np.array(times, dtype=np.int64))))
    assert kept([0, 1, 1, 2]) == [0, 1, 2, 3]  # equal times do not go backwards
    assert kept([0, 1, 3, 2, 4]) == [0, 1, 3, 4]  # swapped: one of the two goes
    assert kept([0, 1, 9, 3, 4, 5]) == [0, 1, 3, 4, 5]  # one time off into the future
    assert kept([0, 1, 2, -5, 4, 5]) == [0, 1, 2, 4, 5]  # ... or into the past
    # the clock stepped back: the rows on the shorter side of the step go
    assert kept([0, 10, 20, 30, 5, 6, 7, 8, 9, 40]) == [0, 4, 5, 6, 7, 8, 9]
    assert kept([]) == [] and kept([5]) == [0]
    rng = np.random.default_rng(0)
    for _ in range(50):
        times = rng.integers(0, 20, rng.integers(2, 30))
        mask = forward_rows(times)
        assert np.all(np.diff(times[mask]) >= 0)
        # no longer non-decreasing subsequence exists (quadratic reference)
        best = [1] * len(times)
        for i in range(len(times)):
            best[i] = 1 + max([best[j] for j in range(i) if times[j] <= times[i]], default=0)
        assert mask.sum() == max(best)


def test_times_csv_going_backwards_leaves_rows_out_and_keeps_byte_order(tmp_path: Path) -> None:
    samples = synthetic_samples(20)
    data, offsets = encode_imu_bin(samples, chip_time=False)
    times = samples.t_ns.to_numpy().copy()
    times[[3, 4]] = times[[4, 3]]  # the recorder logged rows 3 and 4 with each other's time
    path = tmp_path / "imu.bin.times.csv"
    path.write_text("offset,t_ns\n" + "".join(f"{o},{t}\n" for o, t in zip(offsets, times)))
    out, report = parse_imu_bin(data, offset_times=read_times_csv(path))
    assert (report.backward_stamps, report.first_backward) == (1, offsets[3])
    assert out["t_ns"].is_monotonic_increasing
    assert_values_close(out, samples)  # samples in the order of their bytes
    # row 3 left out (row 4 keeps row 3's time): cycle 3 placed between rows 2 and 4, half a period early,
    # cycle 4 a period early, every other time exact
    error = out["t_ns"] - samples["t_ns"]
    assert list(error[3:5]) == [-PERIOD_NS // 2, -PERIOD_NS] and not error.drop(index=[3, 4]).any()
    assert report.summary() == ("100 packets, 0 bad checksum, 0 bytes skipped, 0 of unknown type, 20 samples "
                                "(0 partial), timed by times.csv")
    times = samples.t_ns.to_numpy().copy()
    times[10:] -= 5 * PERIOD_NS  # the host clock stepped back 50 ms at row 10 (back to row 5's time)
    out, report = parse_imu_bin(data, offset_times=(offsets, times))
    assert (report.backward_stamps, report.first_backward) == (4, offsets[6])  # rows 6 to 9 left out
    assert list(out["t_ns"][5:11] - T0) == [50_000_000] * 6
    assert out["t_ns"].is_monotonic_increasing
    assert_values_close(out, samples)
    with pytest.raises(ImuError, match="fewer than two rows"):
        parse_imu_bin(data, offset_times=(offsets[:2], times[:2][::-1]))


# --------------------------------------------------------------------------------------------
# Binary: properties of resynchronisation

# Payload and garbage bytes lean towards 0x55 and packet types, so that lookalike packets inside
# packets and across their borders are common.
BYTE = st.one_of(st.integers(0, 255), st.sampled_from([0x55, *range(0x50, 0x5B)]))
BYTES = st.lists(BYTE, max_size=24).map(bytes)
PAYLOAD = st.lists(BYTE, min_size=8, max_size=8).map(bytes)
PACKET = st.builds(packet, st.integers(0x50, 0x5A), PAYLOAD)


def with_lookalike(at: int, ptype: int, inner_type: int, payload: bytes, filler: bytes) -> bytes:
    """A good packet holding 0x55 ``inner_type`` at byte ``at``, followed by bytes that give that
    lookalike a valid checksum too (only the first start may be taken)."""
    raw = bytearray(packet(ptype, payload))
    raw[at:at + 2] = bytes([0x55, inner_type])
    raw[10] = sum(raw[:10]) & 0xFF
    window = bytes(raw[at:]) + filler[:at - 1]
    return bytes(raw) + filler[:at - 1] + bytes([sum(window) & 0xFF])


LOOKALIKE = st.builds(with_lookalike, st.integers(2, 8), st.integers(0x50, 0x5A),
                      st.integers(0x50, 0x5A), PAYLOAD, PAYLOAD)


@settings(deadline=None)
@given(st.lists(st.one_of(BYTES, PACKET, LOOKALIKE), max_size=30), st.data())
def test_any_bytes_are_accounted_for_like_a_byte_by_byte_reader(chunks: list[bytes], data) -> None:
    stream = bytearray(b"".join(chunks))
    for _ in range(data.draw(st.integers(0, 3))):  # random byte edits
        if stream:
            stream[data.draw(st.integers(0, len(stream) - 1))] = data.draw(st.integers(0, 255))
    stream = bytes(stream)
    good, bad, skipped = reference_scan(stream)
    try:
        _, report = parse_imu_bin(stream, start_time_ns=T0, rate_hz=RATE_HZ)
    except ImuError:
        assert not any(stream[i + 1] in {0x51, 0x52, 0x53, 0x54, 0x59} for i in good)
        return
    assert report.packets + report.unknown_type == len(good)
    assert report.unknown_type == sum(stream[i + 1] not in DECODED_TYPES for i in good)
    assert (report.bad_checksum, report.skipped_bytes) == (bad, skipped)
    assert len(stream) == 11 * len(good) + bad + skipped


CYCLE_TYPES = (0x50, 0x51, 0x52, 0x53, 0x54, 0x56, 0x57, 0x59)
ACTION = st.one_of(st.just(("keep",)), st.just(("keep",)), st.just(("keep",)), st.just(("drop",)),
                   st.tuples(st.just("flip"), st.integers(0, 10), st.integers(1, 255)),
                   st.tuples(st.just("cut"), st.integers(1, 10)))


def decode_values(ptype: int, raw: bytes) -> dict[str, float]:
    """What an intact packet says, decoded here from the protocol."""
    w = np.frombuffer(raw[2:10], dtype="<i2").astype(float)
    if ptype == 0x51:
        return {**dict(zip(ACCEL, w[:3] / 32768 * 16 * G)), "temperature_c": w[3] / 100}
    if ptype == 0x52:
        return dict(zip(GYRO, np.deg2rad(w[:3] / 32768 * 2000)))
    if ptype == 0x53:
        return dict(zip(ANGLES, w[:3] / 32768 * 180))
    if ptype == 0x54:
        return dict(zip(MAG, w[:3]))
    if ptype == 0x59:
        return dict(zip(["orientation_w", "orientation_x", "orientation_y", "orientation_z"],
                        w / 32768))
    return {}


GROUPS = {0x51: [*ACCEL, "temperature_c"], 0x52: GYRO, 0x53: ANGLES, 0x54: MAG, 0x59: QUAT}


@settings(deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(st.lists(st.tuples(st.sampled_from(CYCLE_TYPES), PAYLOAD, ACTION, BYTES), min_size=1,
                max_size=40),
       st.integers(0, 20))
def test_values_come_only_from_intact_packets(plan, tail_cut: int) -> None:
    """A stream of packets, some dropped, corrupted or cut, with garbage between them: every value
    out is one of an intact packet, and every intact packet's values come out."""
    stream, intact = b"", []
    for ptype, payload, action, garbage in plan:
        raw = packet(ptype, payload)
        if action[0] == "flip":
            raw = raw[:action[1]] + bytes([raw[action[1]] ^ action[2]]) + raw[action[1] + 1:]
        elif action[0] == "cut":
            raw = raw[:action[1]]
        elif action[0] == "keep":
            intact.append((len(stream), raw))
        if action[0] != "drop":
            stream += raw
        stream += garbage
    stream = stream[:max(0, len(stream) - tail_cut)]
    intact = [(at, raw) for at, raw in intact if at + 11 <= len(stream)]
    starts = {at for at, _ in intact}
    # Exclude chance collisions: a window that is not an intact packet yet passes the 8-bit
    # checksum is indistinguishable from a packet for any reader.
    assume(not any(stream[i] == 0x55 and 0x50 <= stream[i + 1] <= 0x5A
                   and sum(stream[i:i + 10]) & 0xFF == stream[i + 10]
                   for i in range(len(stream) - 10) if i not in starts))

    try:
        out, report = parse_imu_bin(stream, offset_times=(np.array([0, 1]), np.array([T0, T0 + 1])))
    except ImuError:
        assert not any(raw[1] in GROUPS for _, raw in intact)
        return
    assert report.packets + report.unknown_type == len(intact)
    for ptype, columns in GROUPS.items():
        expected = Counter(tuple(round(decode_values(ptype, raw)[c], 9) for c in columns)
                           for _, raw in intact if raw[1] == ptype)
        got = out[columns].dropna()
        if ptype == 0x59:  # a sample without a quaternion has it from its angles
            angles = out.loc[got.index, ANGLES].to_numpy()
            from_angles = [not np.isnan(a).any() and same_rotation(euler_quaternion(*a), q, 1e-12)
                           for a, q in zip(angles, got.to_numpy())]
            got = got[~np.array(from_angles, dtype=bool)]
        assert Counter(map(tuple, got.round(9).to_numpy())) == expected, hex(ptype)


# --------------------------------------------------------------------------------------------
# Text: the vendor SDK's real recordings


def real_file(name: str) -> Path:
    path = REAL_WITMOTION / name
    if not path.is_file():
        pytest.skip(f"real WitMotion recordings not found at {REAL_WITMOTION} "
                    "(set TACTILE_DATA_REAL to the shared/real folder)")
    return path


def sdk_rows(path: Path) -> list[list[str]]:
    lines = path.read_bytes().decode("gbk").replace("\r", "").split("\n")
    return [line.split("\t") for line in lines[1:] if line.strip()]


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_real_sdk_recordings(name: str) -> None:
    path = real_file(name)
    rows_per_reading, has_quaternion = REAL_FILES[name]
    rows = sdk_rows(path)
    # A reading starts where its stamp or its 0x51-0x54 fields (columns 0-13) change.
    readings = 1 + sum(a[:14] != b[:14] for a, b in zip(rows, rows[1:]))
    out, report = parse_imu_text(path, start_time_ns=T0, rate_hz=RATE_HZ)

    assert (report.rows, report.bad_rows, report.samples) == (len(rows), 0, readings)
    assert report.duplicate_rows == len(rows) - readings
    assert abs(len(rows) / readings - rows_per_reading) < 0.05
    assert list(out.columns) == list(COLUMNS) and out.notna().all().all()
    assert out["t_ns"].iloc[0] == T0 and out["t_ns"].is_monotonic_increasing
    norm = np.linalg.norm(out[ACCEL].to_numpy(), axis=1)
    assert abs(np.median(norm) - G) < 0.5  # at rest: gravity
    assert np.allclose(np.linalg.norm(out[QUAT].to_numpy(), axis=1), 1, atol=1e-3)
    # The device's own quaternion and its Euler angles agree under Rz(yaw)·Ry(pitch)·Rx(roll);
    # without a quaternion, orientation is that of the angles.
    for row in range(0, len(out), 7):
        assert same_rotation(out.loc[row, QUAT].to_numpy(float),
                             euler_quaternion(*out.loc[row, ANGLES]),
                             tol=1e-3 if has_quaternion else 1e-12)
    quaternion_cells = [r[18:22] for r in rows]
    assert has_quaternion == all(c != "None" for q in quaternion_cells for c in q)
    if report.timing == "rate":
        assert (np.diff(out["t_ns"]) == PERIOD_NS).all()


def test_real_recording_with_chip_times() -> None:
    path = real_file("20220705190138.txt")
    stamps = list(dict.fromkeys(r[0].strip() for r in sdk_rows(path)))
    out, report = parse_imu_text(path)
    assert report.timing == "chip time" and len(out) == len(stamps) == 178
    first = np.datetime64("2022-07-05T11:58:22.115", "ns").astype(np.int64)
    assert out["t_ns"].iloc[0] == first
    # The SDK writes milliseconds unpadded: "11:58:23.30" is 23.030 s, between .920 and .145.
    assert "2022-7-5 11:58:23.30" in stamps
    steps = np.diff(out["t_ns"]) / 1e6
    assert steps.min() >= 80 and steps.max() <= 140  # ~115 ms per reading, never backwards
    shifted, _ = parse_imu_text(path, start_time_ns=T0 + 1)
    assert (shifted["t_ns"] - out["t_ns"] == T0 + 1 - first).all()


# --------------------------------------------------------------------------------------------
# Text: other exports (synthetic)

PC_HEADER = ("Time\tDevice name\tChip Time()\tAcceleration X(g)\tAcceleration Y(g)\t"
             "Acceleration Z(g)\tAngular velocity X(°/s)\tAngular velocity Y(°/s)\t"
             "Angular velocity Z(°/s)\tAngle X(°)\tAngle Y(°)\tAngle Z(°)\t"
             "Magnetic field X(uT)\tMagnetic field Y(uT)\tMagnetic field Z(uT)\tTemperature(℃)\t"
             "Quaternions 0()\tQuaternions 1()\tQuaternions 2()\tQuaternions 3()\tVersion()")


def write(tmp_path: Path, text: str, encoding: str = "utf-8") -> Path:
    path = tmp_path / "imu.txt"
    path.write_bytes(text.encode(encoding))
    return path


def test_pc_software_export(tmp_path: Path) -> None:
    q = np.array([0.5, 0.5, -0.5, 0.5])  # w, x, y, z
    rows = [f"12:00:00.{i:03d}\tWT901(aa:bb)\t2024-1-5 9:8:7:{115 + 10 * i}\t0.1\t0.2\t1.0\t"
            f"90\t0\t-45.5\t1.5\t-2.5\t{i}\t10\t20\t30\t25.5\t"
            + "\t".join(map(str, q)) + "\t5100" for i in range(3)]
    path = write(tmp_path, PC_HEADER + "\r\n" + "\r\n".join(rows) + "\r\n", encoding="gbk")
    out, report = parse_imu_text(path)
    assert (report.timing, report.samples, report.bad_rows) == ("chip time", 3, 0)
    first = np.datetime64("2024-01-05T09:08:07.115", "ns").astype(np.int64)
    assert list(out["t_ns"]) == [first, first + 10_000_000, first + 20_000_000]
    np.testing.assert_allclose(out.loc[0, ACCEL], np.array([0.1, 0.2, 1.0]) * G)
    np.testing.assert_allclose(out.loc[0, GYRO], np.deg2rad([90, 0, -45.5]))
    np.testing.assert_allclose(out.loc[2, ANGLES], [1.5, -2.5, 2])
    np.testing.assert_allclose(out.loc[0, [*MAG, "temperature_c"]], [10, 20, 30, 25.5])
    np.testing.assert_allclose(out.loc[0, QUAT], [q[1], q[2], q[3], q[0]])
    # Without chip times, the host's Time column times the rows.
    rows = [r.replace(r.split("\t")[2], "None") for r in rows]
    out, report = parse_imu_text(write(tmp_path, PC_HEADER + "\n" + "\n".join(rows)))
    first = np.datetime64("1970-01-01T12:00:00", "ns").astype(np.int64)
    assert report.timing == "host time" and list(out["t_ns"]) == [first, first + 1_000_000,
                                                                  first + 2_000_000]


def test_preamble_and_seconds_since_start(tmp_path: Path) -> None:
    text = ("% Column 1: Chip Time, seconds since the start\n"
            "Chip Time(s),Acceleration X(g),Acceleration Y(g),Acceleration Z(g)\n"
            "0.000,0,0,1\n0.015,0,0,1.01\n0.030,0,0,1.02\n")
    out, report = parse_imu_text(write(tmp_path, text), start_time_ns=T0)
    assert report.timing == "chip time" and report.samples == 3
    assert list(out["t_ns"]) == [T0, T0 + 15_000_000, T0 + 30_000_000]


def test_semicolons_decimal_commas_and_q0_first(tmp_path: Path) -> None:
    header = ("ChipTime;AccX(g);AccY(g);AccZ(g);AsX(°/s);AsY(°/s);AsZ(°/s);HX;HY;HZ;"
              "Q0();Q1();Q2();Q3()")
    rows = ["2022-07-05 11:58:22.115 ; 0,1577 ;-0,4883;0,8765;1,5;0;0;-333;78;-97;1;0;0;0 ",
            "2022-07-05 11:58:22.125;0,1577;-0,4883;0,8765;1,5;0;0;-333;78;-97;0,7071;0,7071;0;0"]
    out, report = parse_imu_text(write(tmp_path, "\n".join([header, *rows])), start_time_ns=0)
    assert report.samples == 2 and list(out["t_ns"]) == [0, 10_000_000]
    np.testing.assert_allclose(out.loc[0, ACCEL], np.array([0.1577, -0.4883, 0.8765]) * G)
    np.testing.assert_allclose(out.loc[0, GYRO], [np.deg2rad(1.5), 0, 0])
    np.testing.assert_allclose(out.loc[1, QUAT], [0.7071, 0, 0, 0.7071])
    assert out[ANGLES].isna().all().all()  # not in the file: NaN, never invented


def test_time_only_stamps_take_the_start_date_and_roll_over_midnight(tmp_path: Path) -> None:
    text = "time,ax,ay,az\n23:59:59.990,0,0,1\n23:59:59.995,0,0,1.1\n0:00:00.000,0,0,1.2\n"
    path = write(tmp_path, text)
    out, report = parse_imu_text(path)
    midnight = 86_400 * 10**9
    assert report.timing == "host time"
    assert list(out["t_ns"]) == [midnight - 10_000_000, midnight - 5_000_000, midnight]
    day = np.datetime64("2022-07-05", "ns").astype(np.int64)
    out, _ = parse_imu_text(path, start_time_ns=day + 123)
    assert list(out["t_ns"]) == [day + 123, day + 123 + 5_000_000, day + 123 + 10_000_000]


def test_bad_rows_are_skipped_whole(tmp_path: Path) -> None:
    text = ("AccX(g)\tAccY(g)\tAccZ(g)\tAngleX(°)\tAngleY(°)\tAngleZ(°)\n"
            " 0.1\t0.2\t1.0\t1\t2\t3\n"
            " 0.1\t0.2\t1.0\t1\t2\t3\n"  # a repeat: the same reading
            " 7.7\t7.7\tgarbage\t1\t2\t3\n"
            " 8.8\t8.8\n"
            " 9.9\t9.9\t1.0\t1\t2\t3\t4\n"
            " None\tNone\tNone\tNone\tNone\tNone\n"
            " 0.1\t0.2\t1.1\t1\t2\t3\t\n")  # a trailing tab is not an extra field
    out, report = parse_imu_text(write(tmp_path, text), start_time_ns=0, rate_hz=10)
    assert (report.rows, report.bad_rows, report.duplicate_rows, report.samples) == (7, 4, 1, 2)
    assert not out[ACCEL].isin([7.7 * G, 8.8 * G, 9.9 * G]).any().any()
    assert list(out["t_ns"]) == [0, 100_000_000]
    assert "4 bad" in report.summary()


STAMP_FIELD = st.sampled_from([" None", " None", " 2022-7-5 1:2:3.4", " 2022-7-5 1:2:3.50",
                               "1:2:3:45", "25:0:0", "x", ""])
VALUE_FIELD = st.sampled_from(["0.5", "-1.25", "1,5", " 3", "2", "7", "0.5", "None", "", "x", "°",
                               "\x00"])
ROW = st.builds(lambda stamp, values: "\t".join([stamp, *values]), STAMP_FIELD,
                st.lists(VALUE_FIELD, min_size=4, max_size=4)
                | st.lists(VALUE_FIELD, min_size=3, max_size=5))
TEXT_BODY = st.lists(st.tuples(ROW, st.sampled_from(["\r\r\n", "\n", "\r\n"])), max_size=20)


@settings(deadline=None)
@given(TEXT_BODY.map(lambda rows: "".join(row + end for row, end in rows)))
def test_any_text_body_parses_or_raises_imu_error(body: str) -> None:
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "imu.txt"
        path.write_bytes(("Chiptime\tax(g)\tay(g)\taz(g)\tAngleX(°)\n" + body).encode("gbk"))
        try:
            out, report = parse_imu_text(path, start_time_ns=T0, rate_hz=RATE_HZ)
        except ImuError:
            return
    assert report.rows == report.samples + report.duplicate_rows + report.bad_rows + report.outlier_stamps
    assert list(out.columns) == list(COLUMNS) and out["t_ns"].is_monotonic_increasing


def test_text_errors(tmp_path: Path) -> None:
    with pytest.raises(ImuError, match="'Foo', 'Bar"):
        parse_imu_text(write(tmp_path, "Foo,Bar(x)\n1,2\n"))
    path = write(tmp_path, "AngleX,AngleY,AngleZ\n1,2,3\n")
    with pytest.raises(ImuError, match="no time stamps in the file and no imu_rate_hz"):
        parse_imu_text(path, start_time_ns=0)
    with pytest.raises(ImuError, match="start_time_ns"):
        parse_imu_text(path, rate_hz=10)
    with pytest.raises(ImuError, match="no usable IMU row"):
        parse_imu_text(write(tmp_path, "ax,ay,az\nx,y,z\n"), start_time_ns=0, rate_hz=10)


@pytest.mark.parametrize("column, scale", [("t_ns", 1), ("t_s", 1e-9)])
def test_text_with_host_clock_column_keeps_its_times(tmp_path, column, scale):
    t = 1_700_000_000_000_000_000 + np.arange(5) * 7_000_000
    rows = "\n".join(f"{(ti * scale) if scale != 1 else ti},0.0,0.0,1.0" for ti in t)
    path = tmp_path / "imu.csv"
    path.write_text(f"{column},AccX(g),AccY(g),AccZ(g)\n{rows}\n")
    df, report = parse_imu_text(path, start_time_ns=5, rate_hz=100.0)
    assert report.timing == column
    tolerance = 0 if scale == 1 else 1000  # float seconds hold ~0.25 us at this epoch
    assert np.all(np.abs(df["t_ns"].to_numpy() - t) <= tolerance)


def test_text_rows_with_outlying_stamps_are_dropped(tmp_path):
    t = 1_700_000_000_000_000_000 + np.arange(6) * 10_000_000
    t[2] -= 10**15
    path = tmp_path / "imu.csv"
    path.write_text("t_ns,AccX(g),AccY(g),AccZ(g)\n" + "".join(f"{ti},0,0,{k}\n" for k, ti in enumerate(t)))
    df, report = parse_imu_text(path)
    assert list(df["t_ns"]) == list(np.delete(t, 2))
    assert list(df["linear_acceleration_z"] / G) == [0, 1, 3, 4, 5]
    assert (report.samples, report.outlier_stamps, report.duplicate_rows) == (5, 1, 0)


def test_text_stamps_going_backwards_are_sorted_and_counted(tmp_path):
    t = 1_700_000_000_000_000_000 + np.arange(6) * 10_000_000
    t[[2, 3]] = t[[3, 2]]
    path = tmp_path / "imu.csv"
    path.write_text("t_ns,AccX(g),AccY(g),AccZ(g)\n" + "".join(f"{ti},0,0,{k}\n" for k, ti in enumerate(t)))
    df, report = parse_imu_text(path)
    assert list(df["t_ns"]) == sorted(t) and list(df["linear_acceleration_z"] / G) == [0, 1, 3, 2, 4, 5]
    assert report.backward_stamps == 1 and report.samples == 6


@pytest.mark.parametrize("seed", range(4))
def test_random_bytes_as_a_text_export(tmp_path, seed):
    data = np.random.default_rng(seed).integers(0, 256, 3000, dtype=np.uint8).tobytes()
    with pytest.raises(ImuError) as error:
        parse_imu_text(write_bytes(tmp_path, data), start_time_ns=T0, rate_hz=RATE_HZ)
    message = str(error.value)
    assert message.startswith("not a text export (binary data: ") and "\n" not in message and len(message) < 200


def write_bytes(tmp_path: Path, data: bytes) -> Path:
    path = tmp_path / "imu.txt"
    path.write_bytes(data)
    return path


def test_a_long_unknown_header_is_shown_clipped(tmp_path):
    header = "\t".join(f"Column number {k} of a very wide table" for k in range(40))
    with pytest.raises(ImuError) as error:
        parse_imu_text(write(tmp_path, header + "\n1\t2\n"))
    message = str(error.value)
    assert message.startswith("unknown IMU text header: no acceleration, gyro or angle column in "
                              "'Column number 0 of a ...', ") and message.endswith(" and 32 more")
    assert len(message) < 400


@pytest.mark.parametrize("column, value", [("t_ns", "99999999999999999999999"), ("t_ns", "-9223372036854775809"),
                                           ("t_s", "1e30"), ("t_s", "inf"), ("Chip Time(s)", "1e300")])
def test_text_stamps_beyond_int64_are_bad_rows(tmp_path, column, value):
    good = ["1,0,0,1", "2,0,0,1"] if column == "t_ns" else ["0.001,0,0,1", "0.002,0,0,1"]
    path = write(tmp_path, f"{column},AccX(g),AccY(g),AccZ(g)\n{good[0]}\n{value},0,0,1\n{good[1]}\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no numpy cast warning
        df, report = parse_imu_text(path, start_time_ns=0)
    assert (report.samples, report.bad_rows) == (2, 1)


@pytest.mark.parametrize("name", sorted(REAL_FILES))
def test_truncated_or_damaged_real_recordings_parse_or_raise_imu_error(tmp_path, name):
    data = real_file(name).read_bytes()
    rng = np.random.default_rng(len(name))
    for cut in (0, 1, 40, len(data) // 3, len(data) - 7):
        damaged = bytearray(data[:cut])
        for at in rng.integers(0, max(cut, 1), min(cut, 20)):
            damaged[at] = int(rng.integers(0, 256))
        try:
            df, report = parse_imu_text(write_bytes(tmp_path, bytes(damaged)), start_time_ns=T0, rate_hz=RATE_HZ)
        except ImuError as error:
            assert "\n" not in str(error) and len(str(error)) < 400
            continue
        assert df["t_ns"].is_monotonic_increasing and report.samples == len(df)


def test_text_stamps_too_far_apart_for_start_time_ns(tmp_path):
    path = write(tmp_path, "time,ax,ay,az\n0.0,0,0,1\n9.2e9,0,0,1\n")
    with pytest.raises(ImuError, match="beyond int64 ns"):
        parse_imu_text(path, start_time_ns=2**62)
    with pytest.raises(ImuError, match="beyond int64 ns"):
        parse_imu_text(write(tmp_path, "ax,ay,az\n0,0,1\n0,0,2\n"), start_time_ns=2**63 - 2, rate_hz=1e-3)
