"""Many messages of one topic deserialised at once, into columns (the inverse of
:mod:`tactile_data.ros.bulk_encode`).

rosbags deserialises one message at a time, which costs about as much as reading the bag. The
messages of a topic nearly always share one layout (the same frame id, joint names, pad names
and array lengths), so their numbers sit at the same byte offsets. The layout of one message is
worked out from its type's definition, and every message of the same length whose other bytes
are that message's is decoded by numpy in one go; the rest get layouts of their own (a few) or
are deserialised one by one by rosbags, as are lengths that few messages have. Layouts are
those of ROS1 (little endian, no alignment) and CDR (either byte order, each number aligned to
its size from the end of the 4-byte encapsulation header); types where rosbags lays out bytes
otherwise (fixed arrays of length 0) are left to rosbags, and the first and the last message of
each layout are checked against rosbags' own result.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace
from typing import Any, Literal, NamedTuple

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.serde import SerdeError

__all__ = ["Columns", "Decoded", "decode_columns"]

Encoding = Literal["ros1", "cdr"]
SIZES = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2, "uint16": 2, "int32": 4,
         "uint32": 4, "int64": 8, "uint64": 8, "float32": 4, "float64": 8}
DTYPES = {"bool": "?", "byte": "i1", "char": "u1", "int8": "i1", "uint8": "u1", "int16": "i2", "uint16": "u2",
          "int32": "i4", "uint32": "u4", "int64": "i8", "uint64": "u8", "float32": "f4", "float64": "f8"}
CDR_HEADER = 4
CDR_TAIL = 3  # padding a CDR message may end with
LAYOUTS_PER_LENGTH = 4  # layouts tried per message length before the rest go one by one
FEW = 8  # a message length that fewer messages have goes one by one
ROS1_PLACEHOLDER = "structure_needs_at_least_one_member"  # an empty ROS 2 type's field, absent in ROS1


@dataclass(frozen=True)
class Columns:
    """Messages of one layout.

    Attributes:
        index: Their positions among the messages decoded.
        message: A message of their type whose numbers are numpy arrays over them: a number
            field ``[m]``, an array field ``[m, count]``; strings are the same in all of them.
    """

    index: np.ndarray
    message: Any

    def message_at(self, k: int) -> Any:
        """The ``k``-th of these messages on its own (numbers as numpy scalars and arrays)."""
        return _pick(self.message, k)

    def take(self, keep: np.ndarray) -> Columns:
        """These messages where the boolean mask ``keep`` is true, as one group."""
        return Columns(self.index[keep], _pick(self.message, keep))


def _fields(message: Any) -> list[str]:
    """The fields of a rosbags message (not its constants, which are class variables)."""
    return [f.name for f in fields(message) if not str(f.type).startswith("ClassVar")]


def _is_message(value: Any) -> bool:
    return hasattr(value, "__dataclass_fields__")


def _pick(value: Any, k: int | np.ndarray) -> Any:
    if isinstance(value, np.ndarray):
        return value[k]
    if isinstance(value, list) and value and not isinstance(value[0], str):
        return [_pick(v, k) for v in value]
    if _is_message(value):
        return replace(value, **{name: _pick(getattr(value, name), k) for name in _fields(value)})
    return value


class Decoded(NamedTuple):
    """The messages of a topic by layout, and how many of them rosbags could not deserialise."""

    groups: list[Columns]
    unreadable: int


class UnsupportedLayout(Exception):
    """A type this module does not lay out (wide strings, float128) or bytes that do not fit."""


# A plan says where a message's values are: ("number", offset, dtype, count or None for a
# scalar), ("value", the value), ("zero",) for the placeholder of an empty type (not in ROS1's
# bytes), ("message", class, [(field, plan)]), ("messages", [plans]).
Plan = tuple[Any, ...]


class _Layout:
    """Lays out one serialised message of a type: where its numbers are."""

    def __init__(self, store: Any, raw: bytes, encoding: Encoding) -> None:
        self.store, self.raw, self.ros1 = store, raw, encoding == "ros1"
        self.numbers = np.zeros(len(raw), bool)  # the bytes that hold numbers
        self.order, self.pos = "<", 0
        if not self.ros1:
            if raw[:2] not in (b"\x00\x00", b"\x00\x01"):
                raise UnsupportedLayout("not a CDR message")
            self.order, self.pos = ("<" if raw[1] else ">"), CDR_HEADER

    def plan(self, typename: str) -> Plan:
        """The plan of a whole message; every byte must be accounted for."""
        plan = self._message(typename)
        slack = len(self.raw) - self.pos
        if slack < 0 or slack > (0 if self.ros1 else CDR_TAIL):
            raise UnsupportedLayout(f"{slack} bytes left over")
        return plan

    def _align(self, size: int) -> None:
        if not self.ros1:
            self.pos += -(self.pos - CDR_HEADER) % size

    def _uint32(self) -> int:
        self._align(4)
        if self.pos + 4 > len(self.raw):
            raise UnsupportedLayout("message too short")
        value = int.from_bytes(self.raw[self.pos:self.pos + 4], "little" if self.order == "<" else "big")
        self.pos += 4
        return value

    def _string(self) -> str:
        length = self._uint32()
        text = self.raw[self.pos:self.pos + length - (0 if self.ros1 else 1)]
        self.pos += length
        if self.pos > len(self.raw):
            raise UnsupportedLayout("message too short")
        return text.decode()

    def _numbers(self, base: str, count: int | None) -> Plan:
        size = SIZES[base]
        if count != 0:
            self._align(size)
        offset, width = self.pos, size * (1 if count is None else count)
        self.pos += width
        if self.pos > len(self.raw):
            raise UnsupportedLayout("message too short")
        self.numbers[offset:self.pos] = True
        return ("number", offset, np.dtype(self.order + DTYPES[base]), count)

    def _message(self, typename: str) -> Plan:
        entries = [(name, ("zero",) if self.ros1 and name == ROS1_PLACEHOLDER else self._field(desc))
                   for name, desc in self.store.fielddefs[typename][1]]
        return ("message", self.store.types[typename], entries)

    def _field(self, desc: Any) -> Plan:
        kind, args = desc
        if kind == Nodetype.NAME:
            return self._message(args)
        if kind == Nodetype.BASE:
            return self._element(desc, None)
        element, length = args
        if kind == Nodetype.ARRAY and length == 0:
            raise UnsupportedLayout("a fixed array of length 0 (rosbags aligns it as if it held elements)")
        return self._element(element, length if kind == Nodetype.ARRAY else self._uint32(), listed=True)

    def _element(self, desc: Any, count: int | None, listed: bool = False) -> Plan:
        """``count`` elements of ``desc`` (one, unlisted, for ``None``)."""
        kind, args = desc
        if kind == Nodetype.NAME:
            return ("messages", [self._message(args) for _ in range(count or 0)])
        base = args[0]
        if base == "string":
            strings = [self._string() for _ in range(1 if count is None else count)]
            return ("value", strings if listed else strings[0])
        if base not in SIZES:
            raise UnsupportedLayout(f"no layout for {base}")
        return self._numbers(base, count)


def _build(plan: Plan, matrix: np.ndarray) -> Any:
    """The values of a plan over the messages in ``matrix`` (one row of bytes each)."""
    kind = plan[0]
    if kind == "number":
        _, offset, dtype, count = plan
        width = dtype.itemsize * (1 if count is None else count)
        values = np.ascontiguousarray(matrix[:, offset:offset + width]).view(dtype).reshape(len(matrix), -1)
        values = values.astype(dtype.newbyteorder("="), copy=False)
        return values[:, 0] if count is None else values
    if kind == "value":
        return plan[1]
    if kind == "zero":
        return np.zeros(len(matrix), np.uint8)
    if kind == "messages":
        return [_build(p, matrix) for p in plan[1]]
    _, cls, entries = plan
    return cls(**{name: _build(p, matrix) for name, p in entries})


def _lift(value: Any) -> Any:
    """A deserialised message as the columns of one message."""
    if isinstance(value, np.ndarray):
        return value[None]
    if isinstance(value, bool | int | float):
        return np.array([value])
    if isinstance(value, str) or (isinstance(value, list) and all(isinstance(v, str) for v in value)):
        return value
    if isinstance(value, list):
        return [_lift(v) for v in value]
    return replace(value, **{name: _lift(getattr(value, name)) for name in _fields(value)})


def _equal(a: Any, b: Any) -> bool:
    """Columns equal value for value (NaN equals NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape:
            return False
        both_nan = (np.isnan(a) & np.isnan(b)) if a.dtype.kind == b.dtype.kind == "f" else False
        return bool(np.all((a == b) | both_nan))
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    if _is_message(a) and type(a) is type(b):
        return all(_equal(getattr(a, name), getattr(b, name)) for name in _fields(a))
    return bool(a == b)


def _one_layout(raws: Sequence[bytes], members: np.ndarray, typename: str, store: Any, encoding: Encoding,
                deserialize: Callable[[bytes], Any]) -> tuple[Columns, np.ndarray] | None:
    """Decodes the members (messages of one length) that share the first one's layout; returns
    them and the mask of those that do, or ``None`` when that layout cannot be worked out or
    does not decode its first and last message as rosbags does."""
    first = raws[members[0]]
    try:
        layout = _Layout(store, bytes(first), encoding)
        plan = layout.plan(typename)
    except (UnsupportedLayout, UnicodeDecodeError):
        return None
    matrix = np.frombuffer(b"".join([raws[i] for i in members]), np.uint8).reshape(len(members), -1)
    fixed = np.flatnonzero(~layout.numbers)
    same = (matrix[:, fixed] == matrix[0, fixed]).all(axis=1)
    last = int(np.flatnonzero(same)[-1])
    try:
        checked = all(_equal(_build(plan, matrix[[k]]), _lift(deserialize(raws[members[k]]))) for k in {0, last})
    except SerdeError:
        return None
    if not checked:
        return None
    return Columns(members[same], _build(plan, matrix if same.all() else matrix[same])), same


def decode_columns(raws: Sequence[bytes], typename: str, store: Any, encoding: Encoding,
                   deserialize: Callable[[bytes], Any]) -> Decoded:
    """Deserialises messages of one type into groups of one layout each.

    Args:
        raws: The serialised messages.
        typename: Their type, as ``store`` defines it.
        store: The typestore that defines the type (the bag's).
        encoding: ``"ros1"`` or ``"cdr"``.
        deserialize: rosbags' deserialiser of one message of the type (checks each layout and
            decodes the messages that fit none).
    """
    lengths = np.fromiter(map(len, raws), np.int64, len(raws))
    _, inverse, counts = np.unique(lengths, return_inverse=True, return_counts=True)
    by_length = np.split(np.argsort(inverse, kind="stable"), np.cumsum(counts)[:-1]) if len(raws) else []
    groups: list[Columns] = []
    unreadable = 0
    for left in by_length:
        for _ in range(LAYOUTS_PER_LENGTH if len(left) >= FEW else 0):
            decoded = _one_layout(raws, left, typename, store, encoding, deserialize) if len(left) else None
            if decoded is None:
                break
            groups.append(decoded[0])
            left = left[~decoded[1]]
        for i in left:
            try:
                groups.append(Columns(np.array([i]), _lift(deserialize(raws[i]))))
            except SerdeError:
                unreadable += 1
    return Decoded(groups, unreadable)
