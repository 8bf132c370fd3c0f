"""JSON text and small JSON files, read under one rule: a bounded size and depth.

Python's decoder recurses: a 100,000-deep ``[[[...]]]`` raises ``RecursionError``, and a value a
few hundred deep makes every later walk of it slow. Nothing of ours nests deeper than
:data:`MAX_JSON_DEPTH`; deeper text is refused as such, with one line naming the file or field.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tactile_data.errors import FileError
from tactile_data.files import FileTooLarge, NotRegularFile, read_regular_bytes

__all__ = ["MAX_JSON_BYTES", "MAX_JSON_DEPTH", "JSONTextError", "decode_json", "load_json_file"]

MAX_JSON_DEPTH = 64  # episode fields nest three levels, trial.json's fields as given a few more
MAX_JSON_BYTES = 16 << 20  # manifests, model.json, split.json, trial.json: kB in practice


class JSONTextError(ValueError):
    """Text that is not JSON (the message says why), or that nests deeper than
    :data:`MAX_JSON_DEPTH` (``deep``)."""

    def __init__(self, problem: str, *, deep: bool = False) -> None:
        super().__init__(problem)
        self.deep = deep


def decode_json(text: str | bytes) -> Any:
    """Decodes JSON text (bytes: UTF-8, a byte order mark allowed).

    Raises:
        JSONTextError: Not UTF-8, not JSON, or nested deeper than :data:`MAX_JSON_DEPTH`.
    """
    try:
        value = json.loads(text.decode("utf-8-sig") if isinstance(text, bytes) else text)
    except RecursionError:
        raise JSONTextError(f"nested deeper than {MAX_JSON_DEPTH} levels", deep=True) from None
    except ValueError as error:  # JSONDecodeError, UnicodeDecodeError
        raise JSONTextError(" ".join(str(error).split())) from None
    if _depth(value) > MAX_JSON_DEPTH:
        raise JSONTextError(f"nested deeper than {MAX_JSON_DEPTH} levels", deep=True)
    return value


def _depth(value: Any) -> int:
    """How deep a decoded JSON value nests (a scalar: 0), without recursion."""
    deepest, level = 0, [(value, 0)]
    while level:
        item, depth = level.pop()
        if isinstance(item, dict | list):
            deepest = max(deepest, depth + 1)
            level.extend((child, depth + 1) for child in (item.values() if isinstance(item, dict) else item))
    return deepest


def load_json_file(path: Path, max_bytes: int = MAX_JSON_BYTES, *, name: str | None = None) -> Any:
    """Reads a small JSON file: a regular file of at most ``max_bytes``, decoded by :func:`decode_json`.

    Args:
        path: The file.
        max_bytes: The most it may hold.
        name: How messages name it (default: ``path``).

    Raises:
        FileNotFoundError: There is no such file (the callers' own case).
        FileError: Any other problem, one line naming the file: not a regular file (a FIFO), too
            large, unreadable, not UTF-8 JSON, nested too deeply.
    """
    shown = name if name is not None else str(path)
    try:
        data = read_regular_bytes(path, max_bytes)
    except FileNotFoundError:
        raise
    except (NotRegularFile, FileTooLarge) as error:
        raise FileError(path, error.problem, shown) from None
    except OSError as error:
        raise FileError(path, f"cannot be read ({error.strerror or error})", shown) from None
    try:
        return decode_json(data)
    except JSONTextError as error:
        problem = "JSON nested too deeply" if error.deep else f"not valid JSON ({error})"
        raise FileError(path, problem, shown) from None
