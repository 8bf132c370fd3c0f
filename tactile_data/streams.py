"""The stream kinds: what every stream of an episode is, once, for the Python API, Parquet and MCAP.

An episode's streams are named as CONTRACT §4 says (``tactip_<k>``, ``imu``, ``displacement``,
``joints``, ``taxels``, ``phases``). Each name belongs to one :class:`StreamKind`, which says

- which names are its streams (``pattern``; ``tactip_<k>`` for any number of cameras),
- the Parquet table that holds their rows (``table``; ``None``: the episode row holds them),
- the MCAP topics and message types (``topics``; ``{stream}`` stands for the stream's name; the
  first topic carries one message per sample),
- views: topics written beside the first ones for tools that know only standard messages
  (``views``; never read back: the per-pad ``sensor_msgs/Image`` heat maps of the taxels),
- whether it is a frame stream (frames are written one at a time, never held whole),
- for long-form streams, the column that tells the rows of one sample apart (``sample_key``),
- how its rows become messages and back (:meth:`StreamKind.to_messages`,
  :meth:`StreamKind.from_messages`, implemented in :mod:`tactile_data.ros.messages`).

Everything else (the writers, readers, ``validate`` and ``info``) asks this module. Adding a kind
is one entry here, its table layout in ``schemas/tables`` and its codec in :mod:`tactile_data.ros.messages`.

``phases`` is an episode-level kind: no table (the episode row holds the bounds), its MCAP topic
written from the episode. The one MCAP topic of no stream is :data:`EPISODE_INFO`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

    from tactile_data.ros.messages import Message

__all__ = [
    "DATASET_TABLES",
    "DISPLACEMENT",
    "EPISODE_INFO",
    "FRAMES",
    "IMU",
    "JOINTS",
    "KINDS",
    "PHASES",
    "STREAM_TABLES",
    "TAXELS",
    "StreamKind",
    "Topic",
    "camera_stream",
    "find_kind",
    "is_frame_stream",
    "kind_of",
    "sort_streams",
    "stream_of_topic",
    "table_of_stream",
    "view_of_topic",
]


@dataclass(frozen=True)
class Topic:
    """An MCAP topic of a stream kind: its name (``{stream}`` is the stream's name) and message type."""

    name: str
    type: str

    def of(self, stream: str, **parts: str) -> str:
        """The topic's name for one stream (and, for a view, its other ``{parts}``)."""
        return self.name.format(stream=stream, **parts)

    def matches(self, topic: str) -> bool:
        """Tells whether a topic is this one, for any stream and parts."""
        pattern = re.sub(r"\\\{(\w+)\\\}", r"[^/]+", re.escape(self.name))
        return re.fullmatch(pattern, topic) is not None


@dataclass(frozen=True)
class StreamKind:
    """One kind of stream; see the module docstring."""

    name: str
    pattern: str
    table: str | None
    topics: tuple[Topic, ...]
    description: str
    frames: bool = False
    sample_key: str | None = None
    views: tuple[Topic, ...] = ()

    def matches(self, stream: str) -> bool:
        """Tells whether a stream name is of this kind."""
        return re.fullmatch(self.pattern, stream) is not None

    def topics_of(self, stream: str) -> list[Topic]:
        """The topics of one stream of this kind, names filled in."""
        return [Topic(t.of(stream), t.type) for t in self.topics]

    @property
    def episode_level(self) -> bool:
        """Held by the episode itself (its row, the MCAP metadata), not by a table of samples."""
        return self.table is None

    def to_messages(self, stream: str, df: pd.DataFrame, frame_id: str) -> Iterator[Message]:
        """Yields the messages of a whole sample stream, in row order (not for frames, which go
        one at a time: :func:`tactile_data.ros.messages.frame_message`)."""
        to_messages = _codecs()[self.name].to_messages
        if to_messages is None:
            raise TypeError(f"{stream}: {self.name} are not written as a whole stream")
        return to_messages(stream, df, frame_id)

    def from_messages(self, stream: str, messages: dict[str, list[Any]], sequences: dict[str, list[int]]
                      ) -> pd.DataFrame:
        """Returns a stream from its deserialised messages and their MCAP sequence numbers, both
        keyed by topic."""
        return _codecs()[self.name].from_messages(stream, messages, sequences)


def _codecs() -> dict[str, Any]:
    # The codecs need rosbags' typestore: loaded when first used (the CLI starts without it).
    codecs: dict[str, Any] = import_module("tactile_data.ros.messages").CODECS
    return codecs


FRAMES = StreamKind(
    "frames", r"tactip_(0|[1-9][0-9]*)", "frames",
    (Topic("/{stream}/image", "sensor_msgs/msg/CompressedImage"),),
    "tactile camera k: JPEG frames in MCAP, ML-ready grayscale squares in Parquet", frames=True,
)
IMU = StreamKind(
    "imu", "imu", "imu",
    (Topic("/imu", "sensor_msgs/msg/Imu"), Topic("/imu/aux", "tactile_msgs/msg/ImuAux")),
    "IMU update cycles: sensor_msgs/Imu in SI units, plus angles, magnetometer and temperature",
)
DISPLACEMENT = StreamKind(
    "displacement", "displacement", "displacement",
    (Topic("/displacement", "sensor_msgs/msg/JointState"),),
    "gripper opening, as the prismatic joint gripper_opening in metres",
)
JOINTS = StreamKind(
    "joints", "joints", "joints",
    (Topic("/joint_states", "sensor_msgs/msg/JointState"),),
    "joint states, long form: one row per joint per sample", sample_key="joint",
)
TAXELS = StreamKind(
    "taxels", "taxels", "taxels",
    (Topic("/taxels", "tactile_msgs/msg/TaxelArray"),),
    "tactile pads, long form: one row per pad per sample", sample_key="pad",
    views=(Topic("/taxels/{pad}/image", "sensor_msgs/msg/Image"),),
)
PHASES = StreamKind(
    "phases", "phases", None,
    (Topic("/phases", "tactile_msgs/msg/GraspPhase"),),
    "approach, grasp and lift spans (the episode row's *_start_ns / *_end_ns columns in Parquet)",
)
KINDS: tuple[StreamKind, ...] = (FRAMES, IMU, DISPLACEMENT, JOINTS, TAXELS, PHASES)
EPISODE_INFO = Topic("/episode_info", "tactile_msgs/msg/EpisodeInfo")

# The Parquet tables: one file per episode in each stream table; the dataset-level ones are
# single files beside them (``episodes.parquet``, ``streams.parquet``).
STREAM_TABLES: tuple[str, ...] = tuple(k.table for k in KINDS if k.table is not None)
DATASET_TABLES = ("episodes", "streams")

_BY_TOPIC = {t.name: k for k in KINDS for t in k.topics if "{" not in t.name}


def find_kind(stream: str) -> StreamKind | None:
    """Returns the kind of a stream name (``None`` when no kind has such streams)."""
    return next((k for k in KINDS if k.matches(stream)), None)


def kind_of(stream: str) -> StreamKind:
    """Returns the kind of a stream name.

    Raises:
        KeyError: No kind has such streams.
    """
    kind = find_kind(stream)
    if kind is None:
        raise KeyError(f"unknown stream {stream!r}: streams are tactip_<k>, "
                       f"{', '.join(k.name for k in KINDS if not k.frames)}")
    return kind


def is_frame_stream(stream: str) -> bool:
    """Tells whether a stream name is a tactile camera (``tactip_<k>``)."""
    return FRAMES.matches(stream)


def camera_stream(k: int) -> str:
    """The name of camera k's frame stream."""
    return f"tactip_{k}"


def table_of_stream(stream: str) -> str:
    """Returns the Parquet table that holds a stream's rows (``tactip_<k>`` -> ``frames``).

    Raises:
        KeyError: An unknown stream, or ``phases`` (held by the episodes table).
    """
    table = kind_of(stream).table
    if table is None:
        raise KeyError(f"stream {stream!r} has no table: the episodes table holds it")
    return table


def stream_of_topic(topic: str) -> str | None:
    """Returns the stream that an MCAP topic belongs to (a view's too); ``None`` for episode-level
    topics (``/episode_info``, ``/phases``). A topic of no known kind gives its first name
    component (a stream of a later version, which this one cannot read)."""
    if topic == EPISODE_INFO.name:
        return None
    kind = _BY_TOPIC.get(topic) or next((k for k in KINDS if view_of_topic(k, topic)), None)
    if kind is not None:
        return None if kind.episode_level else kind.name
    return topic.strip("/").split("/")[0]


def view_of_topic(kind: StreamKind, topic: str) -> Topic | None:
    """Returns the view of a kind that a topic is (``None``: none of its views)."""
    return next((view for view in kind.views if view.matches(topic)), None)


def _order(stream: str) -> tuple[int, int, str]:
    kind = find_kind(stream)
    rank = KINDS.index(kind) if kind is not None else len(KINDS)
    number = int(stream.rsplit("_", 1)[1]) if kind is FRAMES else 0
    return rank, number, stream


def sort_streams(streams: Iterable[str]) -> list[str]:
    """Stream names in the one order every reader gives them: by kind as :data:`KINDS` lists them,
    cameras by number (``tactip_2`` before ``tactip_10``), unknown names last."""
    return sorted(streams, key=_order)
