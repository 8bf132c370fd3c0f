"""An episode's descriptive fields as strings: the MCAP metadata record and the Parquet row share it."""

from __future__ import annotations

import hashlib
import json
from typing import Any

from tactile_data.episode import PHASES, Episode, Note

__all__ = ["FIELDS", "content_hash", "episode_fields", "from_fields", "from_values", "report_values"]

# The Episode attributes that the MCAP metadata record and the episodes row carry.
FIELDS = ("episode_id", "source", "object", "label", "phases", "phases_method", "meta", "inputs",
           "report", "converter_version")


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


def from_values(values: dict[str, Any], **kwargs: Any) -> Episode:
    """Returns an Episode from its descriptive fields (decoded); ``kwargs`` go to the constructor."""
    values = {name: values[name] for name in FIELDS if name in values}
    values["report"] = [Note.from_json(note) for note in values.get("report") or []]
    phases = values.pop("phases", None) or {}
    values["phases"] = {p: (int(phases[p][0]), int(phases[p][1])) for p in PHASES if p in phases}
    return Episode(**values, **kwargs)


def from_fields(fields: dict[str, str], **kwargs: Any) -> Episode:
    """Returns an Episode from :func:`episode_fields` output; ``kwargs`` go to the constructor."""
    return from_values({name: json.loads(value) for name, value in fields.items()}, **kwargs)
