"""Small bags for the tests, written with the synthesisers' bag writer (tactile_data.synth.bags).

For the bag, Barrett and Robotiq tests (``from bagtools import ...``), in place of helpers defined
in a test module: records of ``(topic, type, bag time ns, message)``, :func:`write_bag` for every
kind of bag, headers and joint states of our typestore, and a typestore with a custom type.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

from conftest import T0
from tactile_data.ros.typestore import typestore
from tactile_data.synth.bags import KINDS, BagWriter, Record, header, write_bag

__all__ = ["CUSTOM", "JOINT_STATE", "KINDS", "T0", "BagWriter", "Record", "bag_path", "custom_store", "joint_state",
           "joints_records", "stamp", "write_bag"]

JOINT_STATE = "sensor_msgs/msg/JointState"
CUSTOM = "custom_msgs/msg/Grip"


def stamp(t_ns: int, store: Typestore | None = None, frame_id: str = "hand") -> Any:
    """A ``std_msgs/msg/Header`` stamped ``t_ns``."""
    return header(t_ns, frame_id, store=store)


def joint_state(t_ns: int, names: list[str], position: Iterable[float], effort: Iterable[float] | None = None,
                stamped: bool = True) -> Any:
    """A ``sensor_msgs/msg/JointState`` (no velocity; ``stamped=False``: a zero header stamp)."""
    return typestore().types[JOINT_STATE](header=stamp(t_ns if stamped else 0), name=names,
                                          position=np.asarray(position, float), velocity=np.zeros(0),
                                          effort=np.zeros(0) if effort is None else np.asarray(effort, float))


def joints_records(n: int = 5, topic: str = "/joint_states", **kwargs: Any) -> list[Record]:
    """``n`` joint states of joints ``a`` and ``b`` at 100 Hz from :data:`T0`."""
    return [(topic, JOINT_STATE, T0 + i * 10_000_000,
             joint_state(T0 + i * 10_000_000, ["a", "b"], [i, -i], **kwargs)) for i in range(n)]


def bag_path(trial_dir: Path, kind: str, stem: str = "recording") -> Path:
    """Where a bag of ``kind`` goes in a trial folder (made if missing)."""
    trial_dir.mkdir(parents=True, exist_ok=True)
    return trial_dir / {"ros1": f"{stem}.bag", "bare-mcap": f"{stem}.mcap"}.get(kind, stem)


def custom_store() -> Typestore:
    """Our typestore plus :data:`CUSTOM` (a Header and a float64 ``force``), a type schemas/ lacks."""
    store = typestore().__class__()
    store.register(typestore().fielddefs)
    store.register(get_types_from_msg("std_msgs/Header header\nfloat64 force\n", CUSTOM))
    return store
