"""Raw sessions -> episodes: resume by input hash, a process pool, atomic outputs, one lock.

Output under ``OUT``: ``episodes/<id>.mcap``, ``dataset/`` (Parquet) and the manifests
(:mod:`tactile_data.manifest`). A run holds the lock of OUT, skips episodes whose manifest
matches their inputs and whose outputs are all there with their recorded sizes (and hashes, with
``verify``), and writes each episode beside the old one: an interrupted run leaves each episode as
it was or complete. ``episodes.parquet`` is brought in step with the manifests at the end of every
run, interrupted or not.
"""

from __future__ import annotations

import errno
import gc
import hashlib
import json
import multiprocessing
import os
import select
import signal
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterable
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from tactile_data import __version__
from tactile_data.atomic import DiskFull, remove_stale_temporaries, signals_deferred
from tactile_data.converters import FILE_SOURCES, SOURCES
from tactile_data.converters.trial import (
    MAX_DATA_BYTES,
    ConvertOptions,
    Trial,
    check_file,
    hash_inputs,
    read_labels_csv,
)
from tactile_data.discover import InputError, find_trials, input_files
from tactile_data.episode import Episode, Note
from tactile_data.errors import TrialError
from tactile_data.formats.episode_record import content_hash
from tactile_data.formats.episode_writer import FORMATS, EpisodeWriter, fill_writer, mcap_path_of
from tactile_data.formats.parquet_dataset import write_episodes_table
from tactile_data.frames import DEFAULT_SIZE
from tactile_data.lock import OutputError, output_lock
from tactile_data.manifest import (
    STATE_DIR,
    file_record,
    manifest_path,
    output_problems,
    read_manifest,
    read_manifests,
)
from tactile_data.opencv import cv2
from tactile_data.streams import STREAM_TABLES

__all__ = ["ConvertSummary", "InputError", "TrialResult", "convert"]

LONGEST_SUFFIX = len(".parquet")
STOP_GRACE_S = 2.0  # how long a stopping worker may take to finish putting an episode in place
# Set only while this process starts its forkserver: the forkserver's import of this module then
# also warms it up (:func:`_warm_up`), and takes the variable out of its environment.
WARM_UP_VARIABLE = "TACTILE_DATA_WARM_FORKSERVER"


@dataclass(frozen=True)
class TrialJob:
    path: Path
    source: str | None
    out: Path
    formats: tuple[str, ...]
    overwrite: bool
    verify: bool
    size: int
    session_entry: dict[str, str]
    options: ConvertOptions = field(default_factory=ConvertOptions)
    problem: str | None = None  # why the folder cannot be converted (found while detecting)


@dataclass
class TrialResult:
    """What became of one trial: ``converted``, ``skipped`` (inputs unchanged) or ``failed``."""

    episode_id: str
    status: str
    error: str | None = None
    report: list[Note] = field(default_factory=list)
    traceback: str | None = None
    kept_previous: bool = False  # failed, and its episode from an earlier run is still there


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


# --- one episode's files ------------------------------------------------------------------------

def episode_files(out: Path, episode_id: str) -> list[Path]:
    """Every place an output of the episode may be (whether there or not)."""
    return [mcap_path_of(out, episode_id),
            *(out / "dataset" / table / f"{episode_id}.parquet" for table in STREAM_TABLES)]


def remove_files(paths: Iterable[Path]) -> None:
    """Removes the files that are there (a name too long for the folder cannot be)."""
    for path in paths:
        try:
            path.unlink(missing_ok=True)
        except OSError as error:
            if error.errno != errno.ENAMETOOLONG:
                raise


def _up_to_date(job: TrialJob, manifest: dict[str, Any] | None, digest: str) -> bool:
    if job.overwrite or manifest is None:
        return False
    return (
        manifest.get("content_hash") == digest
        and manifest.get("converter_version") == __version__
        and ("parquet" not in job.formats or manifest.get("size") == job.size)
        and set(job.formats) <= set(manifest["formats"])
        and not output_problems(job.out, manifest, rehash=job.verify)
    )


def _kept(job: TrialJob, digest: str, previous: dict[str, Any] | None) -> tuple[set[str], dict[str, Any]]:
    """The formats (and their output records) that an earlier run of the same inputs wrote and
    this one does not (``--format mcap`` then ``--format parquet`` gives both)."""
    if not previous or previous["content_hash"] != digest or previous["converter_version"] != __version__:
        return set(), {}
    formats, records = set(), {}
    for fmt in set(previous["formats"]) - set(job.formats):
        mine = {rel: r for rel, r in previous["outputs"].items() if (rel.endswith(".mcap")) == (fmt == "mcap")}
        if mine and not output_problems(job.out, {**previous, "outputs": mine}, rehash=job.verify):
            formats.add(fmt)
            records.update(mine)
    return formats, records


def _commit(job: TrialJob, episode_id: str, digest: str, row: dict[str, Any], writer: EpisodeWriter,
            previous: dict[str, Any] | None) -> None:
    """Puts a converted episode in place as one unit: its files, the removal of files that no
    format of it holds any more (a format not written this time, a table it no longer has), and
    its manifest, last."""
    formats, outputs = _kept(job, digest, previous)
    if "mcap" in formats and previous:
        row["mcap_path"] = previous["row"]["mcap_path"]
    outputs.update({t.relative_to(job.out).as_posix(): file_record(tmp) for t, tmp in writer.stage.files.items()})
    writer.stage.remove(p for p in episode_files(job.out, episode_id)
                        if p.relative_to(job.out).as_posix() not in outputs)
    manifest = {"episode_id": episode_id, "content_hash": digest, "converter_version": __version__,
                "formats": sorted(formats | set(job.formats)), "size": job.size, "options": asdict(job.options),
                "row": row, "outputs": outputs}
    writer.stage.write_bytes(manifest_path(job.out, episode_id), json.dumps(manifest, indent=1).encode())
    writer.commit()


def _failed(job: TrialJob, episode_id: str, error: Exception) -> TrialResult:
    """A failed trial. Its episode from earlier inputs, if any, is kept: the raw files may be what
    broke, and that episode may be the only good copy (the result says so)."""
    kept = read_manifest(job.out, episode_id) is not None
    if isinstance(error, TrialError):
        return TrialResult(episode_id, "failed", str(error), kept_previous=kept)
    if isinstance(error, DiskFull):
        return TrialResult(episode_id, "failed", f"{episode_id}: {error}", kept_previous=kept)
    first = str(error).splitlines()[0] if str(error) else ""
    return TrialResult(episode_id, "failed", f"{episode_id}: {type(error).__name__}: {first}",
                       traceback=traceback.format_exc(), kept_previous=kept)


def _check_name(episode_id: str, out: Path) -> None:
    if not episode_id.isprintable():
        raise TrialError(f"{ascii(episode_id)}: the name holds control characters (a newline?); rename the folder")
    limit = os.pathconf(out, "PC_NAME_MAX") - LONGEST_SUFFIX
    if len(os.fsencode(episode_id)) > limit:
        raise TrialError(f"{episode_id[:40]}...: the name is {len(os.fsencode(episode_id))} bytes; output "
                         f"files need it at most {limit}")


# --- trials -------------------------------------------------------------------------------------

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


def convert_one(job: TrialJob) -> TrialResult:
    """Converts one trial (in a worker process); never raises but for interruptions."""
    episode_id = job.path.name
    try:
        if job.problem is not None or job.source is None:
            raise TrialError(job.problem or f"{episode_id}: no source")
        _check_name(episode_id, job.out)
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
            _commit(job, episode_id, digest, writer.prepare(episode), writer, previous)
        return TrialResult(episode_id, "converted", report=episode.report)
    except Exception as error:  # noqa: BLE001 - one bad trial never stops the others
        return _failed(job, episode_id, error)


def convert_rows(job: TrialJob, collect: Callable[[TrialResult], None],
                 on_start: Callable[[int], None] | None) -> None:
    """Converts a tabular grasp set (one episode per row) in this process."""
    assert job.source is not None  # a tabular file has its source before it becomes a job
    try:
        check_file(job.path, job.path.name, MAX_DATA_BYTES)
        episodes, report = FILE_SOURCES[job.source].read_table(job.path, job.options)
    except TrialError as error:
        raise InputError(str(error)) from None
    if on_start:
        on_start(len(episodes))
    ids = {e.episode_id for e in episodes if isinstance(e, Episode)}
    for manifest in read_manifests(job.out):  # rows that left the file leave no episode behind
        name = manifest["episode_id"]
        if name.startswith(f"{job.path.stem}-") and name[len(job.path.stem) + 1:].isdigit() and name not in ids:
            remove_files([*episode_files(job.out, name), manifest_path(job.out, name)])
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
            with EpisodeWriter(job.out, episode.episode_id, job.formats) as writer:
                fill_writer(writer, episode, size=job.size)
                _commit(job, episode.episode_id, digest, writer.prepare(episode), writer, previous)
            collect(TrialResult(episode.episode_id, "converted", report=episode.report))
        except Exception as error:  # noqa: BLE001 - one bad row never stops the others
            collect(_failed(job, episode.episode_id, error))


# --- the process pool ---------------------------------------------------------------------------

def _init_worker(parent: int) -> None:
    """Workers: one OpenCV thread each, Ctrl-C left to the parent, and death with the parent."""
    cv2.setNumThreads(1)  # one trial per core: OpenCV's own threads would only compete
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    threading.Thread(target=_exit_with, args=(parent,), daemon=True, name="parent-watch").start()


def _exit_with(parent: int) -> None:
    """Ends this worker when the converting process ends, however it ends (a forkserver's
    workers are not its children, so the kernel would not tell them)."""
    try:
        fd = os.pidfd_open(parent)
    except (AttributeError, OSError):  # no pidfd (not Linux): poll
        while _alive(parent):
            time.sleep(0.5)
    else:
        select.select([fd], [], [])  # readable once the process has exited
    os._exit(1)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _pool_context() -> multiprocessing.context.BaseContext:
    """fork when this process has one thread (workers start at once, nothing imported again);
    else forkserver (fork after threads can deadlock), started warm (:func:`_start_forkserver`).

    Importing numpy, OpenCV or pyarrow starts native threads (OpenBLAS, jemalloc), so a process
    that has imported this module uses the forkserver."""
    methods = multiprocessing.get_all_start_methods()
    single_threaded = os.path.isdir("/proc/self/task") and len(os.listdir("/proc/self/task")) == 1
    if "fork" in methods and single_threaded:
        return multiprocessing.get_context("fork")
    if "forkserver" in methods:
        context = multiprocessing.get_context("forkserver")
        _start_forkserver(context)
        return context
    return multiprocessing.get_context("spawn")


def _start_forkserver(context: multiprocessing.context.BaseContext) -> None:
    """Starts this process's forkserver if it is not running, with the main module and this one
    preloaded and warmed up: every worker forked from it starts ready, in this pool and in every
    later one of this process. The forkserver does this once; its workers would each do it for
    every pool.

    The variable is in the environment only while the forkserver is spawned (a subprocess that
    another thread starts meanwhile may see it: it would only warm up, for nothing)."""
    from multiprocessing import forkserver

    context.set_forkserver_preload(["__main__", __name__])
    os.environ[WARM_UP_VARIABLE] = "1"
    try:
        forkserver.ensure_running()
    finally:
        os.environ.pop(WARM_UP_VARIABLE, None)


def _warm_up() -> None:
    """Converts a tiny synthetic exoskeleton trial in a temporary folder and forgets it: what
    conversions import or build on first use (ROS types and their CDR serialisers, the Parquet
    and MCAP writers, lazily imported modules) is then ready in this process. Best effort: a
    failure here only leaves the process cold."""
    cv2.setNumThreads(1)  # as in the workers: no OpenCV thread pool, which a forked child would lack
    try:
        with tempfile.TemporaryDirectory(prefix="tactile-data-warm-up-") as tmp_name:
            from tactile_data.synth.exo import synth_exo_session  # only here: convert needs no synthesiser

            tmp = Path(tmp_name)
            synth_exo_session(tmp / "raw", episodes=1, width=64, height=36, duration_s=1.1)
            (tmp / "out").mkdir()
            convert_one(TrialJob(tmp / "raw" / "trial_000", "exo", tmp / "out", FORMATS, True, False, DEFAULT_SIZE,
                                 {}))
    except Exception:  # noqa: BLE001 - a cold worker is slower, never wrong
        pass


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stops a pool at once: pending trials cancelled, running ones abandoned. SIGTERM ends a
    worker at once, except during the few renames that put an episode in place (held back
    there); SIGKILL follows for any that does not end. The caller removes their temporaries."""
    processes = list(getattr(pool, "_processes", {}).values())  # the executor offers no terminate
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    deadline = time.monotonic() + STOP_GRACE_S
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join()
    pool.shutdown(wait=True)


def _run_pool(jobs: list[TrialJob], workers: int, on_result: Callable[[TrialResult], None]) -> None:
    pool: ProcessPoolExecutor | None = None
    try:
        with signals_deferred():  # a worker half-started by an interrupted submit would outlive us
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=_pool_context(), initializer=_init_worker,
                                       initargs=(os.getpid(),))
            futures: dict[Future[TrialResult], TrialJob] = {pool.submit(convert_one, job): job for job in jobs}
        for future in as_completed(futures):
            try:
                result = future.result()
            except BrokenProcessPool as error:  # a worker died (segfault, out of memory)
                name = futures[future].path.name
                result = TrialResult(name, "failed", f"{name}: its worker process died ({error})")
            on_result(result)
    except BaseException:
        if pool is not None:
            _stop(pool)
        raise
    pool.shutdown(wait=True)


# --- convert ------------------------------------------------------------------------------------

def convert(
    src: Path,
    out: Path,
    *,
    source: str = "auto",
    formats: tuple[str, ...] = FORMATS,
    jobs: int = 1,
    overwrite: bool = False,
    verify: bool = False,
    size: int = DEFAULT_SIZE,
    options: ConvertOptions | None = None,
    on_start: Callable[[int], None] | None = None,
    on_result: Callable[[TrialResult], None] | None = None,
) -> ConvertSummary:
    """Converts a raw session, one trial folder, or one tabular file into ``out``.

    Args:
        src: A session folder, one trial folder, or a tabular file.
        out: The output folder.
        source: ``auto`` or a key of :data:`SOURCES` / :data:`FILE_SOURCES`.
        formats: Any of ``mcap``, ``parquet``.
        jobs: Worker processes (1: convert in this process).
        overwrite: Convert again even where the inputs are unchanged.
        verify: Also re-hash the outputs of unchanged episodes; convert again what differs.
        size: Side of the ML-ready frames in Parquet.
        options: Topics, assessment parameters, tabular columns (:class:`ConvertOptions`).
        on_start: Called with the number of trials found (sizes a progress bar).
        on_result: Called after each trial.

    Raises:
        InputError: ``src`` cannot be read as a session, trial or table, or ``out`` is not a folder.
        OutputInUse: Another process is converting or annotating into ``out``.
    """
    options = options or ConvertOptions()
    if src.is_file():
        kind = _file_source(src, source)
        todo = [TrialJob(src, kind, out, tuple(formats), overwrite, verify, size, {}, options)]
        notes: list[str] = []
    else:
        found = find_trials(src, source, out=out)
        try:
            labels = read_labels_csv(found.session)
        except TrialError as error:
            raise InputError(str(error)) from None
        names = {t.path.name for t in found.trials}
        orphans = sorted(set(labels) - names) if found.session == src else []
        notes = found.notes + ([f"{found.session.name}/labels.csv: rows for trials that are not in the session: "
                                f"{', '.join(orphans)} (not read)"] if orphans else [])
        todo = [TrialJob(t.path, t.source, out, tuple(formats), overwrite, verify, size,
                         labels.get(t.path.name, {}), options, t.problem) for t in found.trials]
    _make_folder(out)
    results, collect = _collector(on_result)
    with output_lock(out):
        _remove_temporaries(out)
        try:
            if src.is_file():
                convert_rows(todo[0], collect, on_start)
            else:
                _convert_trials(todo, jobs, collect, on_start)
        finally:
            with signals_deferred():  # a second Ctrl-C must not leave the table behind the manifests
                _remove_temporaries(out)
                _write_episodes_table(out)
    return ConvertSummary(sorted(results, key=lambda r: r.episode_id), out, notes)


def _convert_trials(todo: list[TrialJob], jobs: int, collect: Callable[[TrialResult], None],
                    on_start: Callable[[int], None] | None) -> None:
    if on_start:
        on_start(len(todo))
    workers = min(jobs, len(todo))
    if workers > 1:
        _run_pool(todo, workers, collect)
        return
    cv2.setNumThreads(1)
    for job in todo:
        collect(convert_one(job))


def _file_source(src: Path, source: str) -> str:
    kind = source if source in FILE_SOURCES else next(
        (name for name, module in FILE_SOURCES.items() if source == "auto" and module.detect_file(src)), None)
    if kind is None:
        known = ", ".join(FILE_SOURCES) or "none"
        raise InputError(f"{src}: a file converts only as a tabular grasp set (--source {known}), "
                         "a session or trial is a folder")
    return kind


def _collector(on_result: Callable[[TrialResult], None] | None
               ) -> tuple[list[TrialResult], Callable[[TrialResult], None]]:
    """A results list and the function that appends to it and reports each result."""
    results: list[TrialResult] = []

    def collect(result: TrialResult) -> None:
        results.append(result)
        if on_result:
            on_result(result)

    return results, collect


def _make_folder(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{out}: cannot be made ({error.strerror or error})") from None


def _own_folders(out: Path) -> list[Path]:
    """The folders of OUT that hold our files (and may hold our temporaries)."""
    dataset = out / "dataset"
    return [out / "episodes", dataset, out / STATE_DIR, *(dataset / t for t in STREAM_TABLES)]


def _remove_temporaries(out: Path) -> None:
    remove_stale_temporaries(_own_folders(out))


def _write_episodes_table(out: Path) -> None:
    """Interrupted or not, the episodes table lists exactly the complete episodes."""
    rows = [m["row"] for m in read_manifests(out) if "parquet" in m["formats"]]
    if rows or (out / "dataset").exists():
        write_episodes_table(out / "dataset", rows)


def _warm_forkserver() -> None:
    """In the forkserver that :func:`_start_forkserver` spawned (it imports this module): warms it
    up, Ctrl-C left to the parent meanwhile (as the forkserver leaves it once it serves); then
    freezes what it holds out of the garbage collector's sight, so that the collections of the
    workers forked from it do not copy its memory page by page."""
    if os.environ.pop(WARM_UP_VARIABLE, None) != "1" or threading.current_thread() is not threading.main_thread():
        return
    interrupt = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        _warm_up()
    finally:
        signal.signal(signal.SIGINT, interrupt)
    gc.collect()
    gc.freeze()


_warm_forkserver()
