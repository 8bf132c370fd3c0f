"""Episodes -> Rerun recordings: chosen from a PATH (``tactile-data view``), saved to one ``.rrd``
(one recording per episode), spawned in a viewer or streamed to a running one."""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from urllib.parse import urlsplit

import rerun as rr

from tactile_data import read_episode
from tactile_data.atomic import atomic_path
from tactile_data.episode import Episode
from tactile_data.errors import EpisodeFileError
from tactile_data.formats.parquet_dataset import open_dataset
from tactile_data.locate import IdClaims, locate
from tactile_data.viewer.layout import blueprint
from tactile_data.viewer.record import application_id, log_episode

__all__ = ["DEFAULT_VIEWER_URL", "NoEpisode", "Selection", "episodes_at", "recording", "save", "show"]

DEFAULT_VIEWER_URL = "rerun+http://127.0.0.1:9876/proxy"  # where the SDK's connect_grpc() goes by default
PROBE_TIMEOUT_S = 1.0


class NoEpisode(ValueError):
    """No episode was chosen (or every chosen one was unreadable)."""


@dataclass(frozen=True)
class Selection:
    """Which episodes to show (empty: all)."""

    episodes: Sequence[str] = ()
    labels: Sequence[str] = ()
    objects: Sequence[str] = ()
    sources: Sequence[str] = ()

    def wants(self, episode_id: str, label: str | None, obj: str | None, source: str) -> bool:
        return ((not self.episodes or episode_id in self.episodes) and (not self.labels or label in self.labels)
                and (not self.objects or obj in self.objects) and (not self.sources or source in self.sources))


def episodes_at(path: Path, selection: Selection = Selection(), *,
                on_error: Callable[[EpisodeFileError], None] | None = None) -> Iterator[Episode]:
    """The chosen episodes under ``path``: its MCAP episodes, or, with none, its dataset's (whose
    frames are the ML-ready ones). Episodes are read one at a time, every stream of each before
    it is yielded, so that a damaged file fails before anything of it is logged.

    Args:
        path: A convert output, an ``episodes/`` folder, one ``.mcap`` or a ``dataset/``.
        selection: Which episodes.
        on_error: Told of each episode that cannot be read, which is then skipped (``None``:
            the error is raised).

    Raises:
        NotAnEpisodePath: ``path`` holds no episodes.
        EpisodeFileError: An episode cannot be read, and no ``on_error`` was given.
    """
    located = locate(path)
    if located.mcaps:
        claims = IdClaims()  # a copy beside a file would be one more recording of the same id
        reads: Iterator[Callable[[], Episode | None]] = (partial(_chosen_mcap, mcap, selection, claims)
                                                          for mcap in located.mcaps)
    elif located.dataset is not None:
        dataset = open_dataset(located.dataset)
        reads = (partial(dataset.episode, row["episode_id"]) for row in dataset.episodes.to_dict("records")
                 if selection.wants(row["episode_id"], _text(row["label"]), _text(row["object"]), row["source"]))
    else:
        return
    for read in reads:
        try:
            episode = read()
            if episode is not None:
                for stream in episode.streams:
                    episode.stream(stream)
        except (EpisodeFileError, OSError) as error:
            problem = error if isinstance(error, EpisodeFileError) else EpisodeFileError(
                Path(error.filename or path), f"cannot be read ({error.strerror or error})")
            if on_error is None:
                raise problem from None
            on_error(problem)
            continue
        if episode is not None:
            yield episode


def _text(value: object) -> str | None:
    """A text cell of the episodes table (``None`` where it is empty: NaN)."""
    return value if isinstance(value, str) else None


def _chosen_mcap(mcap: Path, selection: Selection, claims: IdClaims) -> Episode | None:
    episode = read_episode(mcap)
    claims.claim(episode.episode_id, mcap)
    return episode if selection.wants(episode.episode_id, episode.label, episode.object, episode.source) else None


def recording(episode: Episode) -> rr.RecordingStream:
    """An empty recording for ``episode`` (recording id = the episode id; the caller sets its sink)."""
    rec = rr.RecordingStream(application_id(episode), recording_id=episode.episode_id)
    if not rr.is_enabled(rec):
        raise ValueError("Rerun is disabled (the RERUN environment variable is off)")
    return rec


def _log(rec: rr.RecordingStream, episode: Episode) -> None:
    rec.send_recording_name(episode.episode_id)
    rec.send_blueprint(blueprint(episode))
    log_episode(rec, episode)
    rec.flush()


def save(episodes: Iterable[Episode], out: Path, *, on_episode: Callable[[str], None] = lambda _: None) -> int:
    """Writes one ``.rrd`` holding one recording per episode (through a temporary, renamed into
    place: a kill leaves no partial file); returns how many.

    Raises:
        NoEpisode: No episode was chosen.
    """
    with tempfile.TemporaryDirectory(prefix="tactile-view-") as work:  # the system's: cleared by it after a kill
        parts: list[Path] = []
        for episode in episodes:
            part = Path(work) / f"{len(parts)}.rrd"
            rec = recording(episode)
            try:
                rec.save(part)
                _log(rec, episode)
                rec.disconnect()
            except RuntimeError as error:  # the SDK's file writer stopped: the temporary folder is full
                raise OSError(f"cannot write the recordings in {work} ({str(error).strip().splitlines()[0]}; "
                              f"{shutil.disk_usage(work).free // 2**20} MiB free there: set TMPDIR to a "
                              "larger folder)") from None
            parts.append(part)
            on_episode(episode.episode_id)
        if not parts:
            raise NoEpisode("no episode matches the selection")
        with atomic_path(out) as tmp:
            if len(parts) == 1:
                shutil.copyfile(parts[0], tmp)  # the system's temporary folder may be another file system
            else:  # the rerun CLI of the same SDK merges the recordings into one file
                done = subprocess.run([sys.executable, "-m", "rerun", "rrd", "merge", *map(str, parts), "-o", str(tmp)],
                                      capture_output=True, text=True, env={**os.environ, "RERUN_ANALYTICS": "off"})
                if done.returncode:
                    raise OSError(f"{out}: rerun rrd merge failed: {done.stderr.strip().splitlines()[-1:]}")
    return len(parts)


def _viewer_on_path() -> None:
    """The SDK spawns ``rerun`` from PATH: the one installed beside this interpreter (a virtual
    environment's, not activated) is found too."""
    beside = Path(sys.executable).parent
    if shutil.which("rerun") is None and (beside / "rerun").exists():
        os.environ["PATH"] = f"{beside}{os.pathsep}{os.environ.get('PATH', '')}"


def _listening(url: str) -> None:
    """Checks that something accepts connections at a viewer URL's host and port, within
    :data:`PROBE_TIMEOUT_S` (the SDK itself retries for seconds before it gives up).

    Raises:
        ValueError: It is not a URL with a host, or nothing listens there.
    """
    parts = urlsplit(url.removeprefix("rerun+"))
    try:
        host, port = parts.hostname, parts.port or {"http": 80, "https": 443}.get(parts.scheme)
    except ValueError:  # a port that is not a number
        host = port = None
    if not host or port is None:
        raise ValueError(f"--connect {url}: not a viewer URL (such as {DEFAULT_VIEWER_URL})")
    try:
        socket.create_connection((host, port), timeout=PROBE_TIMEOUT_S).close()
    except OSError as error:
        raise ValueError(f"--connect {url}: no Rerun viewer is listening at {host}:{port} "
                         f"({error.strerror or error}; start one with: rerun)") from None


def show(episodes: Iterable[Episode], *, connect: str | None = None,
         on_episode: Callable[[str], None] = lambda _: None) -> int:
    """Streams every episode to a viewer: a spawned one, or the one at ``connect`` (a gRPC URL,
    ``""`` for the default); returns how many.

    Raises:
        ValueError: No display to spawn a viewer on, no viewer at ``connect``, or the viewer
            could not be reached.
        NoEpisode: No episode was chosen.
    """
    count = 0
    if connect is None:
        if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            raise ValueError("no display to open a viewer on (DISPLAY is not set): use --save FILE.rrd or --connect")
        _viewer_on_path()
    else:
        _listening(connect or DEFAULT_VIEWER_URL)
    for episode in episodes:
        rec = recording(episode)
        if connect is None:
            try:
                rec.spawn(connect=True)
            except RuntimeError as error:  # no viewer executable, or it could not start
                raise ValueError(f"cannot start the Rerun viewer: {str(error).strip().splitlines()[0]}") from None
        else:
            try:
                rec.connect_grpc(connect or DEFAULT_VIEWER_URL)
            except RuntimeError as error:
                raise ValueError(f"--connect {connect or DEFAULT_VIEWER_URL}: {str(error).strip().splitlines()[0]}"
                                 ) from None
        try:
            _log(rec, episode)
        except RuntimeError as error:  # the SDK could not deliver (the viewer went away)
            raise ValueError(f"the viewer did not take {episode.episode_id}: {str(error).strip().splitlines()[0]}"
                             ) from None
        count += 1
        on_episode(episode.episode_id)
    if not count:
        raise NoEpisode("no episode matches the selection")
    return count
