"""The schema data of both episode formats, no code: ``msg/<package>/msg/<Type>.msg`` are our own
ROS 2 message types (loaded by :mod:`tactile_data.ros.typestore`), ``tables/<name>.json`` the
Parquet table layouts (loaded by :mod:`tactile_data.formats.tables`)."""
