"""MCAP records read within bounds, so that a small hostile file takes neither memory nor minutes.

Every size a file declares is checked before a buffer of that size is allocated or anything is
decompressed: a record's length, and each length inside it, against the end of the file (reads
never reach past it); a chunk's uncompressed size against :data:`MAX_CHUNK_BYTES`; and the whole
file against its :class:`Budget`: what its chunks declare uncompressed, in sum, and its number of
messages (a decompression bomb declares gigabytes, or millions of tiny messages, in a few
kilobytes). The summary's declarations (chunk indexes, statistics) are checked before the first
chunk is read; the chunks are then held to them (a chunk that declares other than its index, or
more messages than the statistics count, is refused), and a file without a summary is counted
as it is read. Decompression stops at the size declared, and messages are read chunk by chunk.
"""

from __future__ import annotations

import heapq
import os
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from functools import partial
from io import BytesIO
from typing import BinaryIO, TypeVar, cast

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap.summary import Summary

__all__ = ["MAX_CHUNK_BYTES", "BoundedFile", "BoundsError", "Budget", "McapFile", "chunk_records"]

MAX_CHUNK_BYTES = 64 << 20  # a chunk's records, uncompressed: an episode's chunks hold 4 MiB and one message
# What a file may inflate to, in all: BUDGET_BYTES, or INFLATION times its size when that is more
# (an idle hand's all-zero taxels inflate 50 times, a JPEG stream about once; a bomb millions of times).
BUDGET_BYTES = 256 << 20
INFLATION = 1000
# How many messages a file may hold: BUDGET_MESSAGES (read in seconds; a trial holds tens of
# thousands), or one per byte of the file when that is more (an idle hand's take 3.5 bytes or more).
BUDGET_MESSAGES = 250_000
MESSAGE_FIELDS = struct.Struct("<HIQQ")  # a message record's channel id, sequence, log and publish time

MessageTuple = tuple[Schema | None, Channel, Message]
T = TypeVar("T")


class BoundsError(Exception):
    """A size or count in the file is beyond what any episode holds; it was refused unread."""


class BoundedFile:
    """A file whose reads stop at its end: a length read from the file that reaches past the end
    raises ``EndOfFile`` before a buffer of that length is allocated."""

    def __init__(self, f: BinaryIO) -> None:
        self._file = f
        self.size = os.fstat(f.fileno()).st_size

    def read(self, n: int = -1) -> bytes:
        at = self._file.tell()
        if n > self.size - at:
            raise EndOfFile(f"{n:,} bytes declared at byte {at:,}, past the end of the file ({self.size:,} bytes)")
        return self._file.read(n)

    def seek(self, offset: int, whence: int = os.SEEK_SET) -> int:
        return self._file.seek(offset, whence)

    def tell(self) -> int:
        return self._file.tell()


class Budget:
    """What reading one file may cost: the bytes its chunks inflate to, in all, and its messages.

    Each is checked against what the summary declares before anything is decompressed
    (:meth:`declare`), and counted as the chunks are read, a chunk's size before it is
    decompressed; a file that holds more messages than its statistics declare is refused.
    """

    def __init__(self, file_size: int) -> None:
        self.file_size = file_size
        self.bytes = max(BUDGET_BYTES, INFLATION * file_size)
        self.messages = max(BUDGET_MESSAGES, file_size)
        self._declared_messages: int | None = None
        self._inflated = 0
        self._counted = 0

    def declare(self, summary: Summary) -> None:
        """Checks what the summary declares: its chunks' sizes and its message count."""
        for index in summary.chunk_indexes:
            _check_chunk(index)
        self._check_bytes(sum(index.uncompressed_size for index in summary.chunk_indexes))
        if summary.statistics is not None:
            self._declared_messages = summary.statistics.message_count
            self._check_messages(self._declared_messages, "declares")

    def inflate(self, chunk: Chunk) -> None:
        """Counts a chunk's uncompressed size, before it is decompressed."""
        _check_chunk(chunk)
        self._inflated += chunk.uncompressed_size
        self._check_bytes(self._inflated)

    def message(self) -> None:
        """Counts a message."""
        self._counted += 1
        if self._declared_messages is not None and self._counted > self._declared_messages:
            raise BoundsError(f"the file holds more messages than the {self._declared_messages:,} its summary "
                              "declares: refused")
        self._check_messages(self._counted, "holds")

    def _check_bytes(self, size: int) -> None:
        if size > self.bytes:
            raise BoundsError(f"its chunks declare {size:,} bytes uncompressed, more than a file of "
                              f"{self.file_size:,} bytes may inflate to (at most {self.bytes:,}: a decompression "
                              "bomb?): refused unread")

    def _check_messages(self, count: int, verb: str) -> None:
        if count > self.messages:
            raise BoundsError(f"the file {verb} {count:,} messages, more than a file of {self.file_size:,} bytes "
                              f"may hold (at most {self.messages:,}: a decompression bomb?): refused")


def _check_chunk(chunk: Chunk | ChunkIndex) -> None:
    """Refuses a chunk that declares more than an episode's chunk holds, before decompressing it."""
    if chunk.uncompressed_size > MAX_CHUNK_BYTES:
        raise BoundsError(f"a chunk declares {chunk.uncompressed_size:,} bytes uncompressed, more than an "
                          f"episode's chunk holds (at most {MAX_CHUNK_BYTES:,}): refused unread")


def _read_up_to(reader: Callable[[int], bytes], limit: int) -> bytes:
    """Reads a decompressing stream to its end or to ``limit`` bytes, whichever comes first."""
    parts, got = [], 0
    while got < limit and (part := reader(limit - got)):
        parts.append(part)
        got += len(part)
    return b"".join(parts)


def _decompress(chunk: Chunk) -> bytes:
    """A chunk's records, decompressed to at most one byte more than it declares."""
    limit = chunk.uncompressed_size + 1
    if chunk.compression == "":
        return chunk.data
    if chunk.compression == "zstd":
        with zstandard.ZstdDecompressor().stream_reader(chunk.data) as reader:
            return _read_up_to(reader.read, limit)
    if chunk.compression == "lz4":
        try:
            import lz4.frame  # noqa: PLC0415 - optional, as in the mcap library
        except ImportError:
            raise McapError("a chunk is lz4-compressed, and lz4 is not installed") from None
        decompressor = lz4.frame.LZ4FrameDecompressor()
        return cast(bytes, decompressor.decompress(chunk.data, max_length=limit))
    raise McapError(f"a chunk is compressed as {chunk.compression!r}, which MCAP does not define")


def chunk_records(chunk: Chunk, budget: Budget) -> Iterator[McapRecord]:
    """The schema, channel and message records of a chunk, one at a time, within the bounds and
    counted against the file's budget.

    Raises:
        BoundsError: The chunk declares more than the bounds allow, inflates past what it declares,
            or takes the file past its budget.
        McapError: A record inside it reaches past its end, or its size differs from what it declares.
        CRCValidationError: Its CRC differs.
    """
    budget.inflate(chunk)
    data = _decompress(chunk)
    if len(data) > chunk.uncompressed_size:
        raise BoundsError(f"a chunk declaring {chunk.uncompressed_size:,} bytes uncompressed inflates to more "
                                "(a decompression bomb?): refused")
    if len(data) != chunk.uncompressed_size:
        raise McapError(f"a chunk holds {len(data):,} bytes uncompressed, not the {chunk.uncompressed_size:,} "
                        "it declares")
    if chunk.uncompressed_crc and (crc := zlib.crc32(data)) != chunk.uncompressed_crc:
        raise CRCValidationError(expected=chunk.uncompressed_crc, actual=crc, record=chunk)
    view, at = memoryview(data), 0
    while at < len(data):
        if len(data) - at < 9:
            raise McapError(f"a chunk ends inside a record's opcode and length (byte {at:,})")
        opcode, length = data[at], int.from_bytes(view[at + 1:at + 9], "little")
        at += 9
        if length > len(data) - at:
            raise McapError(f"a record in a chunk declares {length:,} bytes, {len(data) - at:,} are left in it")
        start, at = at, at + length
        if opcode == Opcode.MESSAGE:
            budget.message()
            yield _message(view, start, length)
        elif opcode in (Opcode.CHANNEL, Opcode.SCHEMA):
            record = Channel if opcode == Opcode.CHANNEL else Schema
            yield record.read(ReadDataStream(BytesIO(view[start:at])))


def _message(view: memoryview, at: int, length: int) -> Message:
    """The message record of ``length`` bytes at ``at`` in a chunk's records."""
    if length < MESSAGE_FIELDS.size:
        raise McapError(f"a message record in a chunk declares {length} bytes, fewer than its fields take")
    channel_id, sequence, log_time, publish_time = MESSAGE_FIELDS.unpack_from(view, at)
    return Message(channel_id=channel_id, sequence=sequence, log_time=log_time, publish_time=publish_time,
                   data=bytes(view[at + MESSAGE_FIELDS.size:at + length]))


def _merged(sources: list[tuple[int, Callable[[], Iterable[tuple[int, T]]]]]) -> Iterator[T]:
    """Items of sources, each ``(start, load)`` sorted by ``start`` and loading ``(time, item)``
    pairs not earlier than ``start``, in time order (ties: the earlier source first), holding only
    the sources whose times overlap."""
    pending: list[tuple[int, int, int, T]] = []
    for order, (start, load) in enumerate(sources):
        while pending and pending[0][0] < start:
            yield heapq.heappop(pending)[3]
        for k, (t, item) in enumerate(sorted(load(), key=lambda pair: pair[0])):
            heapq.heappush(pending, (t, order, k, item))
    while pending:
        yield heapq.heappop(pending)[3]


class McapFile:
    """An MCAP file read within the bounds: the summary and metadata by the mcap library's
    seeking reader over a :class:`BoundedFile`, the messages chunk by chunk, each read within
    a fresh :class:`Budget` (checked against the summary first)."""

    def __init__(self, f: BinaryIO) -> None:
        self._file = BoundedFile(f)
        self._file.seek(0)  # the reader starts at the opening magic
        self._reader = SeekingReader(cast(BinaryIO, self._file), record_size_limit=self._file.size)

    def get_summary(self) -> Summary | None:
        """The summary section (``None``: the file has none).

        Raises:
            BoundsError: What it declares is beyond the file's budget.
        """
        summary = self._reader.get_summary()
        if summary is not None:
            Budget(self._file.size).declare(summary)
        return summary

    def _budget(self, summary: Summary | None) -> Budget:
        budget = Budget(self._file.size)
        if summary is not None:
            budget.declare(summary)
        return budget

    def iter_metadata(self) -> Iterator[Metadata]:
        """The metadata records the summary indexes."""
        return self._reader.iter_metadata()

    def records(self) -> Iterator[McapRecord]:
        """Every record in file order, each :class:`Chunk` followed by its records, the data
        section's CRC checked at its end. The summary's declarations are checked first where the
        file has a readable one (a file cut short has none: it is counted as it is read)."""
        try:
            summary = self._reader.get_summary()
        except (McapError, struct.error, ValueError):  # cut short or corrupt: the records tell how
            summary = None
        budget = self._budget(summary)
        self._file.seek(0)
        for record in StreamReader(cast(BinaryIO, self._file), emit_chunks=True, validate_crcs=True,
                                   record_size_limit=self._file.size).records:
            yield record
            if isinstance(record, Chunk):
                yield from chunk_records(record, budget)

    def iter_messages(self, topics: Iterable[str] | None = None, *,
                      log_time_order: bool = True) -> Iterator[MessageTuple]:
        """The messages of some topics (``None``: all), with their schema and channel: in log
        time order, or in file order. A file without chunk indexes is read from end to end, in
        file order.

        Raises:
            BoundsError: A chunk declares more than the bounds allow.
            McapError: A message's channel or schema is not in the summary, or a record is corrupt.
        """
        wanted = None if topics is None else set(topics)
        summary = self._reader.get_summary()
        if summary is None or not summary.chunk_indexes:
            yield from self._linear(wanted)
            return
        budget = self._budget(summary)
        chunks = [c for c in summary.chunk_indexes if wanted is None or not c.message_index_offsets
                  or any(summary.channels[i].topic in wanted for i in c.message_index_offsets if i in summary.channels)]
        if not log_time_order:
            for index in sorted(chunks, key=lambda c: c.chunk_start_offset):
                yield from (item for _, item in self._chunk_messages(index, summary, wanted, budget))
            return
        chunks.sort(key=lambda c: (c.message_start_time, c.chunk_start_offset))
        yield from _merged([(c.message_start_time, partial(self._chunk_messages, c, summary, wanted, budget))
                            for c in chunks])

    def _chunk_messages(self, index: ChunkIndex, summary: Summary, wanted: set[str] | None, budget: Budget
                        ) -> list[tuple[int, MessageTuple]]:
        """The wanted messages of one chunk, each with its log time."""
        self._file.seek(index.chunk_start_offset)
        stream = ReadDataStream(cast(BinaryIO, self._file))
        if stream.read1() != Opcode.CHUNK:
            raise McapError(f"no chunk at byte {index.chunk_start_offset:,}, where the chunk index puts one")
        stream.read8()  # the record's length: the chunk's own lengths are read within the file's end
        chunk = Chunk.read(stream)
        _check_chunk(chunk)
        if chunk.uncompressed_size != index.uncompressed_size:
            raise BoundsError(f"the chunk at byte {index.chunk_start_offset:,} declares {chunk.uncompressed_size:,} "
                              f"bytes uncompressed, its index {index.uncompressed_size:,}: refused unread")
        messages = []
        for record in chunk_records(chunk, budget):
            if isinstance(record, Message):
                schema, channel = _channel_of(summary, record)
                if wanted is None or channel.topic in wanted:
                    messages.append((record.log_time, (schema, channel, record)))
        return messages

    def _linear(self, wanted: set[str] | None) -> Iterator[MessageTuple]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in self.records():
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise McapError(f"a message of channel {record.channel_id}, which no channel record defines")
                if wanted is None or channel.topic in wanted:
                    yield schemas.get(channel.schema_id), channel, record


def _channel_of(summary: Summary, message: Message) -> tuple[Schema | None, Channel]:
    channel = summary.channels.get(message.channel_id)
    if channel is None:
        raise McapError(f"a message of channel {message.channel_id}, which the summary does not list")
    if channel.schema_id and channel.schema_id not in summary.schemas:
        raise McapError(f"{channel.topic}: schema {channel.schema_id} is not in the summary")
    return summary.schemas.get(channel.schema_id), channel
