"""Bulk decoding gives, message for message, what rosbags' deserialisers give (ROS1 and CDR of
either byte order), for every kind of field, whatever mix of layouts a topic holds."""

from __future__ import annotations

from dataclasses import fields
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

from tactile_data.ros import bulk_decode
from tactile_data.ros.bulk_decode import FEW, decode_columns
from tactile_data.ros.typestore import typestore

KITCHEN = "tactile_test/msg/Kitchen"
DEFINITION = """
std_msgs/Header header
bool flag
byte b
char c
int8 i8
uint8 u8
int16 i16
uint16 u16
int32 i32
uint32 u32
int64 i64
uint64 u64
float32 f32
float64 f64
string text
string[] words
string[2] pair
float64[3] fixed
float32[] f32s
float64[] f64s
uint8[] octets
int16[] i16s
tactile_msgs/TaxelPad[] pads
geometry_msgs/Vector3[2] vectors
float64 last
"""
SCALARS = {"b": "i1", "c": "u1", "i8": "i1", "u8": "u1", "i16": "i2", "u16": "u2", "i32": "i4", "u32": "u4",
           "i64": "i8", "u64": "u8"}
ARRAYS = {"f32s": "f4", "f64s": "f8", "octets": "u1", "i16s": "i2"}


def kitchen_store() -> Typestore:
    store = Typestore()
    store.register(typestore().fielddefs)
    store.register(get_types_from_msg(DEFINITION, KITCHEN))
    return store


STORE = kitchen_store()
text = st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=6)
# The parts of a message that shape its layout: strings and array lengths.
shapes = st.fixed_dictionaries({
    "frame_id": text, "text": text, "words": st.lists(text, max_size=3), "pair": st.lists(text, min_size=2, max_size=2),
    **{name: st.integers(0, 5) for name in ARRAYS}, "pads": st.lists(st.tuples(text, st.integers(0, 4)), max_size=3),
})


def kitchen(shape: dict[str, Any], rng: np.random.Generator) -> Any:
    """A message of ``shape`` with random numbers (NaN among the floats)."""
    types = STORE.types

    def number(dtype: str) -> Any:
        info = np.iinfo(dtype)
        return int(rng.integers(info.min, info.max, endpoint=True, dtype=dtype))

    def floats(n: int, dtype: str) -> np.ndarray:
        values = rng.normal(size=n).astype(dtype)
        values[rng.random(n) < 0.2] = np.nan
        return values

    stamp = types["builtin_interfaces/msg/Time"](sec=number("i4"), nanosec=number("u4"))
    arrays = {name: floats(shape[name], dtype) if dtype[0] == "f" else
              rng.integers(np.iinfo(dtype).min, np.iinfo(dtype).max, shape[name], dtype=dtype, endpoint=True)
              for name, dtype in ARRAYS.items()}
    return types[KITCHEN](
        header=types["std_msgs/msg/Header"](stamp=stamp, frame_id=shape["frame_id"]),
        flag=bool(rng.integers(2)), **{name: number(dtype) for name, dtype in SCALARS.items()},
        f32=float(floats(1, "f4")[0]), f64=float(floats(1, "f8")[0]), text=shape["text"], words=shape["words"],
        pair=shape["pair"], fixed=floats(3, "f8"), **arrays,
        pads=[types["tactile_msgs/msg/TaxelPad"](name=name, rows=number("u2"), cols=number("u2"),
                                                 values=floats(n, "f4"))
              for name, n in shape["pads"]],
        vectors=[types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z) for x, y, z in floats(6, "f8").reshape(2, 3)],
        last=float(floats(1, "f8")[0]),
    )


def same(a: Any, b: Any) -> bool:
    """Field for field equal, NaN equal to NaN, numpy and Python numbers alike."""
    if hasattr(a, "__dataclass_fields__"):
        return type(a) is type(b) and all(same(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))
    if isinstance(a, list):
        return isinstance(b, list) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, str):
        return a == b
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=np.asarray(a).dtype.kind == "f")


def serialise(msg: Any, encoding: str) -> bytes:
    if encoding == "ros1":
        return bytes(STORE.serialize_ros1(msg, KITCHEN))
    raw = bytes(STORE.serialize_cdr(msg, KITCHEN, little_endian=encoding == "cdr-le"))
    return raw


def deserialiser(encoding: str):  # noqa: ANN201
    return (lambda raw: STORE.deserialize_ros1(raw, KITCHEN)) if encoding == "ros1" else (
        lambda raw: STORE.deserialize_cdr(raw, KITCHEN))


def decode(raws: list[bytes], encoding: str) -> bulk_decode.Decoded:
    return decode_columns(raws, KITCHEN, STORE, "ros1" if encoding == "ros1" else "cdr", deserialiser(encoding))


@settings(deadline=None)
@given(layouts=st.lists(shapes, min_size=1, max_size=3),
       picks=st.lists(st.tuples(st.integers(0, 2), st.integers(1, FEW + 2)), min_size=1, max_size=8),
       encoding=st.sampled_from(["ros1", "cdr-le", "cdr-be"]), seed=st.integers(0, 2**32 - 1))
def test_every_message_decodes_as_rosbags_does(layouts, picks, encoding, seed):
    rng = np.random.default_rng(seed)
    shapes_used = [layouts[k % len(layouts)] for k, copies in picks for _ in range(copies)]
    raws = [serialise(kitchen(shape, rng), encoding) for shape in shapes_used]
    groups, unreadable = decode(raws, encoding)
    assert unreadable == 0
    index = np.concatenate([g.index for g in groups])
    assert sorted(index.tolist()) == list(range(len(raws)))  # each message once
    for g in groups:
        for k, i in enumerate(g.index):
            assert same(g.message_at(k), deserialiser(encoding)(raws[i]))
    # in bulk: a group per layout, but for lengths too few messages have (those go one by one)
    lengths = np.array([len(r) for r in raws])
    alone = sum(n for n in np.unique(lengths, return_counts=True)[1] if n < FEW)
    assert len(groups) <= len({repr(s) for s in shapes_used}) + alone


@pytest.mark.parametrize("encoding", ["ros1", "cdr-le"])
def test_one_layout_is_one_group_of_arrays(encoding):
    rng = np.random.default_rng(1)
    shape = {"frame_id": "hand", "text": "t", "words": ["a"], "pair": ["x", "y"], "f32s": 3, "f64s": 0, "octets": 2,
             "i16s": 1, "pads": [("p", 4)]}
    raws = [serialise(kitchen(shape, rng), encoding) for _ in range(50)]
    (group,), unreadable = decode(raws, encoding)
    assert unreadable == 0 and group.index.tolist() == list(range(50))
    assert group.message.pads[0].values.shape == (50, 4) and group.message.f64s.shape == (50, 0)
    assert group.message.header.stamp.sec.shape == (50,) and group.message.words == ["a"]


def test_take_keeps_the_messages_of_a_mask_field_for_field():
    rng = np.random.default_rng(4)
    shape = {"frame_id": "hand", "text": "t", "words": ["a", "b"], "pair": ["x", "y"], "f32s": 2, "f64s": 1,
             "octets": 3, "i16s": 0, "pads": [("p", 4), ("q", 1)]}
    raws = [serialise(kitchen(shape, rng), "cdr-le") for _ in range(2 * FEW)]
    (group,), _ = decode(raws, "cdr-le")
    keep = np.ones(len(raws), bool)
    keep[[0, 5, len(raws) - 1]] = False
    taken = group.take(keep)
    assert taken.index.tolist() == np.flatnonzero(keep).tolist()
    assert taken.message.pads[1].values.shape == (len(raws) - 3, 1)
    for k, i in enumerate(taken.index):
        assert same(taken.message_at(k), deserialiser("cdr-le")(raws[i]))


def test_a_message_rosbags_cannot_read_is_counted_and_the_rest_decode():
    rng = np.random.default_rng(2)
    shape = {"frame_id": "hand", "text": "", "words": [], "pair": ["", ""], "f32s": 1, "f64s": 1, "octets": 1,
             "i16s": 1, "pads": []}
    raws = [serialise(kitchen(shape, rng), "cdr-le") for _ in range(2 * FEW)]
    raws[2] = raws[2][:-9]  # cut short
    groups, unreadable = decode(raws, "cdr-le")
    assert unreadable == 1
    assert sorted(np.concatenate([g.index for g in groups]).tolist()) == [i for i in range(2 * FEW) if i != 2]


def test_a_message_whose_layout_differs_from_its_lengths_twin_decodes_on_its_own():
    """Same length, other strings: the bytes outside the numbers differ, so it is not taken
    for a message of the first layout."""
    rng = np.random.default_rng(3)
    base = {"frame_id": "ab", "text": "cd", "words": [], "pair": ["", ""], "f32s": 2, "f64s": 0, "octets": 0,
            "i16s": 0, "pads": []}
    frames = ["ab", "ba"] * FEW
    raws = [serialise(kitchen({**base, "frame_id": f}, rng), "ros1") for f in frames]
    assert len({len(r) for r in raws}) == 1
    groups, _ = decode(raws, "ros1")
    assert sorted(g.index.tolist() for g in groups) == [list(range(0, 2 * FEW, 2)), list(range(1, 2 * FEW, 2))]
    assert {g.message.header.frame_id for g in groups} == {"ab", "ba"}


def custom(definition: str, name: str = "tactile_test/msg/Custom") -> tuple[Typestore, str]:
    store = Typestore()
    store.register(typestore().fielddefs)
    store.register(get_types_from_msg(definition, name))
    return store, name


@pytest.mark.parametrize(("definition", "bulk"), [
    ("uint8 K=3\nstring NAME=hand\nfloat64 x\nuint8 a", True),  # constants are no fields of the bytes
    ("std_msgs/Empty e\nfloat32 x", True),  # an empty type: a placeholder byte in CDR, nothing in ROS1
    ("uint8 a\nstring[0] z\nuint8[4] b\nuint32 e", False),  # rosbags aligns a fixed array of length 0
])
@pytest.mark.parametrize("encoding", ["ros1", "cdr"])
def test_special_definitions_decode_as_rosbags_does(definition, bulk, encoding):
    store, name = custom(definition)
    cls = store.types[name]
    rng = np.random.default_rng(4)
    empty = "std_msgs/Empty" in definition
    values = {"x": lambda: float(rng.normal()), "a": lambda: 7, "b": lambda: rng.integers(0, 255, 4, dtype=np.uint8),
              "z": lambda: [], "e": store.types["std_msgs/msg/Empty"] if empty else lambda: int(rng.integers(2**32))}
    msgs = [cls(**{f: values[f]() for f, _ in store.fielddefs[name][1]}) for _ in range(2 * FEW)]
    ser = store.serialize_ros1 if encoding == "ros1" else store.serialize_cdr
    de = store.deserialize_ros1 if encoding == "ros1" else store.deserialize_cdr
    raws = [bytes(ser(m, name)) for m in msgs]
    groups, unreadable = decode_columns(raws, name, store, encoding, lambda raw: de(raw, name))
    assert unreadable == 0 and (len(groups) == 1) == bulk
    for g in groups:
        for k, i in enumerate(g.index):
            assert same(g.message_at(k), de(raws[i], name))
