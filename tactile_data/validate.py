"""Checks episodes and datasets against ``schemas/``, their CRCs and page checksums, and a convert
output's files against its manifests: every problem, one line each, naming the file.

Every file is checked even when another one cannot be read; bad file contents never raise.
"""

from __future__ import annotations

import os
import zlib
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import pyarrow as pa
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, McapRecord, Message, Metadata, Schema

from tactile_data.episode import PHASES
from tactile_data.errors import EpisodeFileError
from tactile_data.files import FileTooLarge, read_regular_bytes
from tactile_data.formats.dataset_card import CARD_FILE, card_text
from tactile_data.formats.episode_record import FIELDS, FieldError, decode_fields, field_problems, load_json
from tactile_data.formats.mcap_episode import (
    EPISODE_TOPICS,
    METADATA_NAME,
    mcap_errors,
    mcap_size,
    open_episode_file,
    topic_type,
)
from tactile_data.formats.mcap_records import McapFile
from tactile_data.formats.parquet_dataset import EPISODES_FILE, STREAMS_FILE, read_episode_rows, read_parquet
from tactile_data.formats.tables import table_problems, table_schema
from tactile_data.locate import Located
from tactile_data.manifest import STATE_DIR, output_problems, read_manifests
from tactile_data.phases import Signals
from tactile_data.ros.messages import ns_of
from tactile_data.ros.typestore import msgdef, typestore
from tactile_data.streams import (
    EPISODE_INFO,
    KINDS,
    STREAM_TABLES,
    TAXELS,
    find_kind,
    is_frame_stream,
    kind_of,
    table_of_stream,
)

PAD_IMAGE = TAXELS.views[0]

__all__ = ["validate", "validate_dataset", "validate_mcap", "validate_outputs"]

FOOTER_TAIL = 4 + 8  # the footer's summary CRC field and the closing magic
FOOTER_FIELDS = 1 + 8 + 8 + 8  # the footer's opcode, length and offsets: what its CRC covers without a summary


def validate(located: Located) -> list[str]:
    """Returns every problem found under a located PATH: its MCAP files, its dataset, and, for a
    convert output, its files against their manifests. Files are named relative to the output
    (or to PATH)."""
    out = located.output
    if out is not None and (out == located.root.parent or not (out / STATE_DIR).is_dir()):
        out = None  # PATH names episode files in it (checked alone), or it has no manifests to check against
    base = out or located.root
    problems = [p for path in located.mcaps for p in validate_mcap(path, _relative(path, base))]
    if located.dataset is not None:
        problems += validate_dataset(located.dataset, base)
    if out is not None:
        problems += validate_outputs(out)
    return problems


def _relative(path: Path, base: Path) -> str:
    return path.relative_to(base).as_posix() if path.is_relative_to(base) else path.name


def _unreadable(where: str, error: OSError) -> str:
    return f"{where}: cannot be read ({error.strerror or error})"


def _phase_problems(where: str, phases: dict[str, list[int]], *, span: tuple[int, int] | None = None,
                    method: str | None = None) -> list[str]:
    """Unknown, reversed or overlapping phases; with the recording's ``span`` (:func:`_recording`),
    phases outside it; with ``method`` ``"auto"``, gaps between them (the segmentation
    leaves none; manual phases keep the gaps their annotator left)."""
    problems = [f"{where}: unknown phase {name!r}" for name in sorted(set(phases) - set(PHASES))]
    bounds = [(p, phases[p]) for p in PHASES if p in phases]
    for phase, (start, end) in bounds:
        if start > end:
            problems.append(f"{where}: a phase ends before it starts ({start} > {end})")
        if span is not None and (start < span[0] or end > span[1]):
            problems.append(f"{where}: {phase} [{start}, {end}] lies outside the recording [{span[0]}, {span[1]}]")
    for (first, (_, end)), (second, (start, _)) in zip(bounds, bounds[1:]):
        if start < end:
            problems.append(f"{where}: phases overlap ({end} > {start})")
        elif start > end and method == "auto":
            problems.append(f"{where}: a gap of {start - end} ns between {first} and {second} (automatic phases "
                            "are contiguous)")
    return problems


# --- MCAP ------------------------------------------------------------------------------------

class _MessageChecks:
    """Counts, per kind, the messages without a channel or schema, that do not deserialise, whose
    times disagree, or that are out of time order."""

    def __init__(self) -> None:
        self.store = typestore()
        self.last: dict[str, int] = defaultdict(lambda: -1)
        self.last_in_file = -1
        self.bad: dict[str, int] = defaultdict(int)
        self.samples: tuple[int, int] | None = None  # the first and last sample time (the recording)

    def add(self, schema: Schema | None, channel: Channel | None, message: Message) -> None:
        if channel is None or schema is None:
            self.bad["no channel or schema for the messages' channel id" if channel is None
                     else f"{channel.topic}: no schema"] += 1
            return
        try:
            msg: Any = self.store.deserialize_cdr(message.data, schema.name)
        except Exception:  # noqa: BLE001 - any decoding failure is a finding
            self.bad[f"{channel.topic}: does not deserialise as {schema.name}"] += 1
            return
        stamp = ns_of(msg.header.stamp) if hasattr(msg, "header") else message.log_time
        if not message.log_time == message.publish_time == stamp:
            self.bad[f"{channel.topic}: log_time, publish_time and header.stamp differ"] += 1
        if message.log_time < self.last[channel.topic]:
            self.bad[f"{channel.topic}: messages out of time order"] += 1
        elif message.log_time < self.last_in_file:
            self.bad[f"{channel.topic}: messages out of time order with the file's other topics"] += 1
        self.last[channel.topic] = message.log_time
        self.last_in_file = max(self.last_in_file, message.log_time)
        if channel.topic not in EPISODE_TOPICS:
            first, last = self.samples or (message.log_time, message.log_time)
            self.samples = min(first, message.log_time), max(last, message.log_time)
        if schema.name == PAD_IMAGE.type and PAD_IMAGE.matches(channel.topic) and not _is_pad_image(msg):
            self.bad[f"{channel.topic}: not a 32FC1 little-endian image whose data fills height x step"] += 1
        if schema.name == EPISODE_INFO.type and (problem := _meta_json_problem(msg.meta_json)):
            self.bad[f"{channel.topic}: meta_json {problem}"] += 1

    def problems(self, name: str) -> list[str]:
        return [f"{name}: {what} ({count} messages)" for what, count in self.bad.items()]


def _meta_json_problem(text: str) -> str | None:
    """What is wrong with an ``EpisodeInfo``'s ``meta_json`` (``None``: a JSON object)."""
    try:
        value = load_json(text, "meta_json")
    except ValueError as error:
        return str(error).removeprefix("field meta_json ")
    return None if isinstance(value, dict) else "is not a JSON object"


def _is_pad_image(msg: Any) -> bool:
    """A taxel pad's heat map as CONTRACT §4 has it: ``32FC1``, little endian, rows of 4 bytes a cell."""
    return (msg.encoding == "32FC1" and msg.is_bigendian == 0 and msg.step == 4 * msg.width
            and len(msg.data) == msg.height * msg.step)


@dataclass
class _McapScan:
    """What one pass over every record of an MCAP file found."""

    profile: str | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: list[dict[str, str]] = field(default_factory=list)
    chunk_indexes: int = 0
    unchecked_chunks: int = 0
    overlapping_chunks: int = 0
    chunks_end: int = -1  # the latest message time of the chunks so far
    data_crc: int = 0
    footer: Footer | None = None
    messages: _MessageChecks = field(default_factory=_MessageChecks)

    def add(self, record: McapRecord) -> None:
        if isinstance(record, Chunk):
            self.unchecked_chunks += record.uncompressed_crc == 0
            self.overlapping_chunks += record.message_start_time < self.chunks_end
            self.chunks_end = max(self.chunks_end, record.message_end_time)
        elif isinstance(record, Message):
            channel = self.channels.get(record.channel_id)
            self.messages.add(self.schemas.get(channel.schema_id) if channel else None, channel, record)
        elif isinstance(record, Header):
            self.profile = record.profile
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Metadata) and record.name == METADATA_NAME:
            self.metadata.append(record.metadata)
        elif isinstance(record, ChunkIndex):
            self.chunk_indexes += 1
        elif isinstance(record, DataEnd):
            self.data_crc = record.data_section_crc
        elif isinstance(record, Footer):
            self.footer = record


def _scan_mcap(f: BinaryIO) -> _McapScan:
    """Reads every record within the bounds, checking the chunk and data-section CRCs as it goes."""
    scan = _McapScan()
    mcap_size(f)
    for record in McapFile(f).records():
        scan.add(record)
    return scan


def _summary_crc_matches(f: BinaryIO, footer: Footer) -> bool:
    end = os.fstat(f.fileno()).st_size - FOOTER_TAIL
    f.seek(footer.summary_start or end - FOOTER_FIELDS)
    return zlib.crc32(f.read(end - f.tell())) == footer.summary_crc


def _crc_problems(name: str, f: BinaryIO, scan: _McapScan) -> list[str]:
    assert scan.footer is not None  # the scan ends at the footer
    if scan.footer.summary_crc and not _summary_crc_matches(f, scan.footer):
        return [f"{name}: summary CRC mismatch: the file is corrupt"]
    unchecked = [part for part, missing in (("the data section", not scan.data_crc),
                                            (f"{scan.unchecked_chunks} chunk(s)", scan.unchecked_chunks),
                                            ("the summary", not scan.footer.summary_crc)) if missing]
    if unchecked:
        return [f"{name}: no CRC for {', '.join(unchecked)}: corruption there cannot be detected "
                "(convert again with --overwrite)"]
    return []


def validate_mcap(path: Path, name: str | None = None) -> list[str]:
    """Checks one MCAP episode: its CRCs (chunks, data section, summary), profile, schemas,
    messages, times and metadata record.

    Args:
        path: The file.
        name: How problems name it (default: its file name).
    """
    name = name or path.name
    try:
        with open_episode_file(path) as f, mcap_errors(path):
            scan = _scan_mcap(f)
            problems = _crc_problems(name, f, scan)
    except EpisodeFileError as error:
        return [f"{name}: {error.problem}"]
    except OSError as error:
        return [_unreadable(name, error)]
    if scan.profile != "ros2":
        problems.append(f"{name}: profile is {scan.profile!r}, not 'ros2'")
    if not scan.chunk_indexes:
        problems.append(f"{name}: no summary with chunk indexes")
    if scan.overlapping_chunks:
        problems.append(f"{name}: {scan.overlapping_chunks} chunk(s) overlap earlier ones in time (message order "
                        "in the file is not time order)")
    problems += _schema_definition_problems(name, scan)
    problems += scan.messages.problems(name)
    if not scan.metadata:
        return [*problems, f"{name}: no {METADATA_NAME} metadata record"]
    return problems + _metadata_problems(name, path.stem, scan.metadata[0], scan.messages.samples)


def _schema_definition_problems(name: str, scan: _McapScan) -> list[str]:
    problems = []
    store = typestore()
    for schema in scan.schemas.values():
        if schema.encoding != "ros2msg":
            problems.append(f"{name}: schema {schema.name} is {schema.encoding!r}, not ros2msg")
        elif schema.name not in store.types:
            problems.append(f"{name}: schema {schema.name} is not a ROS 2 or tactile_msgs type")
        elif schema.data.decode() != msgdef(schema.name):
            problems.append(f"{name}: schema {schema.name} differs from its definition in schemas/")
    for channel in scan.channels.values():
        if channel.message_encoding != "cdr":
            problems.append(f"{name}: {channel.topic} is {channel.message_encoding!r}, not cdr")
        expected = topic_type(channel.topic)
        carried = scan.schemas.get(channel.schema_id)
        if expected is not None and carried is not None and carried.name != expected:
            problems.append(f"{name}: {channel.topic} carries {carried.name}, not {expected}")
    return problems


def _metadata_problems(name: str, stem: str, fields: dict[str, str], samples: tuple[int, int] | None) -> list[str]:
    """The metadata record's fields as its readers check them (every one, not the first), the
    episode id against the file name, and the phases against each other and the recording
    (``samples``: its first and last sample time)."""
    missing = [f for f in (*FIELDS, "prototype", "content_hash") if f not in fields]
    if missing:
        return [f"{name}: metadata record lacks {', '.join(missing)}"]
    values, problems = decode_fields(fields)
    problems += field_problems(values)
    if problems:
        return [f"{name}: metadata record: {problem}" for problem in problems]
    if values["episode_id"] != stem:
        problems.append(f"{name}: episode_id {values['episode_id']!r} does not match the file name")
    span = _recording(samples, values["meta"].get("start_time_ns"))
    return problems + _phase_problems(name, values["phases"], span=span, method=values["phases_method"])


def _recording(samples: tuple[int, int] | None, start_time_ns: object) -> tuple[int, int] | None:
    """The recording's span as convert and annotate segment it (:meth:`Signals.started_at`): its
    first and last sample, starting at trial.json's ``start_time_ns`` (kept in the episode's
    meta) when that is earlier."""
    if samples is None:
        return None
    start = start_time_ns if isinstance(start_time_ns, int) and not isinstance(start_time_ns, bool) else None
    span = Signals(*samples).started_at(start)
    return span.start_ns, span.end_ns


def _start_time_of(meta_json: object) -> object:
    """The ``start_time_ns`` of an episode row's ``meta_json`` (``None``: none that can be read)."""
    try:
        meta = load_json(meta_json, "meta_json")
    except FieldError:
        return None
    return meta.get("start_time_ns") if isinstance(meta, dict) else None


# --- Parquet ---------------------------------------------------------------------------------

def _extra_columns(where: str, table: str, actual: pa.Schema) -> list[str]:
    extra = set(actual.names) - set(table_schema(table).names)
    return [f"{where}: columns not in schemas/tables/{table}.json: {', '.join(sorted(extra))}"] if extra else []


def _read_table(path: Path, table: str, where: str) -> tuple[pa.Table | None, list[str]]:
    """Reads a whole table file and checks it as its readers do (:func:`table_problems`), and
    for columns beyond its layout; the table is ``None`` when it cannot be read or has problems."""
    try:
        data = read_parquet(path)
    except EpisodeFileError as error:
        return None, [f"{where}: {error.problem}"]
    except FileNotFoundError:
        return None, [f"{where}: missing (run convert again)"]
    except OSError as error:
        return None, [_unreadable(where, error)]
    data, problems = table_problems(data, table)
    problems = [f"{where}: {p}" for p in problems] + _extra_columns(where, table, data.schema)
    return (None if problems else data), problems


def _episode_row_problems(where: str, rows: list[dict[str, Any]]) -> list[str]:
    """The phases of each row against each other and its recording, as for its MCAP file (ids,
    labels and types are :func:`table_problems`')."""
    problems = []
    for row in rows:
        phases = {p: [row[f"{p}_start_ns"], row[f"{p}_end_ns"]] for p in PHASES if row[f"{p}_start_ns"] is not None}
        samples = None if row["start_ns"] is None or row["end_ns"] is None else (row["start_ns"], row["end_ns"])
        span = _recording(samples, _start_time_of(row["meta_json"]))
        problems += _phase_problems(f"{where}: {row['episode_id']}", phases, span=span, method=row["phases_method"])
    return problems


@dataclass
class _Held:
    """What one episode's files of the stream tables hold of one stream."""

    count: int
    start_ns: int | None
    end_ns: int | None


def _stream_table_problems(where: str, table: str, episode_id: str, data: pa.Table,
                           held: dict[tuple[str, str], _Held]) -> list[str]:
    """Checks one episode's file of a stream table; records what it holds of each stream."""
    df = data.to_pandas()
    problems = [f"{where}: holds rows of other episodes"] if set(df["episode_id"]) - {episode_id} else []
    kind = next(k for k in KINDS if k.table == table)
    for stream, part in df.groupby("stream", sort=True) if kind.frames else [(table, df)]:
        stream = str(stream)
        if kind.frames and not is_frame_stream(stream):
            problems.append(f"{where}: {stream!r} in column stream is not a frame stream (tactip_<k>)")
            continue
        t = part["t_ns"].to_numpy()
        if np.any(np.diff(t) < 0):
            problems.append(f"{where}: {stream} t_ns is not sorted")
        count = part["t_ns"].nunique() if kind.sample_key else len(part)
        held[episode_id, stream] = _Held(count, int(t.min()) if len(t) else None, int(t.max()) if len(t) else None)
    return problems


def _streams_problems(where: str, rows: list[dict[str, Any]], ids: set[str] | None) -> list[str]:
    """Checks the rows of ``streams.parquet`` on their own (``ids``: the episodes table's, if read)."""
    problems = []
    seen: set[tuple[str, str]] = set()
    for row in rows:
        at = f"{where}: {row['episode_id']} {row['stream']}"
        kind = kind_of(row["stream"])  # a stream name: table_problems checked it
        if (row["episode_id"], row["stream"]) in seen:
            problems.append(f"{at}: listed twice")
        seen.add((row["episode_id"], row["stream"]))
        if row["kind"] != kind.name:
            problems.append(f"{at}: kind is {row['kind']!r}, not {kind.name!r}")
        if ids is not None and row["episode_id"] not in ids:
            problems.append(f"{at}: episode {row['episode_id']} is not in {EPISODES_FILE}")
    return problems


def _count_problems(where: str, listed: list[dict[str, Any]], held: dict[tuple[str, str], _Held],
                    unread: set[tuple[str, str]], prefix: str) -> list[str]:
    """Compares the streams that ``streams.parquet`` lists with what the stream tables hold, both
    ways (``prefix``: how problems name the dataset folder)."""
    problems = []
    listing = {(r["episode_id"], r["stream"]): r for r in listed}
    for (episode_id, stream), row in sorted(listing.items()):
        kind = find_kind(stream)
        if kind is None or kind.table is None or (episode_id, kind.table) in unread:
            continue
        have = held.get((episode_id, stream), _Held(0, None, None))
        table = f"{prefix}{kind.table}/{episode_id}.parquet"
        if have.count != row["count"]:
            problems.append(f"{where}: {episode_id} lists {row['count']} {stream} samples, {table} holds {have.count}")
        elif (have.start_ns, have.end_ns) != (row["start_ns"], row["end_ns"]):
            problems.append(f"{where}: {episode_id} {stream} spans {row['start_ns']}..{row['end_ns']}, {table} holds "
                            f"{have.start_ns}..{have.end_ns}")
    for episode_id, stream in sorted(held.keys() - listing.keys()):
        table = f"{prefix}{table_of_stream(stream)}/{episode_id}.parquet"
        problems.append(f"{table}: holds {held[episode_id, stream].count} {stream} samples of {episode_id}, "
                        f"which {where} does not list")
    return problems


def _card_problems(root: Path, base: Path, rows: list[dict[str, Any]]) -> list[str]:
    where = _relative(root / CARD_FILE, base)
    expected = card_text(rows, root).encode()
    try:
        text = read_regular_bytes(root / CARD_FILE, len(expected))
    except FileNotFoundError:
        return [f"{where}: missing (the dataset card; run convert again)"]
    except FileTooLarge:
        text = b""
    except OSError as error:  # NotRegularFile: a FIFO
        return [_unreadable(where, error)]
    if text != expected:
        return [f"{where}: differs from the card of this dataset's tables (changed or corrupt; convert writes "
                "it again)"]
    return []


def validate_dataset(root: Path, base: Path | None = None) -> list[str]:
    """Checks a Parquet dataset: that every file is a regular file and reads whole (page checksums
    included), every table as its readers check it (:func:`table_problems`: columns and types,
    ids, labels, JSON fields, pad grids, image sizes) and for columns beyond its layout, keys, the
    streams that ``streams.parquet`` lists against what the stream tables hold (sample counts and
    time spans, both ways), phases, and the dataset card.

    Args:
        root: The ``dataset/`` folder.
        base: The folder that problems name files relative to (default: ``root``).
    """
    base = base or root
    where = _relative(root / EPISODES_FILE, base)
    episodes, problems = _read_table(root / EPISODES_FILE, "episodes", where)
    rows = episodes.to_pylist() if episodes is not None else None
    ids = {r["episode_id"] for r in rows} if rows is not None else None
    if rows is not None:
        problems += _episode_row_problems(where, rows)
    streams_where = _relative(root / STREAMS_FILE, base)
    streams, streams_problems = _read_table(root / STREAMS_FILE, "streams", streams_where)
    problems += streams_problems
    listed = streams.to_pylist() if streams is not None else None
    if listed is not None:
        problems += _streams_problems(streams_where, listed, ids)
    held: dict[tuple[str, str], _Held] = {}
    unread: set[tuple[str, str]] = set()
    for table in STREAM_TABLES:
        for path in sorted(p for p in (root / table).glob("*.parquet") if not p.name.startswith(".")):
            at = _relative(path, base)
            data, table_problems = _read_table(path, table, at)
            problems += table_problems
            if data is None:
                unread.add((path.stem, table))
                continue
            problems += _stream_table_problems(at, table, path.stem, data, held)
            if ids is not None and path.stem not in ids:
                problems.append(f"{at}: episode {path.stem} is not in {EPISODES_FILE}")
    if listed is not None:
        prefix = "" if root == base else f"{_relative(root, base)}/"
        problems += _count_problems(streams_where, listed, held, unread, prefix)
    if rows is not None and listed is not None:
        by_episode: dict[str, list[dict[str, Any]]] = defaultdict(list)
        for row in listed:
            by_episode[row["episode_id"]].append({k: v for k, v in row.items() if k != "episode_id"})
        problems += _card_problems(root, base, [{**r, "streams": by_episode.get(r["episode_id"], [])} for r in rows])
    return problems


# --- manifests -------------------------------------------------------------------------------

def _episode_files(out: Path) -> Iterable[Path]:
    """The per-episode files of a convert output: ``episodes/*.mcap`` and ``dataset/<table>/*.parquet``."""
    folders = [(out / "episodes", "*.mcap"), *((out / "dataset" / t, "*.parquet") for t in STREAM_TABLES)]
    return sorted(p for folder, pattern in folders for p in folder.glob(pattern) if not p.name.startswith("."))


def validate_outputs(out: Path) -> list[str]:
    """Checks a convert output against its manifests: every listed output's size and SHA-256,
    the episodes table's rows, manifests that cannot be read, and episode files that no manifest
    lists."""
    manifests = read_manifests(out)
    readable = {m["episode_id"] for m in manifests}
    unreadable = {p.stem for p in (out / STATE_DIR).glob("*.json") if not p.name.startswith(".")} - readable
    problems = [f"{STATE_DIR}/{stem}.json: unreadable or malformed manifest (run convert again)"
                for stem in sorted(unreadable)]
    for manifest in manifests:
        problems += output_problems(out, manifest, rehash=True)
    listed = {rel for manifest in manifests for rel in manifest["outputs"]}
    for path in _episode_files(out):
        rel = path.relative_to(out).as_posix()
        if rel not in listed and path.stem not in unreadable:
            problems.append(f"{rel}: not listed in any manifest: not written by convert into this output "
                            "(remove it), or left by an interrupted run (run convert again)")
    return problems + _episode_table_problems(out, manifests, unreadable)


def _episode_table_problems(out: Path, manifests: list[dict[str, Any]], unreadable: set[str]) -> list[str]:
    """Compares ``dataset/episodes.parquet`` with the rows that the manifests of its episodes record."""
    where = f"dataset/{EPISODES_FILE}"
    expected = {m["episode_id"]: m["row"] for m in manifests if "parquet" in m["formats"]}
    if not (out / "dataset" / EPISODES_FILE).exists():
        return [f"{where}: missing (the manifests list {len(expected)} episodes in Parquet)"] if expected else []
    try:
        actual = {row["episode_id"]: row for row in read_episode_rows(out / "dataset")}
    except (OSError, ValueError):  # unreadable or missing streams.parquet: validate_dataset reports it
        return []
    columns = table_schema("episodes").names
    problems = []
    for episode_id in sorted(expected.keys() - actual.keys()):
        problems.append(f"{where}: lacks {episode_id}, which its manifest lists (run convert again)")
    for episode_id in sorted(actual.keys() - expected.keys() - unreadable):
        problems.append(f"{where}: {episode_id} has no Parquet episode in any manifest "
                        "(a stale row? run convert again)")
    for episode_id in sorted(actual.keys() & expected.keys()):
        differ = [c for c in columns if not _same(actual[episode_id].get(c), expected[episode_id].get(c))]
        if differ:
            problems.append(f"{where}: the row of {episode_id} differs from its manifest in {', '.join(differ)}")
        if actual[episode_id]["streams"] != expected[episode_id].get("streams"):
            problems.append(f"dataset/{STREAMS_FILE}: the streams of {episode_id} differ from its manifest "
                            "(run convert again)")
    return problems


def _same(a: object, b: object) -> bool:
    return a == b or (a != a and b != b)  # NaN is NaN
