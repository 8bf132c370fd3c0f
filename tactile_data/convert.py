"""Raw sessions -> episodes: resume by input hash, a process pool, atomic outputs, one lock.

Output under ``OUT``: ``episodes/<id>.mcap``, ``dataset/`` (Parquet) and the manifests
(:mod:`tactile_data.manifest`). A run holds the lock of OUT, skips episodes whose manifest
matches their inputs and whose outputs are all there with their recorded sizes (and hashes, with
``verify``), and writes each episode beside the old one: an interrupted run leaves each episode as
it was or complete. An episode of the same id from another origin (another session, file or
source) is never replaced but with ``overwrite``; ``prefix`` gives the ids of a session that
joins others in one OUT. ``episodes.parquet`` is brought in step with the manifests at the end of
every run, interrupted or not. With several jobs each trial converts in a process of its own: a
worker that dies fails its trial alone.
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
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from multiprocessing.connection import Connection, wait
from multiprocessing.context import ForkContext, ForkServerContext, SpawnContext
from pathlib import Path
from typing import Any

from tactile_data import __version__
from tactile_data.annotate import prepare_keeping_annotation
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
    origin,
    output_problems,
    read_manifest,
    read_manifests,
    recorded_origin,
    write_manifest,
)
from tactile_data.opencv import cv2
from tactile_data.streams import STREAM_TABLES

__all__ = ["ConvertSummary", "InputError", "TrialResult", "convert"]

LONGEST_SUFFIX = len(".parquet")
MAX_SIZE = 1024  # --size: 4x the default, above the square of a 720p video (larger only inflates the data)
STOP_GRACE_S = 0.5  # how long a stopping worker may take to finish putting an episode in place
# Set (to this process's pid) only while this process starts its forkserver: the forkserver's
# import of this module then also warms it up (:func:`_warm_up`), and takes the variable out of
# its environment.
WARM_UP_VARIABLE = "TACTILE_DATA_WARM_FORKSERVER"
PoolContext = ForkContext | ForkServerContext | SpawnContext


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
    prefix: str = ""  # put before every episode id

    @property
    def episode_id(self) -> str:
        """The id of a trial's episode (a tabular file's rows add theirs to the prefix)."""
        return self.prefix + self.path.name

    def origin(self) -> dict[str, str]:
        assert self.source is not None  # asked only of a job that converts
        return origin(self.source, self.path, self.prefix)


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


def _up_to_date(job: TrialJob, manifest: dict[str, Any], digest: str) -> bool:
    if job.overwrite:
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
                "origin": job.origin(), "formats": sorted(formats | set(job.formats)), "size": job.size,
                "options": asdict(job.options), "row": row, "outputs": outputs}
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


def _resume(job: TrialJob, episode_id: str, digest: str) -> tuple[TrialResult | None, dict[str, Any] | None]:
    """What an earlier run leaves of an episode: its result when there is nothing to convert
    (skipped: unchanged; failed: OUT holds this id from another origin, see
    :func:`_replaced`), else ``None`` and the episode's previous manifest (``None`` without one
    from the same origin: the episode it describes is another's, with ``overwrite``)."""
    previous = read_manifest(job.out, episode_id)
    if previous is None:
        return None, None
    if replaced := _replaced(job, episode_id, digest, previous):
        return TrialResult(episode_id, "failed", replaced), None
    if _up_to_date(job, previous, digest):
        if recorded_origin(previous) is None:  # written before origins were recorded: now it has one
            write_manifest(job.out, {**previous, "origin": job.origin()})
        return TrialResult(episode_id, "skipped"), None
    return None, previous if _same_origin(job, previous) else None


def _same_origin(job: TrialJob, previous: dict[str, Any]) -> bool:
    """Whether a manifest's episode came from the job's input (one that records no origin is
    taken to)."""
    recorded = recorded_origin(previous)
    return recorded is None or recorded == job.origin()


def _replaced(job: TrialJob, episode_id: str, digest: str, previous: dict[str, Any]) -> str | None:
    """Why converting would replace an episode of the same id from another origin (``None``: it
    would not; identical inputs make an identical episode wherever they are, a moved session)."""
    if job.overwrite or previous["content_hash"] == digest or _same_origin(job, previous):
        return None
    recorded, here = recorded_origin(previous), job.origin()
    assert recorded is not None  # _same_origin holds for a manifest without one
    return (f"{episode_id}: OUT holds the episode of this id converted from {recorded['path']} "
            f"({recorded['source']}), kept; {here['path']} ({here['source']}) would replace it (convert with "
            "--prefix NAME to keep both, or --overwrite to replace it)")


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
    inputs = hash_inputs(input_files(job.path, out=job.out), job.path)
    if job.session_entry:
        row = json.dumps(job.session_entry, sort_keys=True).encode()
        inputs["../labels.csv#" + job.path.name] = hashlib.sha256(row).hexdigest()
    if job.options != ConvertOptions():
        inputs["#options"] = job.options.digest()
    return inputs


def convert_one(job: TrialJob) -> TrialResult:
    """Converts one trial (in a worker process); never raises but for interruptions."""
    episode_id = job.episode_id
    try:
        if job.problem is not None or job.source is None:
            raise TrialError(job.problem or f"{episode_id}: no source")
        _check_name(episode_id, job.out)
        inputs = trial_inputs(job)
        digest = content_hash(inputs)
        done, previous = _resume(job, episode_id, digest)
        if done is not None:
            return done
        trial = Trial.open(job.path, job.session_entry)
        with EpisodeWriter(job.out, episode_id, job.formats) as writer:
            episode = SOURCES[job.source].convert_trial(trial, writer, size=job.size, options=job.options)
            episode.episode_id = episode_id  # the trial's name, and the prefix
            episode.inputs, episode.converter_version = inputs, __version__
            episode.report += trial.conflicts()
            _commit(job, episode_id, digest, prepare_keeping_annotation(writer, episode, previous), writer,
                    previous)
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
    for episode in episodes:
        episode.episode_id = job.prefix + episode.episode_id
    ids = {e.episode_id for e in episodes}
    for manifest in read_manifests(job.out):  # rows that left the file leave no episode behind
        name = manifest["episode_id"]
        if name not in ids and _row_of(job, manifest):
            remove_files([*episode_files(job.out, name), manifest_path(job.out, name)])
    for episode in episodes:
        if not isinstance(episode, Episode):  # this row cannot be read: it fails, the others go on
            collect(_failed(job, episode.episode_id, episode))
            continue
        try:
            if job.options != ConvertOptions():
                episode.inputs["#options"] = job.options.digest()
            digest = content_hash(episode.inputs)
            done, previous = _resume(job, episode.episode_id, digest)
            if done is not None:
                collect(done)
                continue
            episode.converter_version = __version__
            episode.report = [*report, *episode.report]
            with EpisodeWriter(job.out, episode.episode_id, job.formats) as writer:
                fill_writer(writer, episode, size=job.size)
                _commit(job, episode.episode_id, digest, prepare_keeping_annotation(writer, episode, previous),
                        writer, previous)
            collect(TrialResult(episode.episode_id, "converted", report=episode.report))
        except Exception as error:  # noqa: BLE001 - one bad row never stops the others
            collect(_failed(job, episode.episode_id, error))


def _row_of(job: TrialJob, manifest: dict[str, Any]) -> bool:
    """Whether an episode was converted from a row of this tabular file. One whose manifest
    records no origin is judged by its id (``<stem>-<row>``) and its source."""
    recorded = recorded_origin(manifest)
    if recorded is not None:
        return recorded == job.origin()
    name, stem = manifest["episode_id"], job.path.stem
    return (manifest["row"].get("source") == job.source and name.startswith(f"{stem}-")
            and name[len(stem) + 1:].isdigit())


# --- the process pool ---------------------------------------------------------------------------

def _init_worker(parent: int) -> None:
    """Workers: one OpenCV thread each, Ctrl-C left to the parent, and death with the parent."""
    cv2.setNumThreads(1)  # one trial per core: OpenCV's own threads would only compete
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _watch(parent)


def _watch(parent: int, stop: int | None = None) -> threading.Thread:
    """Starts the thread of :func:`_exit_with`."""
    thread = threading.Thread(target=_exit_with, args=(parent, stop), daemon=True, name="parent-watch")
    thread.start()
    return thread


def _exit_with(parent: int, stop: int | None = None) -> None:
    """Ends this process when ``parent`` ends, however it ends (a forkserver's workers are not its
    children, so the kernel would not tell them); returns instead once the pipe end ``stop`` is
    readable."""
    stops = [] if stop is None else [stop]
    try:
        fd = os.pidfd_open(parent)
    except (AttributeError, OSError):  # no pidfd (not Linux): poll
        while _alive(parent):
            if select.select(stops, [], [], 0.5)[0]:
                return
    else:
        if fd not in select.select([fd, *stops], [], [])[0]:  # a pidfd is readable once its process exited
            os.close(fd)
            return
    os._exit(1)


@contextmanager
def _ended_with(parent: int) -> Iterator[None]:
    """Ends this process if ``parent`` ends during the block (or has ended)."""
    stop, release = os.pipe()
    watch = _watch(parent, stop)
    try:
        yield
    finally:
        os.write(release, b"\0")
        watch.join()
        os.close(stop)
        os.close(release)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _pool_context() -> PoolContext:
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
        _wait_until_serving(context)
        return context
    return multiprocessing.get_context("spawn")


def _start_forkserver(context: ForkServerContext) -> None:
    """Starts this process's forkserver if it is not running, with the main module and this one
    preloaded and warmed up: every worker forked from it starts ready, in this pool and in every
    later one of this process. The forkserver does this once; its workers would each do it for
    every pool.

    The variable is in the environment only while the forkserver is spawned (a subprocess that
    another thread starts meanwhile may see it: it would only warm up, for nothing)."""
    from multiprocessing import forkserver

    context.set_forkserver_preload(["__main__", __name__])
    os.environ[WARM_UP_VARIABLE] = str(os.getpid())
    try:
        forkserver.ensure_running()
    finally:
        os.environ.pop(WARM_UP_VARIABLE, None)


def _wait_until_serving(context: ForkServerContext) -> None:
    """Waits until the forkserver serves, interruptibly. It answers its first request only once
    warm (seconds under load), and a worker's start holds signals back (:func:`_start_worker`):
    the wait is a process that does nothing, started in a thread of its own. Interrupted, the
    thread is left to finish it (or the forkserver, ending with this process, never forks it)."""
    probe = context.Process(target=_nothing, daemon=True, name="forkserver probe")
    starting = threading.Thread(target=probe.start, daemon=True, name="forkserver-probe")
    starting.start()
    starting.join()
    probe.join()


def _nothing() -> None:
    """The process of :func:`_wait_until_serving`."""


def _warm_up() -> None:
    """Converts a tiny synthetic exoskeleton trial in a temporary folder and forgets it: what
    conversions import or build on first use (ROS types and their CDR serialisers, the Parquet
    and MCAP writers, lazily imported modules) is then ready in this process. Best effort: a
    failure here only leaves the process cold."""
    cv2.setNumThreads(1)  # as in the workers: no OpenCV thread pool, which a forked child would lack
    try:
        SOURCES.load_all()  # every source, not only the exoskeleton's below (each is imported when first used)
        FILE_SOURCES.load_all()
        with tempfile.TemporaryDirectory(prefix="tactile-data-warm-up-") as tmp_name:
            from tactile_data.synth.exo import synth_exo_session  # only here: convert needs no synthesiser

            tmp = Path(tmp_name)
            synth_exo_session(tmp / "raw", episodes=1, width=64, height=36, duration_s=1.1)
            (tmp / "out").mkdir()
            convert_one(TrialJob(tmp / "raw" / "trial_000", "exo", tmp / "out", FORMATS, True, False, DEFAULT_SIZE,
                                 {}))
    except Exception:  # noqa: BLE001 - a cold worker is slower, never wrong
        pass


def _work(job: TrialJob, results: Connection, parent: int) -> None:
    """A worker process: converts one trial and sends its result back."""
    _init_worker(parent)
    results.send(convert_one(job))


@dataclass
class Worker:
    """One trial converting in a process of its own: a worker that dies (a segfault, the
    out-of-memory killer) fails its trial alone, and the next trial starts in a fresh process."""

    job: TrialJob
    process: multiprocessing.process.BaseProcess
    results: Connection  # readable once the result is there or the worker is gone

    def result(self) -> TrialResult:
        """Its trial's result, or the trial's failure when the worker died without one."""
        try:
            result: TrialResult | None = self.results.recv()
        except (EOFError, OSError):  # nothing, or half a result
            result = None
        self.results.close()
        self.process.join()
        if result is not None:
            return result
        name = self.job.episode_id
        return TrialResult(name, "failed", f"{name}: its worker process died ({_ending(self.process.exitcode)}); "
                                           "the other trials went on")


def _ending(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


def _start_worker(context: PoolContext, job: TrialJob, running: dict[Connection, Worker]) -> None:
    """Starts a process converting ``job`` (in ``running`` before it starts). Signals wait for the
    start (a few milliseconds: the forkserver is warm): a worker started halfway would read half
    its data, print a traceback, or convert on unseen."""
    results, sender = context.Pipe(duplex=False)
    process = context.Process(target=_work, args=(job, sender, os.getpid()), name=f"convert {job.path.name}",
                              daemon=True)
    running[results] = Worker(job, process, results)
    with signals_deferred():
        try:
            process.start()
        finally:
            sender.close()  # the worker has its own: its end of the pipe closes with it


def _stop(workers: Iterable[Worker]) -> None:
    """Stops workers at once. SIGTERM ends a worker at once, except during the few renames that
    put an episode in place (held back there); SIGKILL follows for any that does not end within
    :data:`STOP_GRACE_S`. The caller removes their temporaries."""
    workers = list(workers)
    started = [w.process for w in workers if w.process.pid is not None]  # a start that failed has none
    for process in started:
        process.terminate()
    deadline = time.monotonic() + STOP_GRACE_S
    for process in started:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join()
    for worker in workers:
        worker.results.close()


def _run_pool(jobs: list[TrialJob], workers: int, on_result: Callable[[TrialResult], None]) -> None:
    """Converts the trials in up to ``workers`` processes at a time, one process per trial."""
    context = _pool_context()
    waiting = deque(jobs)
    running: dict[Connection, Worker] = {}
    try:
        while waiting or running:
            while waiting and len(running) < workers:
                _start_worker(context, waiting.popleft(), running)
            ready = set(wait(list(running)))
            for results in [r for r in running if r in ready]:
                on_result(running.pop(results).result())
    except BaseException:
        _stop(running.values())
        raise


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
    prefix: str = "",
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
        size: Side of the ML-ready frames in Parquet (1 to :data:`MAX_SIZE`).
        prefix: Put before every episode id: sessions whose trials share names can be
            converted into one ``out`` (``exo-`` and ``barrett-``: ``exo-trial_000``, ...).
        options: Topics, assessment parameters, tabular columns (:class:`ConvertOptions`).
        on_start: Called with the number of trials found (sizes a progress bar).
        on_result: Called after each trial.

    Raises:
        InputError: ``src`` cannot be read as a session, trial or table (a convert output is
            none), ``out`` is not a folder, or ``size`` or ``prefix`` cannot be used.
        OutputInUse: Another process is converting or annotating into ``out``.
    """
    options = options or ConvertOptions()
    _check_settings(size, prefix)
    if src.is_file():
        kind = _file_source(src, source)
        todo = [TrialJob(src, kind, out, tuple(formats), overwrite, verify, size, {}, options, prefix=prefix)]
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
                         labels.get(t.path.name, {}), options, t.problem, prefix) for t in found.trials]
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


def _check_settings(size: int, prefix: str) -> None:
    """Refuses a frame size or an id prefix that cannot make outputs, before anything is read."""
    if not 1 <= size <= MAX_SIZE:
        raise InputError(f"--size {size}: the side of the ML-ready frames is 1 to {MAX_SIZE} pixels")
    if prefix and (not prefix.isprintable() or "/" in prefix or prefix.startswith(".")):
        raise InputError(f"--prefix {ascii(prefix)}: it begins every episode's file name: printable, no '/', "
                         "not starting with '.'")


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
    """The folders of OUT that hold our files (and may hold our temporaries), but those reached
    through a link: a linked folder is not OUT's own (another output may be writing there)."""
    dataset, real = out / "dataset", out.resolve()
    folders = [out / "episodes", dataset, out / STATE_DIR, *(dataset / t for t in STREAM_TABLES)]
    return [f for f in folders if f.resolve() == real / f.relative_to(out)]


def _remove_temporaries(out: Path) -> None:
    remove_stale_temporaries(_own_folders(out))


def _write_episodes_table(out: Path) -> None:
    """Interrupted or not, the episodes table lists exactly the complete episodes."""
    rows = [m["row"] for m in read_manifests(out) if "parquet" in m["formats"]]
    if rows or (out / "dataset").exists():
        write_episodes_table(out / "dataset", rows)


def _warm_forkserver() -> None:
    """In the forkserver that :func:`_start_forkserver` spawned (it imports this module): warms it
    up, Ctrl-C left to the parent meanwhile (as the forkserver leaves it once it serves), ending
    if the parent ends (a convert stopped meanwhile leaves no forkserver behind); then freezes
    what it holds out of the garbage collector's sight, so that the collections of the workers
    forked from it do not copy its memory page by page."""
    parent = os.environ.pop(WARM_UP_VARIABLE, "")
    if not parent.isdigit() or threading.current_thread() is not threading.main_thread():
        return
    interrupt = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with _ended_with(int(parent)):
            _warm_up()
    finally:
        signal.signal(signal.SIGINT, interrupt)
    gc.collect()
    gc.freeze()


_warm_forkserver()
