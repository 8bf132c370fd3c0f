"""``tactile-data annotate``: recompute phases automatically, or apply manual ones from a file."""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path

from tactile_data.converters import SOURCES
from tactile_data.converters.trial import MAX_META_BYTES, apply_phases, check_file, parse_phases
from tactile_data.episode import PHASES, Episode
from tactile_data.errors import TrialError
from tactile_data.formats.episode_record import report_values
from tactile_data.formats.mcap_episode import read_mcap_episode, rewrite_mcap_episode
from tactile_data.formats.parquet_dataset import EPISODES_FILE, open_dataset, read_episode_rows, write_episodes_table
from tactile_data.locate import Located
from tactile_data.lock import output_lock
from tactile_data.manifest import STATE_DIR, output_records, read_manifest, write_manifest
from tactile_data.phases import Signals

__all__ = ["AnnotateResult", "AnnotationError", "annotate", "read_annotations"]


class AnnotationError(ValueError):
    """An annotation file cannot be used (exit code 2)."""


def read_annotations(path: Path) -> dict[str, dict[str, tuple[int, int]]]:
    """Reads manual phases: JSON ``{episode_id: {phase: [start_ns, end_ns]}}`` or CSV
    ``episode_id,phase,start_ns,end_ns``.

    Raises:
        AnnotationError: Unreadable, or bounds that are not ordered integer ns.
    """
    try:
        if not check_file(path, str(path), MAX_META_BYTES):
            raise AnnotationError(f"{path}: no such file")
    except TrialError as error:
        raise AnnotationError(str(error)) from None
    try:
        text = path.read_text(encoding="utf-8-sig")
        data = _csv_annotations(text) if path.suffix.lower() == ".csv" else json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("expected an object {episode_id: {phase: [start_ns, end_ns]}}")
        return {str(episode): parse_phases(phases) for episode, phases in data.items()}
    except (OSError, ValueError, TypeError) as error:
        raise AnnotationError(f"{path}: {error}") from None


def _csv_annotations(text: str) -> dict[str, dict[str, list[int]]]:
    """``episode_id,phase,start_ns,end_ns`` rows as ``{episode_id: {phase: [start_ns, end_ns]}}``.

    Raises:
        ValueError: A column is missing, or a row lacks a cell or holds a bound that is no integer.
    """
    reader = csv.DictReader(io.StringIO(text))
    columns = ("episode_id", "phase", "start_ns", "end_ns")
    if missing := [c for c in columns if c not in (reader.fieldnames or [])]:
        raise ValueError(f"needs the columns {','.join(columns)} (lacks {', '.join(missing)})")
    data: dict[str, dict[str, list[int]]] = {}
    for row in reader:
        cells = [row.get(c) or "" for c in columns]
        try:
            bounds = [int(cells[2]), int(cells[3])]
        except ValueError:
            raise ValueError(f"line {reader.line_num}: start_ns and end_ns must be integer ns, "
                             f"not {cells[2]!r}, {cells[3]!r}") from None
        data.setdefault(cells[0], {})[cells[1]] = bounds
    return data


def _signals(episode: Episode) -> Signals:
    """The segmentation signals of an episode: its source's ``phase_signals``
    (:class:`~tactile_data.converters.TrialSource`), its time span alone for a source without
    phases (a tabular set, or a source this version does not know)."""
    source = SOURCES.get(episode.source)
    return Signals(*(episode.time_range or (0, 0))) if source is None else source.phase_signals(episode)


def _new_phases(episode: Episode, manual: dict[str, dict[str, tuple[int, int]]] | None) -> str | None:
    """Sets the episode's phases; returns ``"done"``, ``"same"`` (done, and nothing changed),
    ``"kept"`` (manual phases win over automatic ones) or ``None`` (not named in the manual
    annotations).

    Raises:
        ValueError: The manual phases overlap or leave the recording.
    """
    if manual is not None and episode.episode_id not in manual:
        return None
    if manual is None and episode.phases_method == "manual":
        return "kept"
    before = (episode.phases, episode.phases_method, episode.report)
    given = manual[episode.episode_id] if manual is not None else None
    start = episode.meta.get("start_time_ns")  # trial.json's, which sources keep in meta
    apply_phases(episode, given, _signals(episode), start if isinstance(start, int) else None)
    return "same" if (episode.phases, episode.phases_method, episode.report) == before else "done"


@dataclass
class AnnotateResult:
    done: list[str] = field(default_factory=list)
    kept_manual: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    unreadable: list[str] = field(default_factory=list)  # left as they were: unreadable, or bad manual phases


def _convert_output_of(located: Located) -> Path | None:
    """The convert output that holds the located episodes (its dataset and manifests follow them)."""
    if located.dataset is not None:
        return located.dataset.parent
    folder = located.mcaps[0].parent if located.mcaps else located.root
    for candidate in (folder.parent, folder) if folder.name == "episodes" else (folder,):
        if (candidate / STATE_DIR).is_dir() or (candidate / "dataset" / EPISODES_FILE).exists():
            return candidate
    return None


def annotate(located: Located, manual: dict[str, dict[str, tuple[int, int]]] | None = None) -> AnnotateResult:
    """Annotates the episodes under a located PATH: their MCAP files, and the dataset and
    manifests of the convert output they belong to (holding its lock).

    Raises:
        OutputInUse: A convert or annotate is running on the same output.
    """
    out = _convert_output_of(located)
    if out is None:
        return _annotate(located, manual, None)
    with output_lock(out):
        return _annotate(located, manual, out)


def _annotate(located: Located, manual: dict[str, dict[str, tuple[int, int]]] | None,
              out: Path | None) -> AnnotateResult:
    result = AnnotateResult()
    annotated: dict[str, Episode] = {}
    rewritten: dict[str, Path] = {}

    def record(episode: Episode, outcome: str | None) -> None:
        if outcome == "done":
            annotated[episode.episode_id] = episode
        if outcome in ("done", "same"):
            result.done.append(episode.episode_id)
        elif outcome == "kept":
            result.kept_manual.append(episode.episode_id)

    for path in located.mcaps:
        try:
            episode = read_mcap_episode(path)
        except (OSError, ValueError) as error:  # EpisodeFileError names the file
            result.problems.append(f"{error}; left as it was")
            result.unreadable.append(path.stem)
            continue
        try:
            outcome = _new_phases(episode, manual)
        except ValueError as error:
            result.problems.append(f"{path.name}: {error}; left as it was")
            result.unreadable.append(path.stem)
            continue
        if outcome == "done":
            rewrite_mcap_episode(path, episode)
            rewritten[episode.episode_id] = path
        record(episode, outcome)
    if out is not None and (out / "dataset" / EPISODES_FILE).exists():
        dataset = open_dataset(out / "dataset")
        if located.dataset is not None:  # the dataset itself was named: annotate its other episodes too
            seen = {*result.done, *result.kept_manual, *result.unreadable}
            for episode_id in dataset.episodes["episode_id"]:
                if episode_id not in seen:
                    episode = dataset.episode(episode_id)
                    try:
                        record(episode, _new_phases(episode, manual))
                    except ValueError as error:
                        result.problems.append(f"{EPISODES_FILE}: {episode_id}: {error}; left as it was")
                        result.unreadable.append(episode_id)
        _update_rows(dataset.root, annotated)
    if out is not None:
        _update_manifests(out, annotated, rewritten)
    result.done.sort()
    return result


def _phase_columns(episode: Episode) -> dict[str, object]:
    columns: dict[str, object] = {"phases_method": episode.phases_method,
                                  "report_json": json.dumps(report_values(episode.report))}
    for phase in PHASES:
        start, end = episode.phases.get(phase, (None, None))
        columns[f"{phase}_start_ns"], columns[f"{phase}_end_ns"] = start, end
    return columns


def _update_rows(dataset: Path, episodes: dict[str, Episode]) -> None:
    rows = read_episode_rows(dataset)  # Python ints: *_ns stay exact
    for row in rows:
        if row["episode_id"] in episodes:
            row.update(_phase_columns(episodes[row["episode_id"]]))
    write_episodes_table(dataset, rows)


def _update_manifests(out: Path, episodes: dict[str, Episode], rewritten: dict[str, Path]) -> None:
    """Keeps the convert manifests in step, so that a later convert run keeps the new phases and
    the rewritten MCAP files match their recorded sizes and hashes."""
    for episode_id, episode in episodes.items():
        if (manifest := read_manifest(out, episode_id)) is not None:
            manifest["row"].update(_phase_columns(episode))
            if episode_id in rewritten:
                manifest["outputs"].update(output_records(out, [rewritten[episode_id]]))
            write_manifest(out, manifest)
