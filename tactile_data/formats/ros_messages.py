"""Streams as ROS 2 messages: the one mapping between DataFrame rows and MCAP topics.

Each stream kind has a topic, a message type, a function from a DataFrame to messages and one
back. Absent IMU values follow the ``sensor_msgs/Imu`` convention (covariance[0] = -1, "not
provided") and come back as NaN.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd

from tactile_data.episode import Episode, Frame
from tactile_data.formats.cdr_bulk import joint_state_template, taxel_array_template
from tactile_data.schemas import typestore

__all__ = [
    "EPISODE_INFO",
    "LONG_STREAMS",
    "PHASES",
    "STREAM_TOPICS",
    "Message",
    "episode_info_message",
    "frame_message",
    "frames_from_messages",
    "phase_messages",
    "sample_starts",
    "stream_from_messages",
    "stream_messages",
    "stream_of_topic",
    "time_of",
]

# (topic, type) of every stream kind; tactip_<k> streams go to /tactip_<k>/image.
IMU = ("/imu", "sensor_msgs/msg/Imu")
IMU_AUX = ("/imu/aux", "tactile_msgs/msg/ImuAux")
DISPLACEMENT = ("/displacement", "sensor_msgs/msg/JointState")
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
PHASES = ("/phases", "tactile_msgs/msg/GraspPhase")
EPISODE_INFO = ("/episode_info", "tactile_msgs/msg/EpisodeInfo")
JOINTS = ("/joint_states", "sensor_msgs/msg/JointState")
TAXELS = ("/taxels", "tactile_msgs/msg/TaxelArray")
STREAM_TOPICS = {"imu": [IMU, IMU_AUX], "displacement": [DISPLACEMENT], "joints": [JOINTS], "taxels": [TAXELS]}
# Long-form streams: several rows (joints, pads) per sample, one message per sample.
LONG_STREAMS = {"joints": "joint", "taxels": "pad"}

GRIPPER_JOINT = "gripper_opening"
XYZ = ("x", "y", "z")

Message = tuple[int, str, str, Any]  # (t_ns, topic, typename, message object or its CDR bytes)


def _types() -> dict[str, Any]:
    return typestore().types


def time_of(t_ns: int) -> Any:
    """Returns a ``builtin_interfaces/Time`` for ns since the epoch."""
    sec, nanosec = divmod(int(t_ns), 1_000_000_000)
    return _types()["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)


def ns_of(stamp: Any) -> int:
    """Returns ns since the epoch of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _header(t_ns: int, frame_id: str) -> Any:
    return _types()["std_msgs/msg/Header"](stamp=time_of(t_ns), frame_id=frame_id)


def stream_of_topic(topic: str) -> str | None:
    """Returns the stream name that a topic belongs to (``None`` for episode-level topics)."""
    if topic in (PHASES[0], EPISODE_INFO[0]):
        return None
    return next((s for s, topics in STREAM_TOPICS.items() if topic in (t for t, _ in topics)),
                topic.strip("/").split("/")[0])


def sample_starts(t_ns: np.ndarray) -> np.ndarray:
    """First row of each run of equal time stamps in a long-form stream sorted by time: one per
    sample."""
    return np.flatnonzero(np.diff(t_ns, prepend=t_ns[:1] - 1))


def _slices(starts: np.ndarray, rows: int) -> list[slice]:
    return [slice(int(a), int(b)) for a, b in zip(starts, [*starts[1:], rows])]


# --- IMU -------------------------------------------------------------------------------------

def _vector_or_absent(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A vector that was not received at all is zeros with covariance[0] = -1 ("not provided");
    single missing components stay NaN."""
    covariance = np.zeros(9)
    if np.isnan(values).all():
        covariance[0] = -1.0
        values = np.zeros_like(values)
    return values, covariance


def _imu_messages(df: pd.DataFrame) -> Iterator[Message]:
    types = _types()
    quaternion, vector3 = types["geometry_msgs/msg/Quaternion"], types["geometry_msgs/msg/Vector3"]
    imu, aux = types[IMU[1]], types[IMU_AUX[1]]
    def columns(names: list[str]) -> np.ndarray:
        return np.ascontiguousarray(df[names].to_numpy(float))  # rows become CDR float64 arrays

    orientation = columns([f"orientation_{a}" for a in "xyzw"])
    gyro = columns([f"angular_velocity_{a}" for a in XYZ])
    accel = columns([f"linear_acceleration_{a}" for a in XYZ])
    angle = columns([f"angle_{a}_deg" for a in XYZ])
    magnetic = columns([f"magnetic_{a}" for a in XYZ])
    temperature = df["temperature_c"].to_numpy(float)
    for i, t in enumerate(df["t_ns"].to_numpy(np.int64)):
        q, q_cov = _vector_or_absent(orientation[i])
        w, w_cov = _vector_or_absent(gyro[i])
        a, a_cov = _vector_or_absent(accel[i])
        header = _header(t, "imu")
        yield int(t), *IMU, imu(
            header=header,
            orientation=quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            orientation_covariance=q_cov,
            angular_velocity=vector3(x=w[0], y=w[1], z=w[2]),
            angular_velocity_covariance=w_cov,
            linear_acceleration=vector3(x=a[0], y=a[1], z=a[2]),
            linear_acceleration_covariance=a_cov,
        )
        yield int(t), *IMU_AUX, aux(
            header=header, angle_deg=angle[i], magnetic_counts=magnetic[i], temperature_c=temperature[i]
        )


def _imu_from_messages(messages: dict[str, list[Any]]) -> pd.DataFrame:
    rows: list[dict[str, float]] = []
    imu, aux = messages.get(IMU[0], []), messages.get(IMU_AUX[0], [])
    for msg in imu:  # /imu and /imu/aux carry one message per sample each, in the same order
        row: dict[str, float] = {"t_ns": ns_of(msg.header.stamp)}
        for prefix, vec, cov, axes in (
            ("orientation", msg.orientation, msg.orientation_covariance, "xyzw"),
            ("angular_velocity", msg.angular_velocity, msg.angular_velocity_covariance, XYZ),
            ("linear_acceleration", msg.linear_acceleration, msg.linear_acceleration_covariance, XYZ),
        ):
            absent = cov[0] == -1.0
            for axis in axes:
                row[f"{prefix}_{axis}"] = np.nan if absent else float(getattr(vec, axis))
        rows.append(row)
    if len(aux) != len(rows):
        raise ValueError(f"{IMU_AUX[0]} has {len(aux)} messages for {len(rows)} on {IMU[0]}")
    for row, msg in zip(rows, aux):
        for i, axis in enumerate(XYZ):
            row[f"angle_{axis}_deg"] = float(msg.angle_deg[i])
            row[f"magnetic_{axis}"] = float(msg.magnetic_counts[i])
        row["temperature_c"] = float(msg.temperature_c)
    df = pd.DataFrame(rows)
    df["t_ns"] = df["t_ns"].astype(np.int64)
    return df


# --- displacement ----------------------------------------------------------------------------

def _displacement_messages(df: pd.DataFrame) -> Iterator[Message]:
    joint_state = _types()[DISPLACEMENT[1]]
    empty = np.zeros(0)
    for t, opening in zip(df["t_ns"].to_numpy(np.int64), df[GRIPPER_JOINT].to_numpy(float)):
        yield int(t), *DISPLACEMENT, joint_state(
            header=_header(t, "gripper"), name=[GRIPPER_JOINT], position=np.array([opening]),
            velocity=empty, effort=empty,
        )


def _displacement_from_messages(messages: dict[str, list[Any]]) -> pd.DataFrame:
    msgs = messages.get(DISPLACEMENT[0], [])
    return pd.DataFrame({
        "t_ns": np.array([ns_of(m.header.stamp) for m in msgs], np.int64),
        GRIPPER_JOINT: np.array([m.position[m.name.index(GRIPPER_JOINT)] for m in msgs], float),
    })


# --- joints and taxels (long form) ----------------------------------------------------------

def _layout(starts: np.ndarray, keys: list[np.ndarray]) -> np.ndarray | None:
    """The rows of ``keys`` (one column each) of every sample of a long-form stream when every
    sample has the same ones (one layout: serialised in bulk), else ``None``."""
    rows = len(keys[0])
    width = int(np.diff(starts[:2], append=rows)[0]) if len(starts) else 0
    if not len(starts) or width * len(starts) != rows or np.any(starts != np.arange(len(starts)) * width):
        return None
    blocks = [np.asarray(key).reshape(len(starts), width) for key in keys]
    if not all((block == block[0]).all() for block in blocks):
        return None
    return np.stack([block[0] for block in blocks], axis=1).astype(object)


def _joint_messages(df: pd.DataFrame) -> Iterator[Message]:
    t = df["t_ns"].to_numpy(np.int64)
    values = {c: np.ascontiguousarray(df[c].to_numpy(float)) for c in ("position", "velocity", "effort")}
    starts = sample_starts(t)
    names = df["joint"].to_numpy(object)
    layout = _layout(starts, [names])
    if layout is not None:
        template = joint_state_template("hand", [str(name) for name in layout[:, 0]])
        data = template.fill(t[starts], {c: v.reshape(len(starts), -1) for c, v in values.items()})
        yield from ((ts, *JOINTS, raw) for ts, raw in zip(t[starts].tolist(), data))
        return
    joint_state = _types()[JOINTS[1]]
    for rows in _slices(starts, len(t)):
        yield int(t[rows.start]), *JOINTS, joint_state(
            header=_header(t[rows.start], "hand"), name=list(names[rows]), **{c: v[rows] for c, v in values.items()}
        )


def _joints_from_messages(messages: dict[str, list[Any]]) -> pd.DataFrame:
    msgs = messages.get(JOINTS[0], [])
    counts = [len(m.name) for m in msgs]

    def column(field: str) -> np.ndarray:  # JointState may leave velocity or effort empty
        return np.concatenate([getattr(m, field) if len(getattr(m, field)) == n else np.full(n, np.nan)
                               for m, n in zip(msgs, counts)]) if msgs else np.zeros(0)

    return pd.DataFrame({
        "t_ns": np.repeat(np.array([ns_of(m.header.stamp) for m in msgs], np.int64), counts),
        "joint": [name for m in msgs for name in m.name],
        "position": column("position"), "velocity": column("velocity"), "effort": column("effort"),
    })


def _taxel_messages(df: pd.DataFrame) -> Iterator[Message]:
    t = df["t_ns"].to_numpy(np.int64)
    values = df["values"].tolist()
    counts = np.fromiter(map(len, values), np.int64, len(values))
    starts = sample_starts(t)
    names, rows_, cols_ = (df[c].to_numpy() for c in ("pad", "rows", "cols"))
    layout = _layout(starts, [names, rows_, cols_, counts])
    if layout is not None:
        template = taxel_array_template("hand", [(str(n), int(r), int(c), int(k)) for n, r, c, k in layout])
        flat = np.concatenate(values).reshape(len(starts), -1) if len(values) else np.zeros((0, 0))
        ends = np.cumsum(layout[:, 3].astype(np.int64))
        arrays = {f"values{k}": flat[:, end - count:end] for k, (count, end) in enumerate(zip(layout[:, 3], ends))}
        yield from ((ts, *TAXELS, raw) for ts, raw in zip(t[starts].tolist(), template.fill(t[starts], arrays)))
        return
    types = _types()
    array, pad = types[TAXELS[1]], types["tactile_msgs/msg/TaxelPad"]
    for rows in _slices(starts, len(t)):
        pads = [pad(name=names[i], rows=int(rows_[i]), cols=int(cols_[i]), values=np.asarray(values[i], np.float32))
                for i in range(rows.start, rows.stop)]
        yield int(t[rows.start]), *TAXELS, array(header=_header(t[rows.start], "hand"), pads=pads)


def _taxels_from_messages(messages: dict[str, list[Any]]) -> pd.DataFrame:
    msgs = messages.get(TAXELS[0], [])
    rows = [(ns_of(m.header.stamp), p.name, int(p.rows), int(p.cols), np.asarray(p.values, np.float32))
            for m in msgs for p in m.pads]
    df = pd.DataFrame(rows, columns=["t_ns", "pad", "rows", "cols", "values"])
    df["t_ns"] = df["t_ns"].astype(np.int64)
    return df


_TO_MESSAGES = {"imu": _imu_messages, "displacement": _displacement_messages, "joints": _joint_messages,
                "taxels": _taxel_messages}
_FROM_MESSAGES = {"imu": _imu_from_messages, "displacement": _displacement_from_messages,
                  "joints": _joints_from_messages, "taxels": _taxels_from_messages}


def stream_messages(stream: str, df: pd.DataFrame) -> Iterator[Message]:
    """Yields the messages of a sample stream (every kind but frames) in row order."""
    return _TO_MESSAGES[stream](df)


def stream_from_messages(stream: str, messages: dict[str, list[Any]]) -> pd.DataFrame:
    """Returns a sample stream from its deserialised messages, keyed by topic."""
    return _FROM_MESSAGES[stream](messages)


# --- frames ----------------------------------------------------------------------------------

def frame_message(stream: str, t_ns: int, jpeg: bytes) -> Message:
    """Returns the ``CompressedImage`` message of one tactile frame (its index in the video goes
    in the MCAP record's ``sequence``)."""
    msg = _types()[COMPRESSED_IMAGE](
        header=_header(t_ns, stream), format="jpeg", data=np.frombuffer(jpeg, np.uint8)
    )
    return t_ns, f"/{stream}/image", COMPRESSED_IMAGE, msg


def frames_from_messages(msgs: list[Any], indices: list[int]) -> pd.DataFrame:
    """Returns a frame stream (``t_ns``, ``frame``, ``image``) from ``CompressedImage`` messages
    and their indices in the video."""
    return pd.DataFrame({
        "t_ns": np.array([ns_of(m.header.stamp) for m in msgs], np.int64),
        "frame": np.array(indices, np.int32),
        "image": [Frame(m.data.tobytes(), m.format.split(";")[0].strip() or "jpeg") for m in msgs],
    })


# --- episode-level ---------------------------------------------------------------------------

def phase_messages(episode: Episode) -> Iterator[Message]:
    """Yields one ``GraspPhase`` per phase, logged at its start."""
    phase = _types()[PHASES[1]]
    for name, (start, end) in episode.phases.items():
        yield start, *PHASES, phase(
            header=_header(start, "phases"), name=name, start=time_of(start), end=time_of(end),
            method=episode.phases_method or "",
        )


def episode_info_message(episode: Episode, t_ns: int) -> Message:
    """Returns the ``EpisodeInfo`` message of an episode, logged at ``t_ns``."""
    info = _types()[EPISODE_INFO[1]](
        header=_header(t_ns, "episode"),
        episode_id=episode.episode_id,
        source=episode.source,
        object=episode.object or "",
        label=episode.label or "",
        prototype=-1 if episode.prototype is None else episode.prototype,
        meta_json=json.dumps(episode.meta, sort_keys=True),
    )
    return t_ns, *EPISODE_INFO, info
