"""Our ROS 2 message types (``schemas/msg/<package>/msg/<Type>.msg``) registered on top of the
ROS 2 Humble types that rosbags ships: the one typestore of the MCAP writer, the readers, the bag
reader and ``tactile-data validate``."""

from __future__ import annotations

from functools import cache
from importlib.resources import files
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = ["msgdef", "own_types", "typestore"]


@cache
def own_types() -> dict[str, str]:
    """Returns our message types: ROS 2 type name -> .msg text."""
    msg = files("tactile_data.schemas") / "msg"
    return {
        f"{package.name}/msg/{path.name.removesuffix('.msg')}": path.read_text()
        for package in sorted(msg.iterdir(), key=lambda p: p.name) if package.is_dir()
        for path in sorted((package / "msg").iterdir(), key=lambda p: p.name) if path.name.endswith(".msg")
    }


@cache
def typestore() -> Typestore:
    """Returns a ROS 2 Humble typestore with our own message types registered."""
    store = get_typestore(Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in own_types().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@cache
def msgdef(typename: str) -> str:
    """Returns the ``ros2msg`` schema text of a type with its dependencies, as ROS 2 writes it."""
    return typestore().generate_msgdef(typename, ros_version=2)[0]
