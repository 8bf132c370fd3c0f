"""Episodes as MCAP files: ROS 2 profile, CDR messages, ``ros2msg`` schemas, zstd chunks.

One file per episode. Rosbags' AnyReader, Foxglove and Rerun open them as they are.
"""

from __future__ import annotations

import heapq
import itertools
import os
import struct
import zlib
from collections import defaultdict
from collections.abc import Iterable, Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import pandas as pd
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Footer, Schema
from mcap.records import Message as McapMessage
from mcap.summary import Summary
from mcap.writer import CompressionType, IndexType, Writer
from rosbags.serde import SerdeError

from tactile_data import __version__
from tactile_data.atomic import Stage, atomic_path
from tactile_data.episode import Episode
from tactile_data.errors import EpisodeFileError, reading, reason
from tactile_data.files import NotRegularFile, open_regular
from tactile_data.formats.episode_record import FieldError, episode_fields, from_fields
from tactile_data.formats.mcap_records import BoundsError, McapFile
from tactile_data.ros.messages import Message, episode_messages
from tactile_data.ros.typestore import msgdef, typestore
from tactile_data.streams import (
    EPISODE_INFO,
    KINDS,
    PHASES,
    find_kind,
    sort_streams,
    stream_of_topic,
    view_of_topic,
)

__all__ = [
    "EPISODE_TOPICS",
    "MCAP_ERRORS",
    "METADATA_NAME",
    "McapEpisodeWriter",
    "mcap_errors",
    "mcap_size",
    "open_mcap",
    "read_mcap_episode",
    "rewrite_mcap_episode",
    "salvage_messages",
    "topic_type",
]

METADATA_NAME = "tactile_data.episode"
EPISODE_TOPICS = frozenset({EPISODE_INFO.name, *(t.name for t in PHASES.topics)})  # written anew, not samples
CHUNK_SIZE = 4 * 1024 * 1024
# What mcap, zstd and rosbags raise on a truncated or corrupt file (CRC mismatches are ValueErrors).
MCAP_ERRORS = (McapError, SerdeError, zstandard.ZstdError, struct.error, EOFError, ValueError)
MAGIC_SIZE = 8
FOOTER = struct.Struct("<BQQQI")  # opcode, record length (20), summary start, summary offsets start, summary CRC
DATA_END = struct.Struct("<BQI")  # opcode, record length (4), data section CRC: the last record of the data section
RECORD_PREFIX = 1 + 8  # a record's opcode and length
MIN_SIZE = MAGIC_SIZE + FOOTER.size + MAGIC_SIZE
CRC_BLOCK = 1 << 20


class McapEpisodeWriter:
    """Writes one episode's messages to ``path``, atomically: nothing appears there until
    :meth:`finish` (with ``stage``, until its commit); an exception inside the ``with`` block
    leaves the previous file untouched.

    ``live``: the file is created in place (it must not exist) and stays there whatever happens,
    for a recording: each :meth:`flush` puts the messages so far on disk as whole chunks, which
    :func:`salvage_messages` reads back from a file that was cut short.
    """

    def __init__(self, path: Path, *, stage: Stage | None = None, live: bool = False) -> None:
        self.path = path
        self._stack = ExitStack()
        tmp = path if live else self._stack.enter_context(atomic_path(path, stage))
        self._file: BinaryIO = self._stack.enter_context(open(tmp, "xb" if live else "wb"))
        self._writer = Writer(
            self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD, index_types=IndexType.ALL,
            enable_data_crcs=True,
        )
        self._writer.start(profile="ros2", library=f"tactile-data {__version__}")
        if live:
            self._file.flush()  # a recording killed before its first chunk is still an MCAP file
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[int, int] = defaultdict(int)

    def __enter__(self) -> McapEpisodeWriter:
        return self

    def __exit__(self, kind: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None) -> None:
        self._stack.__exit__(kind, value, tb)

    def _channel(self, topic: str, typename: str) -> int:
        if topic not in self._channels:  # first seen: its schema and channel are registered
            if typename not in self._schemas:
                self._schemas[typename] = self._writer.register_schema(
                    name=typename, encoding="ros2msg", data=msgdef(typename).encode()
                )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schemas[typename]
            )
        return self._channels[topic]

    def write(self, message: Message) -> None:
        """Writes one message; its log and publish time are its sample time, its sequence number
        the message's (frames: their index in the video), by default the channel's message count."""
        self.write_all((message,))

    def write_all(self, messages: Iterable[Message]) -> None:
        """Writes messages in the order given (:meth:`write`, without its calls: the hot loop of
        long streams)."""
        add, counts, store = self._writer.add_message, self._sequence, typestore()
        for t_ns, topic, typename, msg, sequence in messages:
            channel = self._channel(topic, typename)
            counts[channel] += 1
            data = msg if isinstance(msg, bytes | memoryview) else store.serialize_cdr(msg, typename)
            # mcap annotates ``data`` as bytes but writes any buffer; a copy here would cost the hot loop
            add(channel, log_time=t_ns, data=data,  # type: ignore[arg-type]
                publish_time=t_ns, sequence=counts[channel] if sequence is None else sequence)

    def flush(self) -> None:
        """Closes the chunk in progress and fsyncs the file (a live recording's heartbeat)."""
        self._writer.flush()
        os.fsync(self._file.fileno())

    def finish(self, episode: Episode) -> None:
        """Writes the metadata record and the summary, then moves the file into place (the
        episode-level messages, :func:`~tactile_data.ros.messages.episode_messages`, are
        the caller's to write in time order with the others)."""
        self._writer.add_metadata(METADATA_NAME, episode_fields(episode))
        self._writer.finish()
        self._file.flush()
        self._stack.close()


@contextmanager
def mcap_errors(path: Path) -> Iterator[None]:
    """Turns what a truncated, corrupt or hostile MCAP file raises inside the block (a size
    beyond the bounds of :mod:`~tactile_data.formats.mcap_records` included) into an
    :class:`EpisodeFileError` naming ``path``."""
    try:
        with reading(path, "an MCAP episode", MCAP_ERRORS):
            yield
    except BoundsError as error:
        raise EpisodeFileError(path, str(error)) from None


@contextmanager
def open_episode_file(path: Path) -> Iterator[BinaryIO]:
    """Opens an MCAP file, a regular file only (a FIFO named like an episode would block).

    Raises:
        EpisodeFileError: ``path`` is not a regular file.
        OSError: It cannot be opened.
    """
    try:
        f = open_regular(path)
    except NotRegularFile as error:
        raise EpisodeFileError(path, error.problem) from None
    with f:
        yield f


def mcap_size(f: BinaryIO) -> int:
    """Returns the size of an open file; raises ``EndOfFile`` when it is too small to be an MCAP file."""
    size = os.fstat(f.fileno()).st_size
    if size < MIN_SIZE:
        raise EndOfFile(f"only {size} bytes")
    return size


def _crc32(f: BinaryIO, start: int, end: int) -> int:
    """The CRC-32 of the bytes ``start:end`` of a file, read in blocks."""
    f.seek(start)
    crc, left = 0, end - start
    while left > 0:
        block = f.read(min(left, CRC_BLOCK))
        if not block:
            raise EndOfFile(f"the file ends at byte {end - left}, before byte {end}")
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return crc


def check_crcs(f: BinaryIO) -> None:
    """Checks the CRCs that a seeking reader leaves unchecked: the data section's (the header,
    schema, channel and metadata records and the chunks, against the DataEnd record) and the
    summary's (against the footer). A CRC of zero was not computed (files written without
    CRCs): nothing to check it against.

    Raises:
        McapError: A CRC differs, or the footer or DataEnd record is not where MCAP puts them.
    """
    size = mcap_size(f)
    footer_at = size - MAGIC_SIZE - FOOTER.size
    f.seek(footer_at)
    opcode, length, summary_start, _, summary_crc = FOOTER.unpack(f.read(FOOTER.size))
    summary_at = summary_start or footer_at  # no summary: the footer follows the DataEnd record
    if opcode != Opcode.FOOTER or length != FOOTER.size - RECORD_PREFIX or not (
            MAGIC_SIZE + DATA_END.size <= summary_at <= footer_at):
        raise McapError("no valid footer at the end of the file")
    data_end_at = summary_at - DATA_END.size
    f.seek(data_end_at)
    opcode, length, data_crc = DATA_END.unpack(f.read(DATA_END.size))
    if opcode != Opcode.DATA_END or length != DATA_END.size - RECORD_PREFIX:
        raise McapError("no DataEnd record where the footer puts the end of the data section")
    if summary_crc and _crc32(f, summary_at, size - MAGIC_SIZE - 4) != summary_crc:
        raise McapError("summary CRC mismatch")
    if data_crc and _crc32(f, 0, data_end_at) != data_crc:
        raise McapError("data section CRC mismatch")


@contextmanager
def open_mcap(path: Path, *, check_all_crcs: bool = False) -> Iterator[McapFile]:
    """Opens an MCAP file (a regular file only) to read within bounds (:class:`McapFile`);
    chunk CRCs are checked on every read, and inside the block what a truncated, corrupt or
    hostile file raises becomes an :class:`EpisodeFileError` naming ``path``.

    Args:
        path: The file.
        check_all_crcs: Also check the data section and summary CRCs first (:func:`check_crcs`):
            one pass over the file, for callers that use records outside the chunks (metadata).
    """
    with open_episode_file(path) as f, mcap_errors(path):
        if check_all_crcs:
            check_crcs(f)
        mcap_size(f)
        yield McapFile(f)


def _schema_name(path: Path, schema: Schema | None, channel: Channel) -> str:
    """The message type of a channel; every channel of an episode file has one."""
    if schema is None:
        raise EpisodeFileError(path, f"{channel.topic} has no schema: not a tactile-data episode")
    return schema.name


def topic_type(topic: str) -> str | None:
    """The message type that the stream kinds give a topic (``None``: a topic of no kind)."""
    if topic == EPISODE_INFO.name:
        return EPISODE_INFO.type
    for kind in KINDS:
        stream = stream_of_topic(topic) if kind.frames else kind.name
        if stream is not None and kind.matches(stream):
            for t in kind.topics_of(stream):
                if t.name == topic:
                    return t.type
            if view := view_of_topic(kind, topic):
                return view.type
    return None


def _check_types(path: Path, summary: Summary) -> None:
    """Refuses a channel whose schema is not the type its topic's stream kind has (JointState on ``/imu``)."""
    for channel in summary.channels.values():
        expected, schema = topic_type(channel.topic), summary.schemas.get(channel.schema_id)
        if expected is not None and schema is not None and schema.name != expected:
            raise EpisodeFileError(path, f"{channel.topic} carries {schema.name}, not {expected}")


def read_mcap_episode(path: Path) -> Episode:
    """Returns the episode stored in an MCAP file; streams are read when first asked for.

    The metadata record lies outside every chunk, so the data section CRC is checked first (one
    streaming pass over the file, a few ms for a 7 s two-camera episode), and the summary CRC;
    each stream's chunk CRCs are checked when it is read. Every field of the metadata record is
    checked for its type, and every topic for its message type.

    Raises:
        EpisodeFileError: The file is truncated, corrupt, hostile (sizes beyond the bounds), not
            a regular file, or not an MCAP episode written by tactile-data (a field or topic of
            the wrong type: the message names it).
    """
    with open_mcap(path, check_all_crcs=True) as reader:
        summary = reader.get_summary() or Summary()
        _check_types(path, summary)
        fields = next((m.metadata for m in reader.iter_metadata() if m.name == METADATA_NAME), None)
        if fields is None:
            raise EpisodeFileError(path, f"no {METADATA_NAME} metadata record: not a tactile-data episode")
        topics: dict[str, list[str]] = defaultdict(list)
        for channel in summary.channels.values():
            if (stream := stream_of_topic(channel.topic)) is not None:
                kind = find_kind(stream)
                if kind is None or view_of_topic(kind, channel.topic) is None:  # views are not read back
                    topics[stream].append(channel.topic)
        sources = {stream: _loader(path, stream, topics[stream]) for stream in sort_streams(topics)}
        try:
            return from_fields(fields, sources=sources)
        except FieldError as error:
            raise EpisodeFileError(path, f"metadata record: {error}") from None


def _loader(path: Path, stream: str, topics: list[str]) -> Any:
    def load() -> pd.DataFrame:
        kind = find_kind(stream)
        if kind is None or kind.episode_level:
            raise EpisodeFileError(path, f"stream {stream!r} has no reader in this version")
        messages, sequences = read_messages(path, topics)
        try:
            return kind.from_messages(stream, messages, sequences)
        except (ValueError, IndexError, KeyError) as error:  # messages of the right type that do not fit the stream
            raise EpisodeFileError(path, f"stream {stream}: {reason(error)}") from None

    return load


def read_messages(path: Path, topics: list[str]) -> tuple[dict[str, list[Any]], dict[str, list[int]]]:
    """Returns the deserialised messages of some topics in log time order, and their sequence
    numbers, both keyed by topic.

    Raises:
        EpisodeFileError: The file is truncated or corrupt.
    """
    store = typestore()
    messages: dict[str, list[Any]] = defaultdict(list)
    sequences: dict[str, list[int]] = defaultdict(list)
    with open_mcap(path) as reader:
        for schema, channel, message in reader.iter_messages(topics=topics):
            messages[channel.topic].append(store.deserialize_cdr(message.data, _schema_name(path, schema, channel)))
            sequences[channel.topic].append(message.sequence)
    return messages, sequences


def salvage_messages(path: Path) -> tuple[dict[str, list[Any]], dict[str, list[int]], bool]:
    """Reads the messages of an MCAP file that may have been cut short (a recording whose process
    was killed): those of every whole chunk, in file order, deserialised and keyed by topic, with
    their sequence numbers, and whether the file ends as an MCAP file should (its footer).

    Raises:
        EpisodeFileError: Not an MCAP file at all (its opening magic is wrong).
    """
    store = typestore()
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: dict[str, list[Any]] = defaultdict(list)
    sequences: dict[str, list[int]] = defaultdict(list)
    with open_episode_file(path) as f, mcap_errors(path):
        try:
            for record in McapFile(f).records():
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, McapMessage) and (channel := channels.get(record.channel_id)):
                    name = _schema_name(path, schemas.get(channel.schema_id), channel)
                    messages[channel.topic].append(store.deserialize_cdr(record.data, name))
                    sequences[channel.topic].append(record.sequence)
                elif isinstance(record, Footer):
                    return messages, sequences, True
        except MCAP_ERRORS as error:
            if not channels:
                problem = ("is empty (cut before anything was written)" if not os.fstat(f.fileno()).st_size
                           else f"holds no whole chunk ({str(error) or type(error).__name__})")
                raise EpisodeFileError(path, problem) from None
    return messages, sequences, False


def rewrite_mcap_episode(path: Path, episode: Episode, *, stage: Stage | None = None) -> None:
    """Rewrites an episode file with new episode-level fields (phases, labels), atomically (with
    ``stage``, put in place by its commit).

    Sample messages are copied as they are, in time order (their chunk CRCs checked, so that
    corruption is not copied under new CRCs); episode info, phases and metadata are written anew,
    the messages at their times among the others.

    Raises:
        EpisodeFileError: The file is truncated or corrupt; it is left as it is.
    """
    with open_mcap(path) as reader, McapEpisodeWriter(path, stage=stage) as writer:
        samples = (Message(m.log_time, c.topic, _schema_name(path, s, c), m.data, m.sequence)
                   for s, c, m in reader.iter_messages(log_time_order=True) if c.topic not in EPISODE_TOPICS)
        head = next(samples, None)
        rest = itertools.chain([] if head is None else [head], samples)
        first = None if head is None else head.t_ns
        writer.write_all(heapq.merge(episode_messages(episode, first), rest, key=lambda m: m.t_ns))
        writer.finish(episode)
