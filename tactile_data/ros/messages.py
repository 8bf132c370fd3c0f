"""Stream rows as ROS 2 messages and back: the codecs of the stream kinds (:mod:`tactile_data.streams`).

Each sample-stream kind has a function from a DataFrame to messages and one back (:data:`CODECS`);
frames go one at a time (:func:`frame_message`). Header ``frame_id`` is what the caller gives (a
bag's, kept), else the stream's name. Absent IMU vectors follow the ``sensor_msgs/Imu``
convention (covariance[0] = -1, "not provided") and hold NaN, so that plots show a gap; they come
back as NaN. JointState arrays that were not measured (all NaN in a sample) are written empty
and come back as NaN.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from typing import Any, NamedTuple

import numpy as np
import pandas as pd

from tactile_data.episode import Episode, Frame
from tactile_data.ros.bulk_encode import float_image_template, joint_state_template, taxel_array_template
from tactile_data.ros.typestore import typestore
from tactile_data.streams import DISPLACEMENT, EPISODE_INFO, FRAMES, IMU, JOINTS, KINDS, PHASES, TAXELS

__all__ = [
    "CODECS",
    "Codec",
    "Message",
    "episode_info_message",
    "episode_messages",
    "frame_message",
    "frames_from_messages",
    "ns_of",
    "pad_image_topics",
    "phase_messages",
    "sample_starts",
    "time_of",
]

GRIPPER_JOINT = "gripper_opening"
XYZ = ("x", "y", "z")
JOINT_FIELDS = ("position", "velocity", "effort")
IMU_VECTORS = (("orientation", "xyzw"), ("angular_velocity", XYZ), ("linear_acceleration", XYZ))
IMU_COLUMNS = ("t_ns", *(f"{prefix}_{axis}" for prefix, axes in IMU_VECTORS for axis in axes),
               *(f"angle_{axis}_deg" for axis in XYZ), *(f"magnetic_{axis}" for axis in XYZ), "temperature_c")
EPISODE_FRAME_ID = "episode_info"


class Message(NamedTuple):
    """One MCAP message on its way out."""

    t_ns: int  # log time, publish time and header.stamp
    topic: str
    type: str
    data: Any  # the message object, or its CDR bytes
    sequence: int | None = None  # the record's sequence number (default: the channel's count)


class Codec(NamedTuple):
    """How the rows of one stream kind become messages and back."""

    # (stream, DataFrame, frame_id) -> messages in row order; None for frames (one at a time)
    to_messages: Callable[[str, pd.DataFrame, str], Iterator[Message]] | None
    # (stream, messages by topic, sequence numbers by topic) -> DataFrame
    from_messages: Callable[[str, dict[str, list[Any]], dict[str, list[int]]], pd.DataFrame]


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


def sample_starts(t_ns: np.ndarray) -> np.ndarray:
    """First row of each run of equal time stamps in a long-form stream sorted by time: one per
    sample."""
    return np.flatnonzero(np.diff(t_ns, prepend=t_ns[:1] - 1))


def _slices(starts: np.ndarray, rows: int) -> list[slice]:
    return [slice(int(a), int(b)) for a, b in zip(starts, [*starts[1:], rows])]


def _frame_id_of(msgs: list[Any], df: pd.DataFrame) -> pd.DataFrame:
    """Sets ``df.attrs["frame_id"]`` to the messages' header frame id (the first one's)."""
    if msgs:
        df.attrs["frame_id"] = str(msgs[0].header.frame_id)
    return df


# --- IMU -------------------------------------------------------------------------------------

def _vector_or_absent(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The covariance of a vector: covariance[0] = -1 ("not provided") when no component was
    received; the values stay as they are (NaN where missing), so that plots show a gap."""
    covariance = np.zeros(9)
    if np.isnan(values).all():
        covariance[0] = -1.0
    return values, covariance


def _imu_messages(stream: str, df: pd.DataFrame, frame_id: str) -> Iterator[Message]:
    imu_topic, aux_topic = IMU.topics_of(stream)
    types = _types()
    quaternion, vector3 = types["geometry_msgs/msg/Quaternion"], types["geometry_msgs/msg/Vector3"]
    imu, aux = types[imu_topic.type], types[aux_topic.type]

    def columns(names: list[str]) -> np.ndarray:
        return np.ascontiguousarray(df[names].to_numpy(float))  # rows become CDR float64 arrays

    orientation = columns([f"orientation_{a}" for a in "xyzw"])
    gyro = columns([f"angular_velocity_{a}" for a in XYZ])
    accel = columns([f"linear_acceleration_{a}" for a in XYZ])
    angle = columns([f"angle_{a}_deg" for a in XYZ])
    magnetic = columns([f"magnetic_{a}" for a in XYZ])
    temperature = df["temperature_c"].to_numpy(float)
    for i, t in enumerate(df["t_ns"].to_numpy(np.int64).tolist()):
        q, q_cov = _vector_or_absent(orientation[i])
        w, w_cov = _vector_or_absent(gyro[i])
        a, a_cov = _vector_or_absent(accel[i])
        header = _header(t, frame_id)
        yield Message(t, imu_topic.name, imu_topic.type, imu(
            header=header,
            orientation=quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
            orientation_covariance=q_cov,
            angular_velocity=vector3(x=w[0], y=w[1], z=w[2]),
            angular_velocity_covariance=w_cov,
            linear_acceleration=vector3(x=a[0], y=a[1], z=a[2]),
            linear_acceleration_covariance=a_cov,
        ))
        yield Message(t, aux_topic.name, aux_topic.type, aux(
            header=header, angle_deg=angle[i], magnetic_counts=magnetic[i], temperature_c=temperature[i]
        ))


def _imu_from_messages(stream: str, messages: dict[str, list[Any]], sequences: dict[str, list[int]]
                       ) -> pd.DataFrame:
    imu_topic, aux_topic = IMU.topics_of(stream)
    rows: list[dict[str, float]] = []
    imu, aux = messages.get(imu_topic.name, []), messages.get(aux_topic.name, [])
    for msg in imu:  # /imu and /imu/aux carry one message per sample each, in the same order
        row: dict[str, float] = {"t_ns": ns_of(msg.header.stamp)}
        for prefix, vec, cov, axes in (
            ("orientation", msg.orientation, msg.orientation_covariance, "xyzw"),
            ("angular_velocity", msg.angular_velocity, msg.angular_velocity_covariance, XYZ),
            ("linear_acceleration", msg.linear_acceleration, msg.linear_acceleration_covariance, XYZ),
        ):
            absent = cov[0] == -1.0  # files of earlier versions hold zeros there
            for axis in axes:
                row[f"{prefix}_{axis}"] = np.nan if absent else float(getattr(vec, axis))
        rows.append(row)
    if len(aux) != len(rows):
        raise ValueError(f"{aux_topic.name} has {len(aux)} messages for {len(rows)} on {imu_topic.name}")
    for row, msg in zip(rows, aux):
        for i, axis in enumerate(XYZ):
            row[f"angle_{axis}_deg"] = float(msg.angle_deg[i])
            row[f"magnetic_{axis}"] = float(msg.magnetic_counts[i])
        row["temperature_c"] = float(msg.temperature_c)
    df = pd.DataFrame(rows, columns=list(IMU_COLUMNS)).astype({c: float for c in IMU_COLUMNS[1:]})
    df["t_ns"] = df["t_ns"].astype(np.int64)  # no message: an empty table of the stream's columns
    return _frame_id_of(imu, df)


# --- displacement ----------------------------------------------------------------------------

def _displacement_messages(stream: str, df: pd.DataFrame, frame_id: str) -> Iterator[Message]:
    (topic,) = DISPLACEMENT.topics_of(stream)
    joint_state = _types()[topic.type]
    empty = np.zeros(0)
    for t, opening in zip(df["t_ns"].to_numpy(np.int64).tolist(), df[GRIPPER_JOINT].to_numpy(float)):
        yield Message(t, topic.name, topic.type, joint_state(
            header=_header(t, frame_id), name=[GRIPPER_JOINT], position=np.array([opening]),
            velocity=empty, effort=empty,
        ))


def _displacement_from_messages(stream: str, messages: dict[str, list[Any]], sequences: dict[str, list[int]]
                                ) -> pd.DataFrame:
    (topic,) = DISPLACEMENT.topics_of(stream)
    msgs = messages.get(topic.name, [])
    return _frame_id_of(msgs, pd.DataFrame({
        "t_ns": np.array([ns_of(m.header.stamp) for m in msgs], np.int64),
        GRIPPER_JOINT: np.array([m.position[m.name.index(GRIPPER_JOINT)] for m in msgs], float),
    }))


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


def _measured(values: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Per sample of a long-form column: whether any of its rows holds a value (not all NaN)."""
    if not len(values):
        return np.zeros(0, bool)
    return np.logical_or.reduceat(~np.isnan(values), starts)


def _joint_messages(stream: str, df: pd.DataFrame, frame_id: str) -> Iterator[Message]:
    (topic,) = JOINTS.topics_of(stream)
    t = df["t_ns"].to_numpy(np.int64)
    values = {c: np.ascontiguousarray(df[c].to_numpy(float)) for c in JOINT_FIELDS}
    starts = sample_starts(t)
    measured = {c: _measured(v, starts) for c, v in values.items()}
    names = df["joint"].to_numpy(object)
    layout = _layout(starts, [names])
    if layout is not None and all(m.all() or not m.any() for m in measured.values()):
        fields = [c for c in JOINT_FIELDS if measured[c].all()]  # the others are empty in every message
        template = joint_state_template(frame_id, [str(name) for name in layout[:, 0]], fields)
        data = template.fill(t[starts], {c: values[c].reshape(len(starts), -1) for c in fields})
        yield from (Message(ts, topic.name, topic.type, raw) for ts, raw in zip(t[starts].tolist(), data))
        return
    joint_state = _types()[topic.type]
    empty = np.zeros(0)
    for k, rows in enumerate(_slices(starts, len(t))):
        ts = int(t[rows.start])
        arrays = {c: v[rows] if measured[c][k] else empty for c, v in values.items()}
        yield Message(ts, topic.name, topic.type,
                      joint_state(header=_header(ts, frame_id), name=list(names[rows]), **arrays))


def _joints_from_messages(stream: str, messages: dict[str, list[Any]], sequences: dict[str, list[int]]
                          ) -> pd.DataFrame:
    (topic,) = JOINTS.topics_of(stream)
    msgs = messages.get(topic.name, [])
    counts = [len(m.name) for m in msgs]

    def column(field: str) -> np.ndarray:  # JointState leaves what was not measured empty
        return np.concatenate([getattr(m, field) if len(getattr(m, field)) == n else np.full(n, np.nan)
                               for m, n in zip(msgs, counts)]) if msgs else np.zeros(0)

    return _frame_id_of(msgs, pd.DataFrame({
        "t_ns": np.repeat(np.array([ns_of(m.header.stamp) for m in msgs], np.int64), counts),
        "joint": [name for m in msgs for name in m.name],
        **{field: column(field) for field in JOINT_FIELDS},
    }))


def _token(pad: str) -> str:
    """A pad's name as a ROS 2 name token: letters, digits and single ``_``, a letter first."""
    token = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_]", "_", pad)).strip("_")
    return token if token[:1].isalpha() else f"pad_{token}".rstrip("_")


def pad_image_topics(pads: Iterable[str]) -> dict[str, str]:
    """Each pad's heat-map topic, ``/taxels/<pad>/image``, the name made a valid ROS 2 token;
    pads whose names make the same token get a suffix from a hash of their own name (the same
    in every episode)."""
    tokens = {pad: _token(pad) for pad in dict.fromkeys(pads)}
    shared = Counter(tokens.values())
    return {pad: TAXELS.views[0].of(TAXELS.name, pad=token if shared[token] == 1 else
                                    f"{token}_{hashlib.sha1(pad.encode()).hexdigest()[:6]}")
            for pad, token in tokens.items()}


def _has_image(rows: int, cols: int, count: int) -> bool:
    """A pad whose values fill its grid (row-major, rows × cols) is drawn as an image too."""
    return count > 0 and rows * cols == count


def _taxel_messages(stream: str, df: pd.DataFrame, frame_id: str) -> Iterator[Message]:
    """``TaxelArray`` messages, each followed by its pads' ``32FC1`` images."""
    (topic,) = TAXELS.topics_of(stream)
    image = TAXELS.views[0].type
    t = df["t_ns"].to_numpy(np.int64)
    values = df["values"].tolist()
    counts = np.fromiter(map(len, values), np.int64, len(values))
    starts = sample_starts(t)
    names, rows_, cols_ = (df[c].to_numpy() for c in ("pad", "rows", "cols"))
    layout = _layout(starts, [names, rows_, cols_, counts])
    if layout is not None:
        grids = [(str(n), int(r), int(c), int(k)) for n, r, c, k in layout]
        template = taxel_array_template(frame_id, grids)
        flat = np.concatenate(values).reshape(len(starts), -1) if len(values) else np.zeros((0, 0))
        ends = np.cumsum([count for *_, count in grids], dtype=np.int64)
        arrays = [flat[:, end - count:end] for (*_, count), end in zip(grids, ends)]
        stamps = t[starts]
        columns = [(topic.name, topic.type, template.fill(stamps, {f"values{k}": a for k, a in enumerate(arrays)}))]
        topics = pad_image_topics(name for name, *_ in grids)
        columns += [(topics[name], image,
                     float_image_template(frame_id, rows, cols).fill(stamps, {"pixels": a}))
                    for (name, rows, cols, count), a in zip(grids, arrays) if _has_image(rows, cols, count)]
        for i, ts in enumerate(stamps.tolist()):
            yield from (Message(ts, name, type_, data[i]) for name, type_, data in columns)
        return
    types = _types()
    array, pad, picture = types[topic.type], types["tactile_msgs/msg/TaxelPad"], types[image]
    topics = pad_image_topics(map(str, names))
    for rows in _slices(starts, len(t)):
        ts = int(t[rows.start])
        pads = [pad(name=names[i], rows=int(rows_[i]), cols=int(cols_[i]), values=np.asarray(values[i], np.float32))
                for i in range(rows.start, rows.stop)]
        yield Message(ts, topic.name, topic.type, array(header=_header(ts, frame_id), pads=pads))
        for p in pads:
            if _has_image(p.rows, p.cols, len(p.values)):
                yield Message(ts, topics[str(p.name)], image, picture(
                    header=_header(ts, frame_id), height=p.rows, width=p.cols, encoding="32FC1", is_bigendian=0,
                    step=4 * p.cols, data=p.values.astype("<f4").view(np.uint8)))


def _taxels_from_messages(stream: str, messages: dict[str, list[Any]], sequences: dict[str, list[int]]
                          ) -> pd.DataFrame:
    (topic,) = TAXELS.topics_of(stream)
    msgs = messages.get(topic.name, [])
    rows = [(ns_of(m.header.stamp), p.name, int(p.rows), int(p.cols), np.asarray(p.values, np.float32))
            for m in msgs for p in m.pads]
    df = pd.DataFrame(rows, columns=["t_ns", "pad", "rows", "cols", "values"])
    df["t_ns"] = df["t_ns"].astype(np.int64)
    return _frame_id_of(msgs, df)


# --- frames ----------------------------------------------------------------------------------

def frame_message(stream: str, t_ns: int, jpeg: bytes, index: int | None = None) -> Message:
    """Returns the ``CompressedImage`` message of one tactile frame; its index in the video, if
    given, is the MCAP record's ``sequence``."""
    (topic,) = FRAMES.topics_of(stream)
    msg = _types()[topic.type](header=_header(t_ns, stream), format="jpeg", data=np.frombuffer(jpeg, np.uint8))
    return Message(int(t_ns), topic.name, topic.type, msg, index)


def frames_from_messages(msgs: list[Any], indices: list[int]) -> pd.DataFrame:
    """Returns a frame stream (``t_ns``, ``frame``, ``image``) from ``CompressedImage`` messages
    and their indices in the video."""
    return _frame_id_of(msgs, pd.DataFrame({
        "t_ns": np.array([ns_of(m.header.stamp) for m in msgs], np.int64),
        "frame": np.array(indices, np.int32),
        "image": [Frame(m.data.tobytes(), m.format.split(";")[0].strip() or "jpeg") for m in msgs],
    }))


def _frames_from_messages(stream: str, messages: dict[str, list[Any]], sequences: dict[str, list[int]]
                          ) -> pd.DataFrame:
    (topic,) = FRAMES.topics_of(stream)
    return frames_from_messages(messages.get(topic.name, []), sequences.get(topic.name, []))


def _episode_level(stream: str, messages: dict[str, list[Any]], sequences: dict[str, list[int]]) -> pd.DataFrame:
    raise KeyError(f"{stream} is read from the episode's metadata, not from its messages")


CODECS: dict[str, Codec] = {
    FRAMES.name: Codec(None, _frames_from_messages),
    IMU.name: Codec(_imu_messages, _imu_from_messages),
    DISPLACEMENT.name: Codec(_displacement_messages, _displacement_from_messages),
    JOINTS.name: Codec(_joint_messages, _joints_from_messages),
    TAXELS.name: Codec(_taxel_messages, _taxels_from_messages),
    PHASES.name: Codec(None, _episode_level),
}
assert set(CODECS) == {k.name for k in KINDS}, "every stream kind has its codec"


# --- episode-level ---------------------------------------------------------------------------

def phase_messages(episode: Episode) -> Iterator[Message]:
    """Yields one ``GraspPhase`` per phase, logged at its start."""
    (topic,) = PHASES.topics_of(PHASES.name)
    phase = _types()[topic.type]
    for name, (start, end) in episode.phases.items():
        yield Message(start, topic.name, topic.type, phase(
            header=_header(start, PHASES.name), name=name, start=time_of(start), end=time_of(end),
            method=episode.phases_method or "",
        ))


def episode_info_message(episode: Episode, t_ns: int) -> Message:
    """Returns the ``EpisodeInfo`` message of an episode, logged at ``t_ns``."""
    info = _types()[EPISODE_INFO.type](
        header=_header(t_ns, EPISODE_FRAME_ID),
        episode_id=episode.episode_id,
        source=episode.source,
        object=episode.object or "",
        label=episode.label or "",
        prototype=-1 if episode.prototype is None else episode.prototype,
        meta_json=json.dumps(episode.meta, sort_keys=True),
    )
    return Message(int(t_ns), EPISODE_INFO.name, EPISODE_INFO.type, info)


def episode_messages(episode: Episode, first_ns: int | None) -> list[Message]:
    """The episode-level messages in time order: ``EpisodeInfo`` first, at the episode's start
    (its first sample or the start of its first phase, whichever is earlier), then one
    ``GraspPhase`` per phase at its start.

    Args:
        episode: The episode.
        first_ns: The time of its first sample (``None``: it has none).
    """
    starts = [t for t in (first_ns, *(start for start, _ in episode.phases.values())) if t is not None]
    phases = sorted(phase_messages(episode), key=lambda m: m.t_ns)
    return [episode_info_message(episode, min(starts, default=0)), *phases]
