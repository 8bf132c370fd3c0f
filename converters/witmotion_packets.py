"""WitMotion's serial protocol (BWT901CL / JY901 family): packet layout, scales, the encoder.

What the parsers (:mod:`.witmotion_binary`, :mod:`.witmotion_text`) and the synthesiser
(:mod:`tactile_data.synth.exo`) share. A packet is 11 bytes: 0x55, its type, 8 payload bytes and
a checksum (the sum of the first 10 bytes, modulo 256). The columns are those of the Parquet
``imu`` table (``schemas/tables/imu.json``) minus ``episode_id``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from tactile_data.units import STANDARD_GRAVITY

__all__ = [
    "ACCEL", "ACCEL_SCALE", "ANGLE", "ANGLES", "ANGLE_SCALE", "ANGULAR_VELOCITY", "COLUMNS", "DECODED_TYPES", "GYRO",
    "GYRO_SCALE", "HEADER", "KNOWN_TYPES", "LINEAR_ACCELERATION", "LONLAT", "MAG", "MAGNETIC", "ORIENTATION",
    "PACKET_SIZE", "QUAT", "QUAT_SCALE", "TEMPERATURE", "TEMP_SCALE", "TIME", "VALUE_COLUMNS", "VALUE_PACKETS",
    "VALUE_TYPES", "G", "checksum_ok", "encode_imu_bin",
]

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


def checksum_ok(data: bytes, start: int) -> bool:
    """Whether the 11 bytes of ``data`` from ``start`` end in their checksum (False when cut short)."""
    end = start + PACKET_SIZE
    return end <= len(data) and (sum(data[start:end - 1]) & 0xFF) == data[end - 1]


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
