"""``tactile-data annotate``: recompute phases automatically, or apply manual ones from a file.

Each episode is annotated as one unit: its MCAP file, its row of ``episodes.parquet`` and its
manifest are written beside the old ones and put in place together (:class:`Stage`), so that an
episode is annotated whole or left as it was. One that cannot be read or annotated, or whose id
two files hold, is reported and left as it was; the others are annotated. The manual phases given
are recorded in the manifest's row (:data:`ANNOTATED`): a later ``convert`` of the episode
re-applies them (:func:`prepare_keeping_annotation`), or says why it cannot.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from tactile_data.atomic import DiskFull, Stage, signals_deferred
from tactile_data.converters import SOURCES
from tactile_data.converters.trial import MAX_META_BYTES, apply_phases, check_file, parse_phases
from tactile_data.episode import PHASES, Episode, Note
from tactile_data.errors import EpisodeFileError, FileError, TrialError, reason
from tactile_data.files import read_regular_bytes
from tactile_data.formats.episode_record import report_values
from tactile_data.formats.episode_writer import EpisodeWriter, mcap_path_of
from tactile_data.formats.mcap_episode import read_mcap_episode, rewrite_mcap_episode
from tactile_data.formats.parquet_dataset import (
    EPISODES_FILE,
    WRITE_OPTIONS,
    Dataset,
    StreamStats,
    open_dataset,
    read_episode_rows,
    write_episodes_table,
)
from tactile_data.formats.tables import table_schema
from tactile_data.jsonfile import decode_json, load_json_file
from tactile_data.locate import Located
from tactile_data.lock import output_lock
from tactile_data.manifest import file_record, manifest_path, read_manifest
from tactile_data.phases import Bounds, Signals, merge_phases, needs_segmentation

__all__ = ["ANNOTATED", "AnnotateResult", "AnnotationError", "annotate", "annotated_phases",
           "prepare_keeping_annotation", "read_annotations", "reapply_annotation"]

ANNOTATED = "annotated_phases"  # in a manifest's row: the manual phases annotate was given, {phase: [start, end]}
Manual = dict[str, dict[str, tuple[int, int]]]


class AnnotationError(ValueError):
    """An annotation file or the episodes table cannot be used (exit code 2)."""


def read_annotations(path: Path) -> Manual:
    """Reads manual phases: JSON ``{episode_id: {phase: [start_ns, end_ns]}}`` or CSV
    ``episode_id,phase,start_ns,end_ns``.

    Raises:
        AnnotationError: Unreadable, or bounds that are not ordered integer ns; one line naming
            the file (and the episode).
    """
    try:
        if not check_file(path, str(path), MAX_META_BYTES):
            raise AnnotationError(f"{path}: no such file")
    except TrialError as error:
        raise AnnotationError(str(error)) from None
    try:
        if path.suffix.lower() == ".csv":
            data = _csv_annotations(read_regular_bytes(path, MAX_META_BYTES).decode("utf-8-sig"))
        else:
            data = load_json_file(path, MAX_META_BYTES)
    except FileError as error:  # names the file
        raise AnnotationError(str(error)) from None
    except (OSError, ValueError) as error:
        raise AnnotationError(f"{path}: {reason(error)}") from None
    if not isinstance(data, dict):
        raise AnnotationError(f"{path}: expected an object {{episode_id: {{phase: [start_ns, end_ns]}}}}")
    manual = {}
    for episode, phases in data.items():
        try:
            manual[str(episode)] = parse_phases(phases)
        except (ValueError, TypeError) as error:
            raise AnnotationError(f"{path}: {episode}: {reason(error)}") from None
    return manual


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


def _new_phases(episode: Episode, manual: Manual | None) -> str | None:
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
    unreadable: list[str] = field(default_factory=list)  # left as they were: unreadable, refused, or bad manual phases


@dataclass
class _Unit:
    """One episode to annotate, as read, and the MCAP file that holds it (``None``: the dataset
    alone); ``where`` names it in problems."""

    episode: Episode
    mcap: Path | None
    where: str


@dataclass
class _Output:
    """Where an episode is besides its MCAP file: the convert output (its manifests) and the
    dataset, with the rows of its episodes table as they are on disk."""

    out: Path | None
    dataset: Path | None
    rows: list[dict[str, Any]] = field(default_factory=list)


def annotate(located: Located, manual: Manual | None = None) -> AnnotateResult:
    """Annotates the episodes under a located PATH, each as one unit: its MCAP file, and its row
    and manifest in the convert output it belongs to (holding the output's lock).

    Raises:
        OutputInUse: A convert or annotate is running on the same output.
        AnnotationError: The output's episodes table cannot be read.
    """
    result = AnnotateResult()
    out = located.output
    dataset = located.dataset or (out / "dataset" if out is not None else None)
    with output_lock(out) if out is not None else contextlib.nullcontext():
        if dataset is None or not (dataset / EPISODES_FILE).exists():
            _annotate(located, manual, _Output(out, None), result)
            return result
        try:
            rows = read_episode_rows(dataset)
        except (OSError, ValueError) as error:  # EpisodeFileError names the file
            raise AnnotationError(f"{error}; nothing annotated" if isinstance(error, EpisodeFileError)
                                  else f"{dataset}: {reason(error)}; nothing annotated") from None
        output = _Output(out, dataset, rows)
        try:
            _annotate(located, manual, output, result)
        finally:
            _write_card(output, result)
    return result


def _write_card(output: _Output, result: AnnotateResult) -> None:
    """Brings the dataset card in step with the episodes table's rows."""
    assert output.dataset is not None
    try:
        with signals_deferred():
            write_episodes_table(output.dataset, output.rows)
    except OSError as error:
        result.problems.append(_problem(str(output.dataset), error, "its card is behind (annotate again)"))


def _annotate(located: Located, manual: Manual | None, output: _Output, result: AnnotateResult) -> None:
    units = _units(located, output, result)
    for unit in sorted(units, key=lambda u: str(u.episode.episode_id)):
        episode_id = unit.episode.episode_id
        try:
            outcome = _new_phases(unit.episode, manual)
            if outcome == "done":
                _commit(unit, output, manual[episode_id] if manual is not None else None)
        except Exception as error:  # noqa: BLE001 - one episode that cannot be annotated never stops the others
            result.problems.append(_problem(unit.where, error))
            result.unreadable.append(episode_id)
            continue
        if outcome in ("done", "same"):
            result.done.append(episode_id)
        elif outcome == "kept":
            result.kept_manual.append(episode_id)
    result.done.sort()


def _problem(where: str, error: Exception, then: str = "left as it was") -> str:
    """One line on what could not be done (by default: an episode left as it was)."""
    if isinstance(error, EpisodeFileError | DiskFull):
        text = str(error)  # names its file
    elif isinstance(error, OSError):
        text = f"{where}: {error.strerror or reason(error)}"
    elif isinstance(error, ValueError):  # manual phases that do not fit the recording
        text = f"{where}: {reason(error)}"
    else:
        text = f"{where}: {type(error).__name__}: {reason(error)}"
    return f"{text}; {then}"


# --- which episodes, in which files -----------------------------------------------------------

def _units(located: Located, output: _Output, result: AnnotateResult) -> list[_Unit]:
    """The episodes to annotate: those of the located MCAP files, then (when a dataset was named)
    its other episodes, each with its MCAP file in the convert output if it has one. An MCAP file
    that cannot be read, an id that two files hold, and in a convert output a file that is not
    where its episode's goes, are problems, their episodes left out."""
    by_id: dict[str, list[tuple[Path, Episode]]] = defaultdict(list)
    for path in located.mcaps:
        try:
            episode = read_mcap_episode(path)
        except Exception as error:  # noqa: BLE001 - EpisodeFileError names the file; anything else is reported too
            result.problems.append(_problem(path.name, error))
            result.unreadable.append(path.stem)
        else:
            by_id[episode.episode_id].append((path, episode))
    units = []
    for episode_id, held in by_id.items():
        if problem := _misplaced(episode_id, [path for path, _ in held], output.out):
            result.problems.append(problem)
            result.unreadable.append(episode_id)
        else:
            units.append(_Unit(held[0][1], held[0][0], held[0][0].name))
    seen = {*by_id, *result.unreadable}
    others = [row["episode_id"] for row in output.rows if row["episode_id"] not in seen]
    if located.dataset is not None and others:
        assert output.dataset is not None  # the rows come from it
        dataset = open_dataset(output.dataset)
        units += [unit for episode_id in others if (unit := _dataset_unit(episode_id, output, dataset, result))]
    return units


def _misplaced(episode_id: str, paths: list[Path], out: Path | None) -> str | None:
    """Why the MCAP files holding one episode cannot be annotated (``None``: they can): two or
    more hold it, or in a convert output the one that does is not ``episodes/<id>.mcap``."""
    if len(paths) > 1:
        named = ", ".join(str(p) for p in paths[:-1]) + f" and {paths[-1]}"
        return f"episode {episode_id} is held by {len(paths)} files, {named}: annotated none of them (keep one)"
    if out is not None and paths[0].resolve() != (place := mcap_path_of(out, episode_id)).resolve():
        return (f"{paths[0]}: holds episode {episode_id}, whose file in this output is {place.relative_to(out)} "
                "(rename or remove the copy); left as it was")
    return None


def _dataset_unit(episode_id: str, output: _Output, dataset: Dataset, result: AnnotateResult) -> _Unit | None:
    """A dataset episode as a unit: read from its MCAP file in the convert output where it has one."""
    mcap = mcap_path_of(output.out, episode_id) if output.out is not None else None
    where = f"{EPISODES_FILE}: {episode_id}"
    try:
        if mcap is not None and mcap.exists():
            return _Unit(read_mcap_episode(mcap), mcap, mcap.name)
        return _Unit(dataset.episode(episode_id), None, where)
    except Exception as error:  # noqa: BLE001 - reported, the others go on
        result.problems.append(_problem(where, error))
        result.unreadable.append(episode_id)
        return None


# --- one episode, committed whole ---------------------------------------------------------------

def _phase_columns(episode: Episode) -> dict[str, object]:
    columns: dict[str, object] = {"phases_method": episode.phases_method,
                                  "report_json": json.dumps(report_values(episode.report))}
    for phase in PHASES:
        start, end = episode.phases.get(phase, (None, None))
        columns[f"{phase}_start_ns"], columns[f"{phase}_end_ns"] = start, end
    return columns


def _commit(unit: _Unit, output: _Output, given: Mapping[str, Bounds] | None) -> None:
    """Puts an annotated episode in place: its MCAP file, its row of the episodes table and its
    manifest (last), written as temporaries and renamed together; ``given``: the manual phases
    applied, recorded in the manifest (``None``: automatic phases, nothing recorded)."""
    episode = unit.episode
    columns = _phase_columns(episode)
    stage = Stage()
    try:
        if unit.mcap is not None:
            rewrite_mcap_episode(unit.mcap, episode, stage=stage)
        rows = [{**row, **columns} if row["episode_id"] == episode.episode_id else row for row in output.rows]
        if output.dataset is not None and rows != output.rows:
            pq.write_table(pa.Table.from_pylist(rows, schema=table_schema("episodes")),
                           stage.temporary(output.dataset / EPISODES_FILE), **WRITE_OPTIONS)
        manifest = read_manifest(output.out, episode.episode_id) if output.out is not None else None
        if manifest is not None and output.out is not None:
            _update_manifest(manifest, columns, given, output.out, stage, unit.mcap)
        stage.commit()
    finally:
        stage.discard()
    output.rows = rows


def _update_manifest(manifest: dict[str, Any], columns: dict[str, object], given: Mapping[str, Bounds] | None,
                     out: Path, stage: Stage, mcap: Path | None) -> None:
    """Stages an episode's manifest with its new row and the record of its rewritten MCAP file, so
    that a later convert keeps the phases and finds its outputs as recorded."""
    manifest["row"].update(columns)
    manifest["row"].pop(ANNOTATED, None)
    if given is not None:
        manifest["row"][ANNOTATED] = _as_json(given)
    if mcap is not None and (rel := mcap.relative_to(out).as_posix()) in manifest["outputs"]:
        manifest["outputs"][rel] = file_record(stage.files[mcap])
    stage.write_bytes(manifest_path(out, manifest["episode_id"]), json.dumps(manifest, indent=1).encode())


# --- convert: manual phases survive a new conversion ---------------------------------------------

def _as_json(phases: Mapping[str, Bounds]) -> dict[str, list[int]]:
    """Phases as their record in a manifest (and phases.json) has them."""
    return {phase: list(bounds) for phase, bounds in phases.items()}


def annotated_phases(manifest: dict[str, Any] | None) -> dict[str, tuple[int, int]] | None:
    """The manual phases that ``annotate`` gave an episode, as its manifest records them. A
    manifest of an earlier version records none: its row's phases then, when they are manual
    and no ``phases.json`` was among the inputs (annotate gave them).

    Raises:
        ValueError: The record is malformed.
    """
    if manifest is None:
        return None
    row = manifest["row"]
    if ANNOTATED in row:
        return parse_phases(row[ANNOTATED])
    if row.get("phases_method") != "manual" or "phases.json" in _inputs(row):
        return None
    return parse_phases({p: [row.get(f"{p}_start_ns"), row.get(f"{p}_end_ns")] for p in PHASES
                         if row.get(f"{p}_start_ns") is not None})


def _inputs(row: Mapping[str, Any]) -> dict[str, Any]:
    """A row's inputs (file name -> SHA-256); ``{}`` where they are not readable."""
    try:
        inputs = decode_json(row.get("inputs_json") or "{}")
    except (TypeError, ValueError):  # JSONTextError: not JSON, too deep
        return {}
    return inputs if isinstance(inputs, dict) else {}


def _same_recording(episode: Episode, previous: dict[str, Any]) -> None:
    """Checks that manual phases annotated on the previous version of an episode are for this one.

    Raises:
        ValueError: Its ``phases.json`` changed since (the newer manual phases win), or none of
            the files it was converted from is unchanged (another recording).
    """
    before = _inputs(previous["row"])
    if "phases.json" in episode.inputs and episode.inputs["phases.json"] != before.get("phases.json"):
        raise ValueError("its phases.json changed since, and its phases are used")
    files = {name: digest for name, digest in episode.inputs.items() if not name.startswith(("#", "../"))}
    if not any(before.get(name) == digest for name, digest in files.items() if name != "phases.json"):
        raise ValueError("none of the files it was converted from is the same now (another recording?)")


def reapply_annotation(episode: Episode, previous: dict[str, Any] | None,
                       stats: Mapping[str, StreamStats]) -> dict[str, tuple[int, int]] | None:
    """Re-applies to a newly converted episode the manual phases that ``annotate`` gave its
    previous version (:func:`annotated_phases` of ``previous``, its manifest); returns them when
    applied. The recording spans the streams written (``stats``); phases missing from them are
    split, where that takes onsets, at those this conversion found. Where they cannot be applied,
    a warning in the episode's report says why, and what they were."""
    try:
        given = annotated_phases(previous)
    except (ValueError, TypeError) as error:
        episode.report.append(Note(f"phases: the manual phases recorded by an earlier annotate are malformed "
                                   f"({reason(error)}); not re-applied", "warning"))
        return None
    if given is None or previous is None:
        return None
    firsts = [s.start_ns for s in stats.values() if s.start_ns is not None]
    lasts = [s.end_ns for s in stats.values() if s.end_ns is not None]
    start = episode.meta.get("start_time_ns")
    span = Signals(min(firsts, default=0), max(lasts, default=0)).started_at(start if isinstance(start, int) else None)
    split = needs_segmentation(given)
    found = [n for n in episode.report if n.text.startswith("phases:")]
    try:
        _same_recording(episode, previous)
        phases, method, notes = merge_phases(given, span.start_ns, span.end_ns, episode.phases if split else {},
                                             found if split else [])
    except ValueError as error:
        shown = json.dumps(_as_json(given))
        episode.report.append(Note(f"phases: the manual phases of an earlier annotate, {shown}, not re-applied: "
                                   f"{reason(error)}", "warning"))
        return None
    episode.phases, episode.phases_method = phases, method
    episode.report = ([n for n in episode.report if n not in found] + notes
                      + [Note(f"phases: the manual phases of an earlier annotate re-applied ({', '.join(given)})")])
    return given


def prepare_keeping_annotation(writer: EpisodeWriter, episode: Episode,
                               previous: dict[str, Any] | None) -> dict[str, Any]:
    """:meth:`EpisodeWriter.prepare` of a converted episode, the manual phases that an earlier
    ``annotate`` gave its previous version (manifest ``previous``) re-applied first
    (:func:`reapply_annotation`); its row records them again for the next conversion."""
    given = reapply_annotation(episode, previous, writer.stats)
    row = writer.prepare(episode)
    if given is not None:
        row[ANNOTATED] = _as_json(given)
    return row
