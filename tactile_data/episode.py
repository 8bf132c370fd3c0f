"""The episode model: what every converter produces and every reader returns."""

from __future__ import annotations

import builtins
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

import numpy as np
import pandas as pd

from tactile_data.opencv import cv2, imdecode
from tactile_data.streams import is_frame_stream

__all__ = ["LABELS", "MAX_FRAME_PIXELS", "PHASES", "Episode", "Frame", "Note", "NoteKind", "declared_size",
           "is_frame_stream"]

PHASES = ("approach", "grasp", "lift")
LABELS = ("stable", "unstable")
NoteKind = Literal["info", "warning", "repair", "loss"]
NOTE_KINDS: tuple[NoteKind, ...] = get_args(NoteKind)
MAX_FRAME_PIXELS = 1 << 25  # 33.5 megapixels (8K video has 33.2): a frame declaring more is refused undecoded
JPEG_FRAME_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}  # SOF0..SOF15 (not DHT, JPG, DAC)
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@dataclass(frozen=True)
class Note:
    """One line of an episode's report: what conversion noticed, and of which kind.

    Attributes:
        text: The line, naming the file or stream.
        kind: ``info`` (counts, what was found), ``warning`` (something to check, the data are
            as recorded), ``repair`` (the data were mended: sorted, re-timed, glitches dropped) or
            ``loss`` (samples or frames that could not be kept). The CLI warns about all but ``info``.
    """

    text: str
    kind: NoteKind = "info"

    def __post_init__(self) -> None:
        if self.kind not in NOTE_KINDS:
            raise ValueError(f"note kind must be one of {', '.join(NOTE_KINDS)}, not {self.kind!r}")

    def __str__(self) -> str:
        return self.text if self.kind == "info" else f"{self.text} ({self.kind})"

    @property
    def needs_attention(self) -> bool:
        """Whether the note says more than what was found (the CLI warns about it)."""
        return self.kind != "info"

    def to_json(self) -> dict[str, str]:
        """The note as stored in an episode's files: ``{"kind": ..., "text": ...}``."""
        return {"kind": self.kind, "text": self.text}

    @classmethod
    def from_json(cls, value: Any) -> Note:
        """A note as stored; a bare string (episodes written before notes had kinds) is an info note.

        Raises:
            ValueError: Neither a ``{"kind", "text"}`` object of a known kind nor a string.
        """
        if isinstance(value, str):
            return cls(value)
        if isinstance(value, dict) and isinstance(value.get("text"), str):
            return cls(value["text"], value.get("kind", "info"))
        raise ValueError(f"not a report note: {value!r}")


def declared_size(data: bytes) -> tuple[int, int] | None:
    """The ``(height, width)`` that a JPEG or PNG image declares in its header, read without
    decoding it, as libjpeg finds it (``None``: neither, or no size before the image data)."""
    if data.startswith(PNG_SIGNATURE) and data[12:16] == b"IHDR":
        return int.from_bytes(data[20:24], "big"), int.from_bytes(data[16:20], "big")
    if not data.startswith(b"\xff\xd8"):
        return None
    at = 2
    while 0 <= at and at + 4 <= len(data):
        if data[at] != 0xFF:  # bytes between markers, which libjpeg skips too
            at = data.find(b"\xff", at)
            continue
        marker = data[at + 1]
        if marker == 0xFF or marker == 0x01 or 0xD0 <= marker <= 0xD7:  # fill byte, or a marker without length
            at += 1 if marker == 0xFF else 2
        elif marker in JPEG_FRAME_MARKERS:  # length, precision, height, width
            return (int.from_bytes(data[at + 5:at + 7], "big"), int.from_bytes(data[at + 7:at + 9], "big")
                    ) if at + 9 <= len(data) else None
        elif marker == 0xDA:  # the image data start before any frame header
            return None
        else:
            at += 2 + int.from_bytes(data[at + 2:at + 4], "big")
    return None


class Frame:
    """One tactile image, decoded on first use (``np.asarray(frame)``).

    Holds either an encoded image (``encoding="jpeg"`` or ``"png"``) or raw grayscale pixels
    (``encoding="mono8"`` with ``shape``).
    """

    __slots__ = ("data", "encoding", "shape")

    def __init__(self, data: bytes, encoding: str, shape: tuple[int, int] | None = None) -> None:
        self.data = data
        self.encoding = encoding
        self.shape = shape

    def to_numpy(self) -> np.ndarray:
        """Returns the image: uint8, ``[H, W]`` grayscale or ``[H, W, 3]`` BGR.

        Raises:
            ValueError: It does not decode, is no JPEG or PNG image, or declares more than
                :data:`MAX_FRAME_PIXELS` (refused before decoding: a few bytes may declare gigapixels).
        """
        if self.encoding == "mono8":
            assert self.shape is not None
            return np.frombuffer(self.data, np.uint8).reshape(self.shape)
        size = declared_size(self.data)
        if size is None:
            raise ValueError(f"cannot decode {self.encoding} frame of {len(self.data)} bytes (no JPEG or PNG header "
                             "with its size)")
        if size[0] * size[1] > MAX_FRAME_PIXELS:
            raise ValueError(f"a {self.encoding} frame of {len(self.data)} bytes declares {size[1]}x{size[0]} pixels, "
                             f"more than {MAX_FRAME_PIXELS:,}: refused undecoded")
        image = imdecode(self.data, cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"cannot decode {self.encoding} frame of {len(self.data)} bytes")
        return image

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        image = self.to_numpy()
        return image if dtype is None else image.astype(dtype)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Frame) and (self.data, self.encoding, self.shape) == (
            other.data,
            other.encoding,
            other.shape,
        )

    def __repr__(self) -> str:
        return f"Frame({self.encoding}, {len(self.data)} bytes)"


StreamSource = pd.DataFrame | Callable[[], pd.DataFrame]


@dataclass(eq=False)
class Episode:
    """One grasp: its labels, phases and streams.

    Attributes:
        episode_id: The trial folder's name (tabular sets: file stem and row).
        source: ``exo``, ``barrett``, ``robotiq`` or ``taxel-csv``.
        object: The grasped object, if known.
        label: ``"stable"``, ``"unstable"`` or ``None``.
        meta: The trial.json fields as given, plus derived values.
        phases: ``"approach" | "grasp" | "lift"`` -> ``(start_ns, end_ns)``, absolute times.
        phases_method: ``"manual"`` or ``"auto"`` (``None`` without phases).
        inputs: Input file name -> SHA-256, as converted.
        report: What conversion noticed (:class:`Note`), in order.
    """

    episode_id: str
    source: str
    object: str | None = None
    label: str | None = None
    meta: dict[str, Any] = field(default_factory=dict)
    phases: dict[str, tuple[int, int]] = field(default_factory=dict)
    phases_method: str | None = None
    inputs: dict[str, str] = field(default_factory=dict)
    report: list[Note] = field(default_factory=list)
    converter_version: str = ""
    sources: Mapping[str, StreamSource] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if self.label not in (None, *LABELS):
            raise ValueError(f"{self.episode_id}: label must be stable, unstable or None, not {self.label!r}")
        self._cache: dict[str, pd.DataFrame] = {}

    def __eq__(self, other: builtins.object) -> bool:  # the field `object` shadows the builtin here
        """Equal when the descriptive fields, the stream names and every stream's samples are."""
        if not isinstance(other, Episode):
            return NotImplemented
        fields = ("episode_id", "source", "object", "label", "meta", "phases", "phases_method", "inputs", "report",
                  "converter_version")
        return (all(getattr(self, f) == getattr(other, f) for f in fields)
                and list(self.sources) == list(other.sources)
                and all(self.stream(s).equals(other.stream(s)) for s in self.sources))

    __hash__ = None  # type: ignore[assignment]  # mutable

    @property
    def prototype(self) -> int | None:
        """The shape prototype from trial.json, if any."""
        value = self.meta.get("prototype")
        return None if value is None else int(value)

    @property
    def streams(self) -> list[str]:
        """The names of the streams this episode has (``phases`` included when annotated)."""
        return [*self.sources, *(["phases"] if self.phases else [])]

    def stream(self, name: str) -> pd.DataFrame:
        """Returns one stream as a DataFrame with a ``t_ns`` column, one row per sample (long-form
        streams, ``joints`` and ``taxels``: one row per joint or pad and sample).

        Frame streams have the columns ``t_ns``, ``frame`` and ``image`` (a :class:`Frame`,
        decoded lazily). ``phases`` has one row per phase. A stream read from a file carries the
        MCAP ``header.frame_id`` of its messages in ``df.attrs["frame_id"]`` (a converter sets it
        the same way to keep a bag's; absent, the stream's name is used).

        Raises:
            KeyError: The episode has no such stream.
        """
        if name == "phases" and self.phases:
            return pd.DataFrame(
                [(s, p, s, e, self.phases_method) for p, (s, e) in self.phases.items()],
                columns=["t_ns", "phase", "start_ns", "end_ns", "method"],
            )
        if name not in self._cache:
            if name not in self.sources:
                raise KeyError(f"episode {self.episode_id} has no stream {name!r} (has {self.streams})")
            source = self.sources[name]
            self._cache[name] = source if isinstance(source, pd.DataFrame) else source()
        return self._cache[name]

    @property
    def time_range(self) -> tuple[int, int] | None:
        """First and last sample time over all streams (``None`` for an empty episode)."""
        bounds = [
            (int(df["t_ns"].iloc[0]), int(df["t_ns"].iloc[-1]))
            for name in self.sources
            if len(df := self.stream(name))
        ]
        if not bounds:
            return None
        return min(b[0] for b in bounds), max(b[1] for b in bounds)
