"""Per-episode manifests of a convert output: ``OUT/.tactile-data/<episode_id>.json``.

Written last for each episode, a manifest records what the episode was converted from (input
hash, converter version, options, formats, and ``origin``: its source, the trial folder or
tabular file it was read from and the id prefix it was given), its ``episodes.parquet`` row, and
every output file with its size and SHA-256 (``outputs``: path relative to OUT -> ``{"size",
"sha256"}``). Resume, the episodes table and ``validate`` all read them. A manifest that cannot
be read is treated as absent: its episode is converted again, never deleted.

An episode is its id *and* its origin: convert never replaces an episode by one of the same id
from another origin unless told to (``--overwrite``). Manifests written before origins were
recorded hold none; their episode is taken to come from wherever the same id comes from now.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from tactile_data.atomic import atomic_path
from tactile_data.errors import FileError
from tactile_data.files import open_regular
from tactile_data.jsonfile import load_json_file

__all__ = [
    "STATE_DIR",
    "file_record",
    "file_sha256",
    "is_convert_output",
    "manifest_path",
    "origin",
    "output_problems",
    "output_records",
    "read_manifest",
    "read_manifests",
    "recorded_origin",
    "write_manifest",
]

STATE_DIR = ".tactile-data"
HASH_CHUNK = 1 << 20
REQUIRED = {"episode_id": str, "content_hash": str, "converter_version": str, "formats": list, "row": dict,
            "outputs": dict}


def manifest_path(out: Path, episode_id: str) -> Path:
    return out / STATE_DIR / f"{episode_id}.json"


def is_convert_output(folder: Path) -> bool:
    """Whether a folder is a convert output: it holds our state folder, or both ``episodes/`` and
    ``dataset/`` (one whose state was removed)."""
    return (folder / STATE_DIR).is_dir() or ((folder / "episodes").is_dir() and (folder / "dataset").is_dir())


def origin(source: str, path: Path, prefix: str = "") -> dict[str, str]:
    """Where an episode comes from, as its manifest records it: the source, the trial folder or
    tabular file (absolute, links resolved) and the ``--prefix`` its id was given."""
    return {"source": source, "path": str(path.resolve()), "prefix": prefix}


def recorded_origin(manifest: dict[str, Any]) -> dict[str, str] | None:
    """The origin a manifest records; ``None`` for one written before origins were recorded (or
    whose origin is malformed)."""
    recorded = manifest.get("origin")
    if isinstance(recorded, dict) and all(isinstance(recorded.get(k), str) for k in ("source", "path")):
        prefix = recorded.get("prefix", "")  # none: written before prefixes were recorded
        if isinstance(prefix, str):
            return {"source": recorded["source"], "path": recorded["path"], "prefix": prefix}
    return None


def file_sha256(path: Path) -> str:
    """Returns the SHA-256 of a regular file, read in chunks.

    Raises:
        OSError: It cannot be read (:class:`~tactile_data.files.NotRegularFile`: a FIFO).
    """
    digest = hashlib.sha256()
    with open_regular(path) as f:
        while chunk := f.read(HASH_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def _load(path: Path) -> dict[str, Any] | None:
    """A manifest file's content, or ``None`` when it is unreadable, empty, or malformed (never
    waiting on a FIFO, nor raising on a deep or huge one)."""
    try:
        manifest = load_json_file(path)
    except (OSError, FileError):  # absent, a FIFO, too large or deep, not JSON: convert it again
        return None
    if not isinstance(manifest, dict) or any(not isinstance(manifest.get(k), t) for k, t in REQUIRED.items()):
        return None
    return manifest


def read_manifest(out: Path, episode_id: str) -> dict[str, Any] | None:
    """Returns an episode's manifest; ``None`` when absent or unreadable (convert it again)."""
    manifest = _load(manifest_path(out, episode_id))
    return manifest if manifest is not None and manifest["episode_id"] == episode_id else None


def read_manifests(out: Path) -> list[dict[str, Any]]:
    """Returns the readable manifests of every episode converted into ``out``, by episode id."""
    state = out / STATE_DIR
    paths = sorted(p for p in state.glob("*.json") if not p.name.startswith(".")) if state.is_dir() else []
    manifests = [(p, _load(p)) for p in paths]
    return [m for p, m in manifests if m is not None and m["episode_id"] == p.stem]


def write_manifest(out: Path, manifest: dict[str, Any]) -> None:
    with atomic_path(manifest_path(out, manifest["episode_id"])) as tmp:
        tmp.write_text(json.dumps(manifest, indent=1))


def file_record(path: Path) -> dict[str, Any]:
    """The size and SHA-256 of a file, as a manifest records an output."""
    return {"size": path.stat().st_size, "sha256": file_sha256(path)}


def output_records(out: Path, paths: Iterable[Path]) -> dict[str, dict[str, Any]]:
    """Returns ``{path relative to out: {"size", "sha256"}}`` of written output files."""
    return {p.relative_to(out).as_posix(): file_record(p) for p in sorted(paths)}


def output_problems(out: Path, manifest: dict[str, Any], *, rehash: bool) -> list[str]:
    """Returns one line per output of a manifest that is missing, of the wrong size, or (with
    ``rehash``) whose SHA-256 differs; each names the file relative to ``out``."""
    problems = []
    for rel, record in sorted(manifest["outputs"].items()):
        path = out / rel
        try:
            size = path.stat().st_size if path.is_file() else None
        except OSError:
            size = None
        if size is None:
            problems.append(f"{rel}: missing (listed in the manifest of {manifest['episode_id']})")
        elif size != record.get("size"):
            problems.append(f"{rel}: {size} bytes, its manifest records {record.get('size')}")
        elif rehash:
            try:
                actual = file_sha256(path)
            except OSError as error:
                problems.append(f"{rel}: cannot be read ({error.strerror or error})")
                continue
            if actual != record.get("sha256"):
                problems.append(f"{rel}: SHA-256 differs from its manifest (the file changed or is corrupt)")
    return problems
