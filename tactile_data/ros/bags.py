"""ROS bags as trial inputs: ROS1 ``.bag`` files, ROS 2 bag folders (sqlite3 or mcap storage) and
bare ``.mcap`` files, all read with ``rosbags``' AnyReader.

Types come from the definitions embedded in the bag; a bag without any (ROS 2 sqlite bags
recorded before Iron) is read with our typestore (ROS 2 Humble plus the ``.msg`` files of
``schemas/``). A message's time is its ``header.stamp`` when set (non-zero), else the time the
bag received it. The wanted topics are read in one pass; their messages are decoded in bulk.
Whatever rosbags raises on a damaged or foreign file becomes one :class:`TrialError` naming it.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError

from tactile_data.episode import Note
from tactile_data.errors import TrialError
from tactile_data.ros.bulk_decode import Columns, Decoded, Encoding, decode_columns
from tactile_data.ros.typestore import typestore
from tactile_data.stamps import MAX_JUMP_NS, jump_outliers

__all__ = [
    "JOINT_STATE",
    "TopicMessages",
    "bag_types",
    "find_bag",
    "joint_frame",
    "open_bag",
    "read_topics",
]

JOINT_STATE = "sensor_msgs/msg/JointState"
ROS1_SUFFIX = ".bag"
SPLIT_BAG = re.compile(r"_\d+$")  # the <name>_<k> stems of a split ROS1 recording
MCAP_SUFFIX = ".mcap"
ROS2_METADATA = "metadata.yaml"
ROS2_STORAGE = (".db3", MCAP_SUFFIX)  # rosbag2 names them <folder>.db3 or <folder>_<k>.db3 (or .mcap)
NS_PER_S = 1_000_000_000
READ_ERRORS = (AnyReaderError, Ros1ReaderError, Ros2ReaderError, OSError)  # errors whose words are meant for users


@dataclass
class TopicMessages:
    """The messages of one topic, in time order, decoded in groups of one layout.

    Attributes:
        topic: The topic.
        msgtype: Its message type.
        t_ns: Message times: ``header.stamp``, else the bag's receive time.
        groups: The messages by layout (:class:`~tactile_data.ros.bulk_decode.Columns`;
            their ``index`` are positions in ``t_ns``).
    """

    topic: str
    msgtype: str
    t_ns: np.ndarray
    groups: list[Columns]


def find_bag(trial_dir: Path) -> list[Path]:
    """Returns the bag of a trial as AnyReader opens it, ``[]`` without one.

    Every ROS1 ``.bag`` of the folder (split bags ``<name>_<k>.bag`` read as one recording;
    ``*.orig.bag`` backups of ``rosbag reindex`` ignored); else the first ROS 2 bag folder
    (``*/metadata.yaml``, or storage files named after the folder, whose missing metadata
    :func:`open_bag` reports); else the first ``.mcap`` file. Hidden names are ignored.

    Raises:
        TrialError: Several ROS1 bags that are not the parts of one split recording.
    """
    entries = [p for p in sorted(trial_dir.iterdir()) if not p.name.startswith(".")] if trial_dir.is_dir() else []
    ros1 = [p for p in entries if p.suffix == ROS1_SUFFIX and p.is_file() and not p.name.endswith(".orig.bag")]
    one_split_recording = all(SPLIT_BAG.search(p.stem) for p in ros1) and len({SPLIT_BAG.sub("", p.stem)
                                                                             for p in ros1}) == 1
    if len(ros1) > 1 and not one_split_recording:
        names = ", ".join(p.name for p in ros1)
        raise TrialError(f"{trial_dir.name}: several bags ({names}); one recording per trial "
                         "(a split recording is <name>_<k>.bag)")
    if ros1:
        return ros1
    ros2 = [p for p in entries if (p / ROS2_METADATA).is_file() or _holds_ros2_storage(p)] + [
        p for p in entries if p.suffix == MCAP_SUFFIX and p.is_file()]
    return ros2[:1]


def _holds_ros2_storage(folder: Path) -> bool:
    """Whether a folder holds rosbag2 storage files named after it: a ROS 2 bag folder."""
    return folder.is_dir() and any(p.suffix in ROS2_STORAGE and folder.name in (p.stem, SPLIT_BAG.sub("", p.stem))
                                   for p in folder.iterdir())


def _kind(path: Path) -> str:
    """What a bag path is, as errors say it."""
    if path.is_dir():
        return "ROS 2 bag"
    return "MCAP bag" if path.suffix == MCAP_SUFFIX else "ROS1 bag"


def _reason(error: Exception, trial_dir: Path) -> str:
    """An error of rosbags in one line, paths shown from the trial folder; the class is named
    where rosbags lets a Python error through on foreign bytes (struct.error, AssertionError ...)."""
    if isinstance(error, UnicodeDecodeError):  # what random bytes usually give
        return "bytes that should be text are not UTF-8"
    text = (str(error).splitlines() or [""])[0].replace(str(trial_dir), trial_dir.name)
    return text if isinstance(error, READ_ERRORS) else f"{type(error).__name__}: {text}".removesuffix(": ")


@contextmanager
def open_bag(paths: Sequence[Path], rel: str) -> Iterator[AnyReader]:
    """Opens a bag (as :func:`find_bag` returns it) with AnyReader and our typestore.

    Raises:
        TrialError: ``rel: cannot read the bag (...)``: a ROS 2 bag folder without metadata.yaml,
            or anything rosbags raises while the bag is open (damaged or foreign bytes, garbage
            metadata).
    """
    if paths[0].is_dir() and not (paths[0] / ROS2_METADATA).is_file():
        raise TrialError(f"{rel}: cannot read the bag (a ROS 2 bag folder without {ROS2_METADATA}; "
                         "`ros2 bag reindex` rebuilds it)")
    try:
        with AnyReader(list(paths), default_typestore=typestore()) as reader:
            yield reader
    except TrialError:
        raise
    except Exception as error:  # noqa: BLE001 - on foreign bytes rosbags raises whatever its parsers meet
        raise TrialError(f"{rel}: cannot read the bag (not a readable {_kind(paths[0])}: "
                         f"{_reason(error, paths[0].parent)})") from None


def bag_types(paths: Sequence[Path], rel: str) -> dict[str, str]:
    """Returns topic -> message type from a bag's connection list (no message is read).

    Raises:
        TrialError: The bag cannot be opened (:func:`open_bag`).
    """
    with open_bag(paths, rel) as reader:
        return {c.topic: c.msgtype for c in reader.connections}


def read_topics(paths: Sequence[Path], rel: str,
                wanted: Mapping[str, str]) -> tuple[dict[str, TopicMessages], list[Note]]:
    """Reads some topics of a bag in one pass; returns them by topic and report lines.

    The messages of each topic are decoded in bulk (:mod:`tactile_data.ros.bulk_decode`);
    messages that rosbags cannot deserialise, and those whose time jumps far from both
    neighbours (:func:`~tactile_data.stamps.jump_outliers`), are counted, reported and left out.

    Args:
        paths: The bag, as :func:`find_bag` returns it.
        rel: The bag as errors name it (``trial_007/x.bag``).
        wanted: Topic -> the message type it must have (one with a ``header``).

    Raises:
        TrialError: The bag cannot be read (:func:`open_bag`); a topic is missing, empty, of
            another type, or of a type that neither the bag nor ``schemas/`` defines.
    """
    sinks: dict[str, tuple[list[bytes], list[int]]] = {topic: ([], []) for topic in wanted}
    with open_bag(paths, rel) as reader:
        connections = _connections(reader, rel, wanted)
        for connection, t_ns, raw in reader.messages(connections):  # the hot loop: kept lean
            raws, received = sinks[connection.topic]
            raws.append(raw)
            received.append(t_ns)
        store, is2 = reader.typestore, reader.is2  # its deserialisers raise SerdeError, which decode_columns counts
    encoding: Encoding = "cdr" if is2 else "ros1"
    deserialize = store.deserialize_cdr if is2 else store.deserialize_ros1
    decoded: dict[str, Decoded] = {}
    for topic, msgtype in wanted.items():
        decoded[topic] = decode_columns(sinks[topic][0], msgtype, store, encoding,
                                        partial(deserialize, typename=msgtype))
        sinks[topic][0].clear()  # the bytes are decoded: let them go
    found: dict[str, TopicMessages] = {}
    notes = []
    for topic, msgtype in wanted.items():
        groups, unreadable = decoded[topic]
        received_ns = np.asarray(sinks[topic][1], np.int64)
        if unreadable:
            notes.append(Note(f"{paths[0].name}: {topic}: {unreadable} of {len(received_ns)} messages cannot be "
                         f"deserialised; left out", "loss"))
        if not groups:
            raise TrialError(f"{rel}: topic {topic} holds no {'readable ' if unreadable else ''}messages")
        found[topic], time_notes = _in_time_order(paths[0].name, topic, msgtype, groups, received_ns)
        notes += [Note(f"{topic}: {len(found[topic].t_ns)} messages"), *time_notes]
    return found, notes


def _in_time_order(bag: str, topic: str, msgtype: str, groups: list[Columns],
                   received: np.ndarray) -> tuple[TopicMessages, list[Note]]:
    """The messages of a topic of the bag file ``bag`` in time order (:func:`_time_order`) and
    report lines."""
    decoded = np.sort(np.concatenate([g.index for g in groups]))  # bag order, unreadable messages left out
    times = _message_times(groups, received)[decoded]
    order, notes = _time_order(times, f"{bag}: {topic}")
    position = np.full(len(received), -1, np.int64)  # bag index -> position in time order; -1: left out
    position[decoded[order]] = np.arange(len(order))
    regrouped = [_moved(g, position) for g in groups]
    return TopicMessages(topic, msgtype, times[order], [g for g in regrouped if len(g.index)]), notes


def _message_times(groups: list[Columns], received: np.ndarray) -> np.ndarray:
    """Each message's time by bag index: ``header.stamp`` where set (non-zero), else the bag's
    receive time."""
    stamped = np.zeros(len(received), np.int64)
    for g in groups:
        stamp = g.message.header.stamp
        stamped[g.index] = np.asarray(stamp.sec, np.int64) * NS_PER_S + np.asarray(stamp.nanosec, np.int64)
    return np.where(stamped != 0, stamped, received)


def _time_order(times: np.ndarray, name: str) -> tuple[np.ndarray, list[Note]]:
    """Which of the messages (times in bag order) to keep, in time order, and report lines. A time
    that jumps far from both neighbours is a glitch, not a sample time: its message is left out."""
    jumps = jump_outliers(times)
    order = np.flatnonzero(~jumps)
    notes = [Note(f"{name}: {int(jumps.sum())} of {len(times)} time stamps more than {MAX_JUMP_NS / NS_PER_S:g} s from "
             f"both neighbours; dropped", "repair")] if jumps.any() else []
    if np.any(np.diff(times[order]) < 0):
        order = order[np.argsort(times[order], kind="stable")]
        notes.append(Note(f"{name} time stamps were not in order; sorted", "repair"))
    return order, notes


def _moved(group: Columns, position: np.ndarray) -> Columns:
    """A group of messages at their positions in time order, those left out (-1) taken away."""
    kept = position[group.index] >= 0
    if not kept.all():
        group = group.take(kept)
    return Columns(position[group.index], group.message)


def _connections(reader: AnyReader, rel: str, wanted: Mapping[str, str]) -> list[Any]:
    """The connections of the wanted topics, checked for presence, type and definition."""
    types = {c.topic: c.msgtype for c in reader.connections}
    for topic, expected in wanted.items():
        if topic not in types:
            raise TrialError(f"{rel}: no topic {topic} (has {', '.join(sorted(types)) or 'no topics'})")
        if types[topic] not in reader.typestore.fielddefs:
            raise TrialError(f"{rel}: topic {topic} is of type {types[topic]}, which neither the bag nor schemas/ "
                             "defines")
        if types[topic] != expected:
            raise TrialError(f"{rel}: topic {topic} is of type {types[topic]}, expected {expected}")
    return [c for c in reader.connections if c.topic in wanted]


def joint_frame(data: TopicMessages) -> pd.DataFrame:
    """Returns ``sensor_msgs/JointState`` messages as the long-form joints stream: one row per
    joint per message, NaN where a message leaves velocity or effort empty."""
    parts = []
    for g in data.groups:
        msg, m, k = g.message, len(g.index), len(g.message.name)

        def values(array: np.ndarray, m: int = m, k: int = k) -> np.ndarray:
            return array.reshape(-1).astype(float) if array.shape[1] == k else np.full(m * k, np.nan)

        parts.append((np.repeat(g.index, k), np.tile(np.array(msg.name, object), m),
                      values(msg.position), values(msg.velocity), values(msg.effort)))
    position, joint, *columns = (np.concatenate(c) for c in zip(*parts))
    if np.any(np.diff(position) < 0):  # several groups, or sorted by time: rows of a message stay in order
        order = np.argsort(position, kind="stable")
        position, joint, columns = position[order], joint[order], [v[order] for v in columns]
    df = pd.DataFrame({"t_ns": data.t_ns[position], "joint": joint,
                       **dict(zip(("position", "velocity", "effort"), columns))})
    df.attrs["frame_id"] = frame_id_of(data)
    return df


def frame_id_of(data: TopicMessages) -> str | None:
    """The ``header.frame_id`` of a topic's messages (the first's), ``None`` without one."""
    header = getattr(data.groups[0].message, "header", None) if data.groups else None
    return (getattr(header, "frame_id", None) or None) if header is not None else None
