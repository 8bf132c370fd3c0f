"""What both WitMotion parsers return: the sample table, the report, the error.

One row per update cycle (sample) with :data:`~.witmotion_packets.COLUMNS`: SI units, Euler angles
and magnetometer counts as recorded, NaN where the device did not send a value.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from tactile_data.converters.witmotion_packets import ANGLES, ORIENTATION, VALUE_COLUMNS

__all__ = ["INT64_MAX", "ImuError", "ImuReport", "clipped", "rate_times", "sample_table"]

INT64_MAX = 2**63 - 1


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
    :func:`~.witmotion_binary.forward_rows`; ``first_backward`` is the byte offset of the first), so that the samples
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


def clipped(text: str, limit: int = 40) -> str:
    """A piece of an input as an error shows it: quoted, escaped, at most ``limit`` characters."""
    return repr(text if len(text) <= limit else text[:limit - 3] + "...")


def _euler_to_quaternion(angles_deg: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions x, y, z, w from (n, 3) roll, pitch, yaw in degrees (q = Rz·Ry·Rx)."""
    half = np.deg2rad(angles_deg) / 2
    cr, cp, cy = np.cos(half).T
    sr, sp, sy = np.sin(half).T
    return np.column_stack([sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy,
                            cr * cp * sy - sr * sp * cy,
                            cr * cp * cy + sr * sp * sy])


def sample_table(t_ns: np.ndarray, values: dict[str, np.ndarray], n: int) -> pd.DataFrame:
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


def rate_times(count: int, start_time_ns: int | None, rate_hz: float | None) -> np.ndarray:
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
