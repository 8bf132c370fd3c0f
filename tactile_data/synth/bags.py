"""ROS bags as the synthesisers and the tests write them, with rosbags' writers.

Kinds: ``"ros1"`` (a ``.bag`` file), ``"sqlite3"`` (a ROS 2 bag folder, sqlite3 storage; the
synthesisers' ``--storage ros2``), ``"mcap"`` (a ROS 2 bag folder, MCAP storage) and
``"bare-mcap"`` (a lone ``.mcap`` file, as ``ros2 bag record`` leaves it without its folder).
Messages are built from the typestore's classes (our own types of ``schemas/msg`` on ROS 2
Humble by default; :func:`ros1_typestore` for ROS 1 Noetic definitions) and serialised as the
kind wants (ROS 1 or CDR).
"""

from __future__ import annotations

import shutil
import sqlite3
from collections.abc import Iterable
from dataclasses import is_dataclass
from functools import cache
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from tactile_data.ros.typestore import own_types, typestore

__all__ = ["KINDS", "BagWriter", "Headers", "Record", "header", "ros1_typestore", "write_bag"]

KINDS = ("ros1", "sqlite3", "mcap", "bare-mcap")
ALIASES = {"ros2": "sqlite3"}  # the synthesisers' storage name

Record = tuple[str, str, int, Any]  # (topic, type, bag time ns, message)


@cache
def ros1_typestore(*msgtypes: str) -> Typestore:
    """ROS 1 Noetic types (whose ``std_msgs/Header`` carries ``seq``) plus some of our own."""
    store = get_typestore(Stores.ROS1_NOETIC)
    for msgtype in msgtypes:
        store.register(get_types_from_msg(own_types()[msgtype], msgtype))
    return store


class Headers:
    """Makes ``std_msgs/msg/Header`` messages of a typestore (its classes looked up once)."""

    def __init__(self, store: Typestore) -> None:
        self.cls, self.time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
        assert is_dataclass(self.cls)  # rosbags builds its message types as dataclasses
        self.has_seq: bool = "seq" in self.cls.__dataclass_fields__

    def __call__(self, t_ns: int, frame_id: str, seq: int = 0) -> Any:
        """A Header stamped ``t_ns`` (with ``seq`` where the store's Header has one: ROS 1)."""
        sec, nanosec = divmod(int(t_ns), 1_000_000_000)
        stamp = self.time(sec=sec, nanosec=nanosec)
        if self.has_seq:
            return self.cls(seq=seq, stamp=stamp, frame_id=frame_id)
        return self.cls(stamp=stamp, frame_id=frame_id)


def header(t_ns: int, frame_id: str, *, store: Typestore | None = None, seq: int = 0) -> Any:
    """A ``std_msgs/msg/Header`` of ``store`` (default: ours) stamped ``t_ns``."""
    return Headers(store or typestore())(t_ns, frame_id, seq)


class BagWriter:
    """Streams messages into one bag of a kind of :data:`KINDS` (a context manager).

    ``add(topic, type)`` gives a connection, ``write(connection, t_ns, message)`` serialises and
    writes; ``types`` are the store's message classes and ``header(t_ns, frame_id, seq)`` makes
    its Headers.

    Args:
        path: The ``.bag`` / ``.mcap`` file or the ROS 2 bag folder; it must not exist.
        kind: One of :data:`KINDS` (``"ros2"`` means ``"sqlite3"``).
        store: The typestore of the messages (default: :func:`tactile_data.ros.typestore.typestore`).
        definitions: ``False`` strips the message definitions of an sqlite3 bag when it closes
            (a bag from before ROS 2 Iron).

    Raises:
        ValueError: An unknown kind, or ``definitions=False`` for another kind than sqlite3.
    """

    def __init__(self, path: Path, kind: str, *, store: Typestore | None = None, definitions: bool = True) -> None:
        kind = ALIASES.get(kind, kind)
        if kind not in KINDS:
            raise ValueError(f"bag kind must be one of {', '.join(KINDS)}, not {kind!r}")
        if not definitions and kind != "sqlite3":
            raise ValueError("only an sqlite3 bag can be written without its message definitions")
        self.path, self.kind, self.definitions = Path(path), kind, definitions
        self.store = store or typestore()
        if kind == "ros1":
            from rosbags.rosbag1 import Writer as Ros1Writer

            self.writer: Any = Ros1Writer(self.path)
            self.serialize = self.store.serialize_ros1
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Ros2Writer

            plugin = StoragePlugin.SQLITE3 if kind == "sqlite3" else StoragePlugin.MCAP
            self.writer = Ros2Writer(self.folder, version=9, storage_plugin=plugin)
            self.serialize = self.store.serialize_cdr
        self.writer.open()
        self.connections: dict[tuple[str, str], Connection] = {}
        self.types = self.store.types
        self.header = Headers(self.store)

    @property
    def folder(self) -> Path:
        """Where rosbags writes a ROS 2 bag (a bare .mcap is moved out of it on closing)."""
        return self.path.with_suffix("") if self.kind == "bare-mcap" else self.path

    def add(self, topic: str, msgtype: str) -> Connection:
        """The connection of a topic, added on first use (connections keep that order)."""
        key = (topic, msgtype)
        if key not in self.connections:
            self.connections[key] = self.writer.add_connection(topic, msgtype, typestore=self.store)
        return self.connections[key]

    def write(self, connection: Connection, t_ns: int, msg: Any) -> None:
        """Writes a message at bag time ``t_ns``, serialised as this kind of bag wants."""
        self.writer.write(connection, int(t_ns), self.serialize(msg, connection.msgtype))

    def write_raw(self, connection: Connection, t_ns: int, raw: bytes) -> None:
        """Writes bytes as they are (a message cut short, say)."""
        self.writer.write(connection, int(t_ns), raw)

    def close(self) -> None:
        """Finishes the bag: rosbags writes its index; a bare .mcap leaves its folder."""
        self.writer.close()
        if not self.definitions:
            with sqlite3.connect(next(self.folder.glob("*.db3"))) as db:
                db.execute("DELETE FROM message_definitions")
        if self.kind == "bare-mcap":
            next(self.folder.glob("*.mcap")).rename(self.path)
            shutil.rmtree(self.folder)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, error: BaseException | None,
                 traceback: TracebackType | None) -> None:
        self.close()


def write_bag(path: Path, kind: str, records: Iterable[Record], *, store: Typestore | None = None,
              definitions: bool = True) -> Path:
    """Writes records as a bag of ``kind`` at ``path`` (a file for ros1 / bare-mcap, else a folder).

    Connections are added in the order their topics first occur. ``definitions=False`` strips
    the message definitions (an sqlite3 bag from before Iron).

    Returns:
        ``path``.
    """
    records = list(records)
    with BagWriter(path, kind, store=store, definitions=definitions) as bag:
        connections = [bag.add(topic, msgtype) for topic, msgtype, _, _ in records]
        for connection, (_, _, t_ns, msg) in zip(connections, records):
            bag.write(connection, t_ns, msg)
    return Path(path)
