"""Many messages of one fixed layout serialised at once (joint states, taxel arrays).

rosbags serialises one message object at a time. A long stream whose samples all share one
layout (the same joint names, the same pads and cell counts) has identical CDR bytes but for
the stamps and the numbers, so a template is laid out once and the numbers are copied into it
with numpy. The layout follows rosbags' CDR (little endian, alignment counted from the end of
the 4-byte encapsulation header, no alignment after an empty sequence's length); the tests
check the bytes against ``serialize_cdr``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np

__all__ = ["Template", "float_image_template", "joint_state_template", "taxel_array_template"]

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR, little endian


class Template:
    """One message's CDR bytes with the places of its numbers.

    Attributes:
        data: The bytes of a message whose numbers are all zero.
        slots: Name -> (offset, dtype, count) of each numeric array.
    """

    def __init__(self) -> None:
        self.data = bytearray(ENCAPSULATION)
        self.slots: dict[str, tuple[int, np.dtype, int]] = {}

    def _align(self, size: int) -> None:
        self.data += bytes(-(len(self.data) - len(ENCAPSULATION)) % size)

    def header(self, frame_id: str) -> None:
        self.slots["sec"] = (len(self.data), np.dtype("<i4"), 1)
        self.slots["nanosec"] = (len(self.data) + 4, np.dtype("<u4"), 1)
        self.data += bytes(8)
        self.string(frame_id)

    def uint(self, value: int, size: int) -> None:
        self._align(size)
        self.data += struct.pack({1: "<B", 2: "<H", 4: "<I"}[size], value)

    def string(self, text: str) -> None:
        encoded = text.encode() + b"\0"
        self.uint(len(encoded), 4)
        self.data += encoded

    def array(self, name: str, dtype: str, count: int) -> None:
        """A sequence of ``count`` numbers (its length, then its elements)."""
        self.uint(count, 4)
        kind = np.dtype(dtype)
        if count:
            self._align(kind.itemsize)
            self.slots[name] = (len(self.data), kind, count)
            self.data += bytes(kind.itemsize * count)

    def blob(self, name: str, dtype: str, count: int) -> None:
        """A ``uint8[]`` holding ``count`` numbers (its length in bytes, then their bytes)."""
        kind = np.dtype(dtype)
        self.uint(kind.itemsize * count, 4)  # a byte sequence needs no alignment: the numbers follow
        if count:
            self.slots[name] = (len(self.data), kind, count)
            self.data += bytes(kind.itemsize * count)

    def fill(self, t_ns: np.ndarray, arrays: dict[str, np.ndarray]) -> list[bytes]:
        """Returns one message per sample: ``t_ns`` [N] and, per slot, values [N, count]."""
        out = np.tile(np.frombuffer(bytes(self.data), np.uint8), (len(t_ns), 1))
        sec, nanosec = np.divmod(np.asarray(t_ns, np.int64), 1_000_000_000)
        for name, values in (("sec", sec[:, None]), ("nanosec", nanosec[:, None]), *arrays.items()):
            if name not in self.slots and np.size(values) == 0:
                continue  # an empty sequence: its length is all there is
            offset, kind, count = self.slots[name]
            block = np.ascontiguousarray(np.asarray(values).reshape(len(t_ns), count), kind)
            out[:, offset : offset + kind.itemsize * count] = block.view(np.uint8)
        return [row.tobytes() for row in out]


def joint_state_template(frame_id: str, names: Sequence[str],
                         fields: Sequence[str] = ("position", "velocity", "effort")) -> Template:
    """``sensor_msgs/msg/JointState`` with these joints; of position, velocity and effort, those
    in ``fields`` hold a value per joint, the others are empty (not measured)."""
    template = Template()
    template.header(frame_id)
    template.uint(len(names), 4)
    for name in names:
        template.string(name)
    for field in ("position", "velocity", "effort"):
        template.array(field, "<f8", len(names) if field in fields else 0)
    return template


def taxel_array_template(frame_id: str, pads: Sequence[tuple[str, int, int, int]]) -> Template:
    """``tactile_msgs/msg/TaxelArray`` with these pads: (name, rows, cols, number of values)."""
    template = Template()
    template.header(frame_id)
    template.uint(len(pads), 4)
    for k, (name, rows, cols, count) in enumerate(pads):
        template.string(name)
        template.uint(rows, 2)
        template.uint(cols, 2)
        template.array(f"values{k}", "<f4", count)
    return template


def float_image_template(frame_id: str, rows: int, cols: int) -> Template:
    """``sensor_msgs/msg/Image`` of ``rows`` × ``cols`` ``32FC1`` pixels (little endian), the
    slot ``pixels``."""
    template = Template()
    template.header(frame_id)
    template.uint(rows, 4)
    template.uint(cols, 4)
    template.string("32FC1")
    template.uint(0, 1)  # is_bigendian
    template.uint(4 * cols, 4)  # step
    template.blob("pixels", "<f4", rows * cols)
    return template
