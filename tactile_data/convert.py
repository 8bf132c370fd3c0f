"""Raw sessions -> episodes: trial discovery, resume by input hash, a process pool, atomic output.

Output under ``OUT``: ``episodes/<id>.mcap``, ``dataset/`` (Parquet) and the manifests
(:mod:`tactile_data.manifest`). A run skips episodes whose manifest matches their inputs; an
interrupted run leaves each episode as it was or complete, and ``episodes.parquet`` is
rewritten from the manifests at the end of every run, interrupted or not.
"""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
import traceback
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tactile_data import __version__
from tactile_data.atomic import remove_stale_temporaries
from tactile_data.converters import FILE_SOURCES, SOURCES, detect_source
from tactile_data.episode import Episode
from tactile_data.converters.trial import ConvertOptions, Trial, TrialError, hash_inputs, read_labels_csv
from tactile_data.formats.episode_record import content_hash
from tactile_data.formats.episode_writer import FORMATS, EpisodeWriter, mcap_path_of, write_episode
from tactile_data.formats.parquet_dataset import table_of_stream, write_episodes_table
from tactile_data.frames import DEFAULT_SIZE
from tactile_data.manifest import manifest_path, read_manifest, read_manifests, write_manifest
from tactile_data.opencv import cv2
from tactile_data.schemas import table_names

__all__ = ["ConvertSummary", "InputError", "TrialResult", "convert", "find_trials"]

TRIAL_HINT = "an exo trial needs tactip_0.<mp4|avi|mkv|mov>"


class InputError(ValueError):
    """The named input cannot be read at all (exit code 2)."""


@dataclass(frozen=True)
class TrialJob:
    path: Path
    source: str | None  # None: a folder of the session that no source recognises
    out: Path
    formats: tuple[str, ...]
    overwrite: bool
    size: int
    session_entry: dict[str, str]
    options: ConvertOptions = field(default_factory=ConvertOptions)


@dataclass
class TrialResult:
    """What became of one trial: ``converted``, ``skipped`` (inputs unchanged) or ``failed``."""

    episode_id: str
    status: str
    error: str | None = None
    report: list[str] = field(default_factory=list)
    traceback: str | None = None


@dataclass
class ConvertSummary:
    """What a conversion did: a result per trial, and notes on the session as a whole."""

    results: list[TrialResult]
    out: Path
    notes: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[TrialResult]:
        return [r for r in self.results if r.status == "failed"]

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.results)


def find_trials(src: Path, source: str = "auto") -> list[tuple[Path, str | None]]:
    """Returns ``(trial folder, source)`` for a trial folder or every trial of a session folder.

    A session's sub-folder that no source recognises comes back with source ``None`` (it
    becomes a failed trial, not a silent omission); hidden folders are ignored.

    Raises:
        InputError: ``src`` is missing, or neither a trial nor a session of that source.
    """
    if not src.exists():
        raise InputError(f"{src}: no such file or folder")
    if source in FILE_SOURCES:
        raise InputError(f"{src}: --source {source} takes one .csv file, not a folder")
    if source != "auto" and source not in SOURCES:
        raise InputError(f"unknown source {source!r} (known: auto, {', '.join(SOURCES)})")

    def kind(folder: Path) -> str | None:
        return detect_source(folder) if source == "auto" else (source if SOURCES[source].detect(folder) else None)

    if src.is_dir() and (found := kind(src)):
        return [(src, found)]
    if src.is_dir():
        folders = [d for d in sorted(src.iterdir()) if d.is_dir() and not d.name.startswith(".")]
        trials = [(d, kind(d)) for d in folders]
        if any(k for _, k in trials):
            return trials
    wanted = "any known source" if source == "auto" else f"source {source}"
    raise InputError(f"{src}: not a session or trial folder of {wanted} ({TRIAL_HINT})")


def input_files(trial_dir: Path) -> list[Path]:
    """Every file of a trial (bag folders included), hidden files excepted."""
    return sorted(p for p in trial_dir.rglob("*")
                  if p.is_file() and not any(part.startswith(".") for part in p.relative_to(trial_dir).parts))


def trial_inputs(job: TrialJob) -> dict[str, str]:
    """Input name -> SHA-256: every file of the trial, its row of the session's labels.csv, and
    the options that shape the episode."""
    inputs = hash_inputs(input_files(job.path), job.path)
    if job.session_entry:
        row = json.dumps(job.session_entry, sort_keys=True).encode()
        inputs["../labels.csv#" + job.path.name] = hashlib.sha256(row).hexdigest()
    if job.options != ConvertOptions():
        inputs["#options"] = job.options.digest()
    return inputs


def expected_outputs(out: Path, manifest: dict[str, Any]) -> list[Path]:
    """The files an episode's manifest says were written."""
    episode_id, row = manifest["episode_id"], manifest["row"]
    paths = [mcap_path_of(out, episode_id)] if "mcap" in manifest["formats"] else []
    if "parquet" in manifest["formats"]:
        tables = {table_of_stream(c.removesuffix("_count")) for c, v in row.items() if c.endswith("_count") and v}
        paths += [out / "dataset" / table / f"{episode_id}.parquet" for table in sorted(tables)]
    return paths


def _up_to_date(job: TrialJob, manifest: dict[str, Any] | None, digest: str) -> bool:
    if job.overwrite or manifest is None:
        return False
    same_frames = "parquet" not in job.formats or manifest.get("size") == job.size
    return (
        manifest.get("content_hash") == digest
        and manifest.get("converter_version") == __version__
        and same_frames
        and set(job.formats) <= set(manifest.get("formats", []))
        and all(p.exists() for p in expected_outputs(job.out, manifest))
    )


def remove_episode(out: Path, episode_id: str) -> None:
    """Removes every output of an episode (a trial that now fails has no episode)."""
    mcap_path_of(out, episode_id).unlink(missing_ok=True)
    for table in table_names()[1:]:
        (out / "dataset" / table / f"{episode_id}.parquet").unlink(missing_ok=True)
    manifest_path(out, episode_id).unlink(missing_ok=True)


def _record(job: TrialJob, episode_id: str, digest: str, row: dict[str, Any], previous: dict[str, Any] | None) -> None:
    """Writes the manifest of a converted episode, keeping formats an earlier run of the same
    inputs wrote (``--format mcap`` then ``--format parquet`` gives both)."""
    formats = set(job.formats)
    if previous and previous.get("content_hash") == digest and previous.get("converter_version") == __version__:
        kept = {f for f in previous["formats"] if f not in formats
                and all(p.exists() for p in expected_outputs(job.out, {**previous, "formats": [f]}))}
        formats |= kept
        if "mcap" in kept:
            row["mcap_path"] = previous["row"]["mcap_path"]
    write_manifest(job.out, {"episode_id": episode_id, "content_hash": digest, "converter_version": __version__,
                             "formats": sorted(formats), "size": job.size, "row": row})


def _failed(job: TrialJob, episode_id: str, error: Exception) -> TrialResult:
    remove_episode(job.out, episode_id)
    if isinstance(error, TrialError):
        return TrialResult(episode_id, "failed", str(error))
    return TrialResult(episode_id, "failed", f"{episode_id}: {type(error).__name__}: {error}",
                       traceback=traceback.format_exc())


def convert_one(job: TrialJob) -> TrialResult:
    """Converts one trial (in a worker process); never raises but for interruptions."""
    episode_id = job.path.name
    try:
        if job.source is None:
            raise TrialError(f"{episode_id}: not a trial of any known source ({TRIAL_HINT})")
        inputs = trial_inputs(job)
        digest = content_hash(inputs)
        previous = read_manifest(job.out, episode_id)
        if _up_to_date(job, previous, digest):
            return TrialResult(episode_id, "skipped")
        trial = Trial.open(job.path, job.session_entry)
        with EpisodeWriter(job.out, episode_id, job.formats) as writer:
            episode = SOURCES[job.source].convert_trial(trial, writer, size=job.size, options=job.options)
            episode.inputs, episode.converter_version = inputs, __version__
            episode.report += trial.conflicts()
            row = writer.finish(episode)
        _record(job, episode_id, digest, row, previous)
        return TrialResult(episode_id, "converted", report=episode.report)
    except Exception as error:  # noqa: BLE001 - one bad trial never stops the others
        return _failed(job, episode_id, error)


def convert_rows(job: TrialJob, collect: Callable[[TrialResult], None], on_start: Callable[[int], None] | None) -> None:
    """Converts a tabular grasp set (one episode per row) in this process."""
    try:
        episodes, report = FILE_SOURCES[job.source].read_table(job.path, job.options)
    except TrialError as error:
        raise InputError(str(error)) from None
    if on_start:
        on_start(len(episodes))
    ids = {e.episode_id for e in episodes if isinstance(e, Episode)}
    for manifest in read_manifests(job.out):  # rows that left the file leave no episode behind
        name = manifest["episode_id"]
        if name.startswith(f"{job.path.stem}-") and name[len(job.path.stem) + 1:].isdigit() and name not in ids:
            remove_episode(job.out, name)
    for episode in episodes:
        if not isinstance(episode, Episode):  # this row cannot be read: it fails, the others go on
            collect(_failed(job, episode.episode_id, episode))
            continue
        try:
            if job.options != ConvertOptions():
                episode.inputs["#options"] = job.options.digest()
            digest = content_hash(episode.inputs)
            previous = read_manifest(job.out, episode.episode_id)
            if _up_to_date(job, previous, digest):
                collect(TrialResult(episode.episode_id, "skipped"))
                continue
            episode.converter_version = __version__
            episode.report = [*report, *episode.report]
            _record(job, episode.episode_id, digest, write_episode(episode, job.out, job.formats, size=job.size), previous)
            collect(TrialResult(episode.episode_id, "converted", report=episode.report))
        except Exception as error:  # noqa: BLE001 - one bad row never stops the others
            collect(_failed(job, episode.episode_id, error))


def _init_worker() -> None:
    cv2.setNumThreads(1)  # one trial per core: OpenCV's own threads would only compete


def _pool_context() -> multiprocessing.context.BaseContext:
    """fork when this process has one thread (workers start at once, nothing imported again);
    else forkserver with our modules preloaded (fork after threads can deadlock)."""
    methods = multiprocessing.get_all_start_methods()
    single_threaded = os.path.isdir("/proc/self/task") and len(os.listdir("/proc/self/task")) == 1
    if "fork" in methods and single_threaded:
        return multiprocessing.get_context("fork")
    if "forkserver" in methods:
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload([__name__])
        return context
    return multiprocessing.get_context("spawn")


def _run_pool(jobs: list[TrialJob], workers: int, on_result: Callable[[TrialResult], None]) -> None:
    with ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context(), initializer=_init_worker) as pool:
        futures = {pool.submit(convert_one, job): job for job in jobs}
        for future in as_completed(futures):
            try:
                result = future.result()
            except BrokenProcessPool as error:  # a worker died (segfault, out of memory)
                name = futures[future].path.name
                result = TrialResult(name, "failed", f"{name}: its worker process died ({error})")
            on_result(result)


def convert(
    src: Path,
    out: Path,
    *,
    source: str = "auto",
    formats: tuple[str, ...] = FORMATS,
    jobs: int = 1,
    overwrite: bool = False,
    size: int = DEFAULT_SIZE,
    options: ConvertOptions | None = None,
    on_start: Callable[[int], None] | None = None,
    on_result: Callable[[TrialResult], None] | None = None,
) -> ConvertSummary:
    """Converts a raw session, or one trial folder, into ``out``.

    Args:
        src: A session folder or one trial folder.
        out: The output folder.
        source: ``auto`` or a key of :data:`SOURCES`.
        formats: Any of ``mcap``, ``parquet``.
        jobs: Worker processes (1: convert in this process).
        overwrite: Convert again even where the inputs are unchanged.
        size: Side of the ML-ready frames in Parquet.
        options: Topics, assessment parameters, tabular columns (:class:`ConvertOptions`).
        on_start: Called with the number of trials found (sizes a progress bar).
        on_result: Called after each trial.

    Raises:
        InputError: ``src`` cannot be read as a session or trial, or ``out`` is not a folder.
    """
    if src.is_file():
        return _convert_file(src, out, source=source, formats=formats, overwrite=overwrite, size=size,
                             options=options or ConvertOptions(), on_start=on_start, on_result=on_result)
    trials = find_trials(src, source)
    session = src if len(trials) > 1 or trials[0][0] != src else src.parent
    try:
        labels = read_labels_csv(session)
    except TrialError as error:
        raise InputError(str(error)) from None
    names = {path.name for path, _ in trials}
    orphans = sorted(set(labels) - names) if session == src else []
    notes = [f"{session.name}/labels.csv: rows for trials that are not in the session: "
             f"{', '.join(orphans)} (not read)"] if orphans else []
    _prepare(out)
    todo = [TrialJob(path, kind, out, tuple(formats), overwrite, size, labels.get(path.name, {}),
                     options or ConvertOptions()) for path, kind in trials]
    if on_start:
        on_start(len(todo))
    results, collect = _collector(on_result)
    try:
        workers = min(jobs, len(todo))
        if workers <= 1:
            _init_worker()
            for job in todo:
                collect(convert_one(job))
        else:
            _run_pool(todo, workers, collect)
    finally:
        _write_episodes_table(out)
    return ConvertSummary(sorted(results, key=lambda r: r.episode_id), out, notes)


def _collector(on_result: Callable[[TrialResult], None] | None
               ) -> tuple[list[TrialResult], Callable[[TrialResult], None]]:
    """A results list and the function that appends to it and reports each result."""
    results: list[TrialResult] = []

    def collect(result: TrialResult) -> None:
        results.append(result)
        if on_result:
            on_result(result)

    return results, collect


def _prepare(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)


def _write_episodes_table(out: Path) -> None:
    """Interrupted or not, the episodes table lists exactly the complete episodes."""
    rows = [m["row"] for m in read_manifests(out) if "parquet" in m["formats"]]
    if rows or (out / "dataset").exists():
        write_episodes_table(out / "dataset", rows)


def _convert_file(src: Path, out: Path, *, source: str, formats: tuple[str, ...], overwrite: bool, size: int,
                  options: ConvertOptions, on_start: Callable[[int], None] | None,
                  on_result: Callable[[TrialResult], None] | None) -> ConvertSummary:
    """Converts one tabular file: every row an episode."""
    kind = source if source in FILE_SOURCES else next(
        (name for name, module in FILE_SOURCES.items() if source == "auto" and module.detect_file(src)), None)
    if kind is None:
        known = ", ".join(FILE_SOURCES) or "none"
        raise InputError(f"{src}: a file converts only as a tabular grasp set (--source {known}), "
                         "a session or trial is a folder")
    _prepare(out)
    results, collect = _collector(on_result)
    try:
        convert_rows(TrialJob(src, kind, out, tuple(formats), overwrite, size, {}, options), collect, on_start)
    finally:
        _write_episodes_table(out)
    return ConvertSummary(results, out)
