"""WitMotion IMUs (BWT901CL / JY901 family): raw serial bytes and the vendor's text exports.

Both parsers return one row per update cycle (sample) with the columns of the Parquet ``imu``
table (``schemas/tables/imu.json``) minus ``episode_id``: SI units, Euler angles and magnetometer
counts as recorded, NaN where the device did not send a value.

The pieces, one job each: :mod:`.witmotion_packets` (the serial protocol's constants and the
encoder, shared with the synthesiser), :mod:`.witmotion_samples` (the sample table, the report and
the error both parsers return), :mod:`.witmotion_binary` (raw bytes and their times.csv) and
:mod:`.witmotion_text` (text exports). This module is their public face.
"""

from __future__ import annotations

from tactile_data.converters.witmotion_binary import forward_rows, parse_imu_bin, read_times_csv
from tactile_data.converters.witmotion_packets import COLUMNS, encode_imu_bin
from tactile_data.converters.witmotion_samples import ImuError, ImuReport
from tactile_data.converters.witmotion_text import parse_imu_text

__all__ = ["COLUMNS", "ImuError", "ImuReport", "encode_imu_bin", "forward_rows", "parse_imu_bin", "parse_imu_text",
           "read_times_csv"]
