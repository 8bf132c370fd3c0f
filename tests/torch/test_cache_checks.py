"""The frame and feature caches check themselves: a damaged entry is built again with a warning
naming it, and a cache that cannot be written (read-only, full) is one line naming the entry."""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from tactile_data.synth.robotiq import synth_robotiq_session
from tactile_data.torch import MomentFeatureDataset, TripletDataset
from torchtools import coded_episode, converted, write_dataset


@pytest.fixture
def root(tmp_path):
    rows = [coded_episode(tmp_path, "a30", fps=30, frames=90),
            coded_episode(tmp_path, "b60", fps=60, frames=180, obj="cup")]
    return write_dataset(tmp_path, rows)


pytestmark = pytest.mark.xdist_group("torch/test_cache_checks")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def robotiq(tmp_path_factory):
    return converted(tmp_path_factory.mktemp("robotiq"), synth_robotiq_session, 4)


def items(dataset: TripletDataset) -> dict[str, np.ndarray]:
    return {item["episode_id"]: item["triplets"].numpy() for item in dataset}


def run_read_only(folder: Path, script: str) -> subprocess.CompletedProcess[str]:
    """Runs a Python script while ``folder`` is read-only: a read-only bind mount in a mount namespace
    of the process's own where we are root (permissions do not bind root), else no write permission."""
    argv = [sys.executable, "-c", textwrap.dedent(script)]
    if os.geteuid() != 0:
        folder.chmod(0o555)
        try:
            return subprocess.run(argv, capture_output=True, text=True, timeout=60)
        finally:
            folder.chmod(0o755)
    if shutil.which("unshare") is None:
        pytest.skip("no unshare(1) to mount the cache read-only")
    mount = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && exec "$@"'
    done = subprocess.run(["unshare", "--mount", "sh", "-c", mount, str(folder), *argv], capture_output=True,
                          text=True, timeout=60)
    if done.stderr.startswith(("unshare:", "mount:")):
        pytest.skip(f"cannot mount the cache read-only here: {done.stderr.strip()}")
    return done


def test_a_truncated_or_altered_entry_is_built_again_with_a_warning_naming_it(root, tmp_path):
    cache = tmp_path / "cache"
    first = items(TripletDataset(root, dtype="uint8", size=16, progress=False))
    frames = sorted(cache.glob("*.u8.npy"))
    times = sorted(cache.glob("*.t_ns.npy"))
    assert len(frames) == len(times) == len(list(cache.glob("*.json"))) == 2
    size = frames[0].stat().st_size
    frames[0].write_bytes(frames[0].read_bytes()[:1000])  # truncated: a memory map of it would not open
    data = bytearray(times[1].read_bytes())
    data[-8:] = np.int64(123).tobytes()  # altered, same size
    times[1].write_bytes(bytes(data))
    with pytest.warns(UserWarning) as caught:
        again = items(TripletDataset(root, dtype="uint8", size=16, progress=False))
    messages = sorted(str(w.message) for w in caught)
    assert messages == sorted([f"{frames[0]}: 1,000 bytes, its record says {size:,}: "
                               "a damaged cache entry, built again",
                               f"{times[1]}: its content differs from its record: a damaged cache entry, built again"])
    assert all(np.array_equal(first[e], again[e]) for e in first)
    assert not list(cache.glob(".~*"))


def test_a_cache_that_cannot_be_written_is_one_line_naming_the_entry_not_a_temporary(root, robotiq, tmp_path):
    cache, empty, full = tmp_path / "ro" / "cache", tmp_path / "ro" / "empty", tmp_path / "full"
    TripletDataset(root, size=16, progress=False, cache_dir=cache)  # a complete cache, then one entry damaged
    damaged = sorted(cache.glob("*.u8.npy"))[0]
    damaged.write_bytes(damaged.read_bytes()[:1000])
    empty.mkdir()
    # read-only: a damaged entry, a missing one, moments; then a full disk (a file size limit stands
    # in for one: writes past it fail with EFBIG, as with ENOSPC)
    done = run_read_only(tmp_path / "ro", f"""
        import resource, signal
        from tactile_data.torch import MomentFeatureDataset, TripletDataset
        from tactile_data.torch.cache import CacheError
        def full():
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
            resource.setrlimit(resource.RLIMIT_FSIZE, (200, 200))
            MomentFeatureDataset({str(robotiq)!r}, progress=False, cache_dir={str(full)!r})
        for make in (lambda: TripletDataset({str(root)!r}, size=16, progress=False, cache_dir={str(cache)!r}),
                     lambda: TripletDataset({str(root)!r}, size=16, progress=False, cache_dir={str(empty)!r}),
                     lambda: MomentFeatureDataset({str(robotiq)!r}, progress=False, cache_dir={str(empty)!r}),
                     full):
            try:
                make()
            except CacheError as error:
                print(error)
        """)
    assert done.returncode == 0, done.stderr
    damage, frames, moments, disk = done.stdout.splitlines()
    assert damage.startswith(f"{damaged}: 1,000 bytes, its record says ")
    assert damage.endswith(": a damaged cache entry that cannot be built again (Read-only file system); "
                           "$TACTILE_DATA_CACHE chooses the cache's folder")
    assert frames.startswith(str(empty / "v2-")) and frames.endswith(
        ".t_ns.npy: cannot write the cache (Read-only file system); $TACTILE_DATA_CACHE chooses its folder")
    assert moments.startswith(str(empty / "moments-v2-")) and ".npz: cannot write the cache (" in moments
    assert disk.startswith(str(full / "moments-v2-"))
    assert disk.endswith(".npz: cannot write the cache (File too large); $TACTILE_DATA_CACHE chooses its folder")
    assert list(full.iterdir()) == [] and not list(empty.iterdir())  # no temporary left
    assert len(MomentFeatureDataset(robotiq, progress=False, cache_dir=full)) == 4  # computed once there is room


def test_a_damaged_moment_cache_is_computed_again_with_a_warning_naming_it(robotiq, tmp_path):
    first = MomentFeatureDataset(robotiq, progress=False).features
    (entry,) = (tmp_path / "cache").glob("moments-*.npz")
    entry.write_bytes(entry.read_bytes()[:300])
    with pytest.warns(UserWarning, match=rf"^{entry}: a damaged cache entry \(\w+\), computed again$"):
        again = MomentFeatureDataset(robotiq, progress=False).features
    assert np.array_equal(first, again)
    entry.unlink()
    os.mkfifo(entry)  # would block np.load until a writer came
    with pytest.warns(UserWarning, match=rf"^{entry}: a damaged cache entry \(NotRegularFile\), computed again$"):
        again = MomentFeatureDataset(robotiq, progress=False).features
    assert np.array_equal(first, again)


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_bars_show_only_when_stderr_is_a_terminal(root, robotiq, monkeypatch, capsys):
    TripletDataset(root, size=16)
    MomentFeatureDataset(robotiq)
    assert capsys.readouterr().err == ""  # a log file, CI
    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    TripletDataset(root, size=32)
    MomentFeatureDataset(robotiq, cache_dir=root.parent / "other")
    assert "caching frames" in terminal.getvalue() and "moment features" in terminal.getvalue()
