"""An episode's descriptive fields as strings: the MCAP metadata record and the Parquet row share it."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from typing import Any

from tactile_data.episode import LABELS, PHASES, Episode, Note
from tactile_data.errors import shown
from tactile_data.jsonfile import MAX_JSON_DEPTH, JSONTextError, decode_json

__all__ = [
    "FIELDS",
    "FieldError",
    "content_hash",
    "decode_fields",
    "episode_fields",
    "field_problems",
    "from_fields",
    "from_values",
    "load_json",
    "report_values",
]

# The Episode attributes that the MCAP metadata record and the episodes row carry.
FIELDS = ("episode_id", "source", "object", "label", "phases", "phases_method", "meta", "inputs",
           "report", "converter_version")
REQUIRED = ("episode_id", "source")
METHODS = (None, "manual", "auto")
INT64 = 2**63


class FieldError(ValueError):
    """A descriptive field that cannot be read as its type; the message names the field."""


def load_json(text: object, name: str) -> Any:
    """Decodes one JSON-encoded field.

    Raises:
        FieldError: Not text, not JSON, or nested deeper than :data:`~tactile_data.jsonfile.MAX_JSON_DEPTH`.
    """
    if not isinstance(text, str):
        raise FieldError(f"field {name} is {type(text).__name__}, not JSON text")
    try:
        return decode_json(text)
    except JSONTextError as error:
        if error.deep:
            raise FieldError(f"field {name} nests deeper than {MAX_JSON_DEPTH} levels") from None
        raise FieldError(f"field {name} is not JSON ({error})") from None


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and -INT64 <= value < INT64


def _is_phases(value: Any) -> bool:
    return isinstance(value, dict) and all(
        isinstance(b, list | tuple) and len(b) == 2 and all(map(_is_int, b)) for b in value.values())


def _is_note(value: Any) -> bool:
    try:
        Note.from_json(value)
    except ValueError:
        return False
    return True


def _is_optional_text(value: Any) -> bool:
    return value is None or isinstance(value, str)


# What each field must be, and how an error says it.
CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "episode_id": (lambda v: isinstance(v, str) and v != "", "a non-empty string"),
    "source": (lambda v: isinstance(v, str), "a string"),
    "object": (_is_optional_text, "a string or null"),
    "label": (lambda v: _is_optional_text(v) and v in (None, *LABELS), "stable, unstable or null"),
    "phases": (_is_phases, "{phase: [start_ns, end_ns]} of 64-bit integers"),
    "phases_method": (lambda v: _is_optional_text(v) and v in METHODS, "manual, auto or null"),
    "meta": (lambda v: isinstance(v, dict) and _is_optional_int(v.get("prototype")),
             "an object (whose prototype is an integer or null)"),
    "inputs": (lambda v: isinstance(v, dict) and all(isinstance(h, str) for h in v.values()),
               "an object of file name -> SHA-256"),
    "report": (lambda v: isinstance(v, list) and all(map(_is_note, v)), "a list of notes ({kind, text} or text)"),
    "converter_version": (lambda v: isinstance(v, str), "a string"),
}


def _is_optional_int(value: Any) -> bool:
    return value is None or _is_int(value)


def field_problems(values: dict[str, Any]) -> list[str]:
    """Every descriptive field (decoded) that is missing where required or not of its type, one
    line each naming the field."""
    problems = [f"lacks field {name}" for name in REQUIRED if name not in values]
    for name, (check, wanted) in CHECKS.items():
        if name in values and not check(values[name]):
            problems.append(f"field {name} is {shown(values[name])}, not {wanted}")
    return problems


def decode_fields(fields: dict[str, str]) -> tuple[dict[str, Any], list[str]]:
    """Decodes :func:`episode_fields` output: the fields that decode, and a line for each that does not."""
    values, problems = {}, []
    for name, text in fields.items():
        try:
            values[name] = load_json(text, name)
        except FieldError as error:
            problems.append(str(error))
    return values, problems


def content_hash(inputs: dict[str, str]) -> str:
    """Returns the SHA-256 over the sorted input names and their SHA-256."""
    digest = hashlib.sha256()
    for name in sorted(inputs):
        digest.update(f"{name}\0{inputs[name]}\n".encode())
    return digest.hexdigest()


def report_values(report: list[Note]) -> list[dict[str, str]]:
    """An episode's report as stored (JSON): ``[{"kind": ..., "text": ...}, ...]``."""
    return [note.to_json() for note in report]


def episode_fields(episode: Episode) -> dict[str, str]:
    """Returns the episode's descriptive fields, each JSON-encoded (streams excluded)."""
    values: dict[str, Any] = {name: getattr(episode, name) for name in FIELDS}
    values["phases"] = {p: list(v) for p, v in episode.phases.items()}
    values["report"] = report_values(episode.report)
    values["prototype"] = episode.prototype
    values["content_hash"] = content_hash(episode.inputs)
    return {name: json.dumps(value, sort_keys=True) for name, value in values.items()}


def _raise_first(problems: list[str]) -> None:
    if problems:
        more = f" (and {len(problems) - 1} more problems)" if len(problems) > 1 else ""
        raise FieldError(problems[0] + more)


def from_values(values: dict[str, Any], **kwargs: Any) -> Episode:
    """Returns an Episode from its descriptive fields (decoded); ``kwargs`` go to the constructor.

    Raises:
        FieldError: A field is missing or not of its type (:func:`field_problems`).
    """
    _raise_first(field_problems(values))
    values = {name: values[name] for name in FIELDS if name in values}
    values["report"] = [Note.from_json(note) for note in values.get("report") or []]
    phases = values.pop("phases", None) or {}
    values["phases"] = {p: (int(phases[p][0]), int(phases[p][1])) for p in PHASES if p in phases}
    return Episode(**values, **kwargs)


def from_fields(fields: dict[str, str], **kwargs: Any) -> Episode:
    """Returns an Episode from :func:`episode_fields` output; ``kwargs`` go to the constructor.

    Raises:
        FieldError: A field is not JSON, nests too deeply, is missing or not of its type.
    """
    values, problems = decode_fields(fields)
    _raise_first(problems + field_problems(values))
    return from_values(values, **kwargs)
