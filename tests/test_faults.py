"""Convert under faults: locks, clean-up, full disks, corrupt state, signals, inputs of the wrong kind."""

from __future__ import annotations

import errno
import gc
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

import tactile_data as td
from tactile_data.cli import main
from tactile_data.convert import InputError, convert
from tactile_data.locate import locate
from tactile_data.lock import OutputInUse, output_lock
from tactile_data.manifest import manifest_path, read_manifest
from tactile_data.synth.exo import synth_exo_session
from tactile_data.validate import validate

SMALL = {"width": 160, "height": 90, "duration_s": 2.0}
CLI = [sys.executable, "-m", "tactile_data.cli"]


pytestmark = pytest.mark.xdist_group("test_faults")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    raw = tmp_path_factory.mktemp("raw")
    synth_exo_session(raw, episodes=3, seed=7, **SMALL)
    return raw


@pytest.fixture
def raw(session, tmp_path) -> Path:
    return Path(shutil.copytree(session, tmp_path / "raw"))


@pytest.fixture
def out(raw, tmp_path) -> Path:
    out = tmp_path / "out"
    assert not convert(raw, out).failed
    return out


def files_of(out: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file() and p.name != "lock"}


def run_cli(*args: str, **kwargs) -> subprocess.CompletedProcess:  # noqa: ANN003
    env = {**os.environ, "PYTHONWARNINGS": "default"}
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120, env=env, **kwargs)


# --- 4, 5: one run at a time; clean-up of our own temporaries only -----------------------------

def test_a_second_run_into_a_locked_output_exits_2_naming_the_holder(raw, out):
    with output_lock(out):
        result = run_cli("convert", str(raw), str(out), "--quiet")
        annotated = run_cli("annotate", str(out), "--quiet")
    assert result.returncode == annotated.returncode == 2
    assert result.stderr.strip() == f"error: {out} is in use by tactile-data pid {os.getpid()}"
    assert f"in use by tactile-data pid {os.getpid()}" in annotated.stderr
    with pytest.raises(OutputInUse), output_lock(out), output_lock(out):
        pass
    assert convert(raw, out).count("skipped") == 3  # the lock went with its holder


def test_clean_up_removes_only_our_temporaries_in_our_folders(raw, out):
    theirs = [out / "notes" / ".draft.docx.tmp-9", out / "raw_copy" / "episodes" / ".~td.1.2.tmp",
              out / "episodes" / ".x.mcap.tmp-3", out / "episodes" / "trial.tmp-3.mcap"]
    for path in theirs:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("a user's file")
    ours = [out / "episodes" / ".~td.123.4.tmp", out / "dataset" / "imu" / ".~td.9.0.tmp"]
    for path in ours:
        path.write_text("left by a killed run")
    convert(raw, out)
    assert all(p.exists() for p in theirs) and not any(p.exists() for p in ours)


def test_temporaries_are_short_so_long_names_convert(raw, tmp_path):
    long_name = "t" * 240
    (raw / "trial_000").rename(raw / long_name)
    too_long = "u" * 250
    (raw / "trial_001").rename(raw / too_long)
    summary = convert(raw, tmp_path / "out")
    assert {r.episode_id: r.status for r in summary.results} == {long_name: "converted", too_long: "failed",
                                                                  "trial_002": "converted"}
    [failed] = summary.failed
    assert "the name is 250 bytes; output files need it at most 247" in failed.error
    assert validate(locate(tmp_path / "out")) == []


# --- 6: never destroy the old before the new is complete --------------------------------------

def test_a_full_disk_keeps_the_previous_episode(raw, out, monkeypatch):
    before = files_of(out)

    def full(fd: int) -> None:  # delayed allocation: the disk fills when the data is flushed
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    summary = convert(raw, out, overwrite=True)
    assert summary.count("failed") == 3
    error = summary.failed[0].error
    assert "\n" not in error and "out of disk space writing" in error and "trial_000" in error and "free" in error
    monkeypatch.undo()
    assert files_of(out) == before  # nothing removed, nothing half-written
    assert validate(locate(out)) == []


def test_a_real_full_disk_fails_cleanly_and_keeps_what_was_there(session, tmp_path):
    mount = tmp_path / "small"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(mount)], capture_output=True).returncode:
        pytest.skip("cannot mount a small tmpfs here")
    try:
        out = mount / "out"
        first = convert(session / "trial_000", out)
        assert not first.failed
        before = files_of(out)
        (mount / "filler").write_bytes(b"\0" * (shutil.disk_usage(mount).free - 20_000))
        result = run_cli("convert", str(session / "trial_000"), str(out), "--overwrite", "--quiet")
        assert result.returncode == 1, result.stderr
        [line] = [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]
        assert "out of disk space writing" in line and "Traceback" not in result.stderr
        assert files_of(out) == before
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.mark.parametrize("damage", [b"", b"{not json", b'{"episode_id": "trial_001"}'])
def test_an_unreadable_manifest_means_convert_again_never_delete(raw, out, damage):
    manifest_path(out, "trial_001").write_bytes(damage)
    summary = convert(raw, out)
    assert {r.episode_id: r.status for r in summary.results}["trial_001"] == "converted"
    assert read_manifest(out, "trial_001") is not None
    assert validate(locate(out)) == []


# --- 1, 7: outputs checked on resume; nothing written that validate rejects ----------------------

def test_missing_or_resized_outputs_are_converted_again(raw, out):
    (out / "dataset" / "imu" / "trial_000.parquet").unlink()
    with (out / "episodes" / "trial_001.mcap").open("ab") as f:
        f.write(b"junk")
    summary = convert(raw, out)
    assert [r.episode_id for r in summary.results if r.status == "converted"] == ["trial_000", "trial_001"]
    assert validate(locate(out)) == []


def test_verify_rehashes_and_converts_a_changed_file_again(raw, out):
    path = out / "dataset" / "displacement" / "trial_002.parquet"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01  # same size: only a hash sees it
    path.write_bytes(bytes(data))
    assert convert(raw, out).count("skipped") == 3
    summary = convert(raw, out, verify=True)
    assert [r.episode_id for r in summary.results if r.status == "converted"] == ["trial_002"]
    assert validate(locate(out)) == []


def test_formats_not_written_this_time_leave_no_stale_tables(raw, out):
    log = raw / "trial_000" / "displacement.csv"
    log.write_text("\n".join(log.read_text().splitlines()[:-10]) + "\n")  # the inputs change
    convert(raw, out, formats=("mcap",))
    assert not list((out / "dataset").rglob("trial_000.parquet"))
    assert "trial_000" not in set(td.open_dataset(out).episodes["episode_id"])
    assert read_manifest(out, "trial_000")["formats"] == ["mcap"]
    assert validate(locate(out)) == []


def test_resume_touches_nothing(raw, out):
    stamps = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file() and p.name != "lock"}
    time.sleep(0.01)
    assert convert(raw, out).count("skipped") == 3
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


# --- 2, 10, 14, 16: discovery ------------------------------------------------------------------

def test_a_detection_crash_fails_that_trial_only(raw, tmp_path, monkeypatch):
    from tactile_data.converters import exo

    original = exo.detect

    def crash(folder: Path) -> bool:
        if folder.name == "trial_001":
            raise UnicodeDecodeError("utf-8", b"\xff", 0, 1, "invalid start byte")
        return original(folder)

    monkeypatch.setattr(exo, "detect", crash)
    summary = convert(raw, tmp_path / "out")
    assert [(r.episode_id, r.status) for r in summary.results] == [
        ("trial_000", "converted"), ("trial_001", "failed"), ("trial_002", "converted")]
    assert summary.failed[0].error.startswith("trial_001: UnicodeDecodeError: ")


@pytest.mark.parametrize("kind", ["fifo", "device"])
def test_only_regular_files_are_read(raw, tmp_path, kind):
    target = raw / "trial_001" / "imu.bin"
    target.unlink(missing_ok=True)
    os.mkfifo(target) if kind == "fifo" else target.symlink_to("/dev/zero")
    summary = convert(raw, tmp_path / "out")  # would hang or run out of memory
    [failed] = summary.failed
    assert failed.episode_id == "trial_001" and failed.error.startswith("trial_001/imu.bin: ")
    assert ("(a FIFO)" if kind == "fifo" else "(a character device)") in failed.error
    assert summary.count("converted") == 2


def test_implausibly_large_inputs_are_refused(raw, tmp_path):
    with (raw / "trial_002" / "displacement.csv").open("r+b") as f:
        f.truncate(3 << 30)  # sparse: costs no disk
    [failed] = convert(raw, tmp_path / "out").failed
    assert failed.error.startswith("trial_002/displacement.csv: 3,221,225,472 bytes, larger than any plausible "
                                   "recording (limit 2,147,483,648)")


def test_hidden_folders_are_reported_and_an_output_inside_the_session_is_passed_over(raw):
    shutil.copytree(raw / "trial_000", raw / ".trial_backup")
    out = raw / "out"
    summary = convert(raw, out)
    assert [r.episode_id for r in summary.results] == ["trial_000", "trial_001", "trial_002"]
    assert any(".trial_backup" in note and "not trials" in note for note in summary.notes)
    again = convert(raw, out)
    assert again.count("skipped") == 3 and not again.failed


def test_episodes_compare_by_content(out):
    a = td.read_episode(out / "episodes" / "trial_000.mcap")
    b = td.read_episode(out / "episodes" / "trial_000.mcap")
    c = td.read_episode(out / "episodes" / "trial_001.mcap")
    assert a == b and a != c and a != "trial_000"


# --- 9: signals --------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def long_session(tmp_path_factory) -> Path:
    raw = tmp_path_factory.mktemp("long")
    synth_exo_session(raw, episodes=6, seed=3, width=320, height=180, duration_s=3.0)
    return raw


def _group_alive(pgid: int) -> list[int]:
    alive = []
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(stat_file.parent.name))
    return alive


def signal_mid_convert(session: Path, out: Path, jobs: str, signum: int, code: int,
                       settle_s: float = 0.0) -> tuple[subprocess.Popen, str]:
    """Starts ``convert`` in its own session, sends ``signum`` once the first episode is in place,
    and checks that it exits with ``code`` within 5 s; returns the process and its stderr."""
    process = subprocess.Popen([*CLI, "convert", str(session), str(out), "--jobs", jobs, "--quiet"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                               env={**os.environ, "PYTHONWARNINGS": "default"})
    deadline = time.monotonic() + 60
    while not list((out / ".tactile-data").glob("*.json")) and time.monotonic() < deadline:
        time.sleep(0.02)
    time.sleep(settle_s)
    sent = time.monotonic()
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == code
    assert time.monotonic() - sent < 5
    return process, stderr


@pytest.mark.realtime
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130), (signal.SIGKILL, -9)])
def test_signals_stop_promptly_and_workers_die_with_their_parent(long_session, tmp_path, signum, code):
    out = tmp_path / "out"
    process, stderr = signal_mid_convert(long_session, out, "2", signum, code)
    time.sleep(0.3)
    assert _group_alive(process.pid) == []  # no worker, no forkserver left writing into OUT
    assert "Traceback" not in stderr
    converted = len(list((out / ".tactile-data").glob("*.json")))
    assert 1 <= converted < 6  # stopped, not run to the end
    if signum != signal.SIGKILL:
        assert "leaked" not in stderr
        expected = "error: terminated" if signum == signal.SIGTERM else "error: interrupted"
        assert stderr.strip().splitlines() == [expected]
        assert not [p for p in out.rglob(".~td.*")]
        assert validate(locate(out)) == []
    else:  # killed: complete files or none, and the next run resumes
        again = convert(long_session, out)
        assert again.count("skipped") == converted and not again.failed
        assert validate(locate(out)) == []


@pytest.fixture(scope="module")
def long_mpeg4_session(tmp_path_factory) -> Path:
    raw = tmp_path_factory.mktemp("long-mp4v")
    synth_exo_session(raw, episodes=6, seed=3, width=320, height=180, duration_s=3.0, codec="mp4v")
    return raw


@pytest.mark.realtime
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signals_stop_a_reencoding_conversion_promptly(long_mpeg4_session, tmp_path, signum, code):
    """In one process, a JPEG encoder thread per video: the signal still ends it at once, cleanly."""
    out = tmp_path / "out"
    _, stderr = signal_mid_convert(long_mpeg4_session, out, "1", signum, code, settle_s=0.05)  # into the next trial
    expected = "error: terminated" if signum == signal.SIGTERM else "error: interrupted"
    assert stderr.strip().splitlines() == [expected]
    assert 1 <= len(list((out / ".tactile-data").glob("*.json"))) < 6
    assert not [p for p in out.rglob(".~td.*")]
    assert validate(locate(out)) == []


def test_the_manifest_lists_every_output_with_its_size(out):
    manifest = json.loads(manifest_path(out, "trial_000").read_text())
    assert set(manifest["outputs"]) == {"episodes/trial_000.mcap", *(f"dataset/{t}/trial_000.parquet"
                                                                     for t in ("displacement", "frames", "imu"))}
    assert all(record["size"] == (out / rel).stat().st_size for rel, record in manifest["outputs"].items())


@pytest.mark.parametrize("damage", ["lock is a folder", "state is a file", "lock is a link"])
def test_an_output_whose_state_is_not_ours_is_one_line_and_exit_2(raw, tmp_path, damage):
    out = tmp_path / "out"
    outside = tmp_path / "outside.txt"
    if damage == "state is a file":
        out.mkdir()
        (out / ".tactile-data").write_text("not ours")
    else:
        (out / ".tactile-data").mkdir(parents=True)
        lock = out / ".tactile-data" / "lock"
        lock.mkdir() if damage == "lock is a folder" else lock.symlink_to(outside)
    result = run_cli("convert", str(raw), str(out), "--quiet")
    assert result.returncode == 2 and not outside.exists()
    [line] = result.stderr.splitlines()
    assert line.startswith(f"error: {out}/.tactile-data/lock: cannot be used as the output's lock (")


def test_older_outputs_inside_the_session_and_control_characters_in_names(raw, tmp_path):
    assert not convert(raw, raw / "old-out").failed
    odd = Path(shutil.copytree(raw / "trial_001", raw / "odd"))
    (odd / "episodes").mkdir(), (odd / "dataset").mkdir()  # looks like a convert output
    (raw / "trial_002").rename(raw / "bad\nname")
    summary = convert(raw, tmp_path / "out")
    assert [r.episode_id for r in summary.results] == ["bad\nname", "trial_000", "trial_001"]
    assert f"{raw.name}: convert outputs are not trials: odd, old-out (not read)" in summary.notes
    [failed] = summary.failed
    assert failed.error == "'bad\\nname': the name holds control characters (a newline?); rename the folder"


def test_a_glitch_of_several_stamps_in_a_row_is_dropped(raw, tmp_path):
    log = raw / "trial_000" / "displacement.csv"
    lines = log.read_text().splitlines()
    for i in (101, 102, 103):
        t, mm = lines[i].split(",")
        lines[i] = f"{int(t) + 10**15},{mm}"
    log.write_text("\n".join(lines) + "\n")
    summary = convert(raw / "trial_000", tmp_path / "out")
    assert not summary.failed
    assert td.open_dataset(tmp_path / "out").episodes["duration_s"].iloc[0] < 10
    report = [str(note) for note in summary.results[0].report]
    assert any("3 " in line and "(repair)" in line for line in report), report


# --- one failure stays one failure; OUT is never an input; settings bounded up front -----------

def _parents() -> dict[int, int]:
    """pid -> parent pid of every live process."""
    parents = {}
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat_file.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents[int(stat_file.parent.name)] = int(fields[1])
    return parents


def _has_open_under(pid: int, folder: Path) -> bool:
    """Whether a process holds a file under ``folder`` open."""
    try:
        fds = list(Path(f"/proc/{pid}/fd").iterdir())
    except OSError:
        return False
    for fd in fds:
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith(f"{folder}/"):
            return True
    return False


def _kill_first_worker(pid: int, folder: Path, killed: list[int], stop: threading.Event) -> None:
    """Kills, once, the first worker of ``pid``'s forkserver (a grandchild) seen converting: holding
    a file under ``folder`` open (the forkserver's probe, a grandchild too, opens none)."""
    folder = folder.resolve()
    while not stop.is_set() and not killed:
        parents = _parents()
        for worker in [p for p, parent in parents.items() if parents.get(parent) == pid]:
            if _has_open_under(worker, folder):
                os.kill(worker, signal.SIGKILL)
                killed.append(worker)
                break
        time.sleep(0.01)


def test_a_worker_killed_fails_its_trial_alone_and_the_others_start_fresh(raw, tmp_path):
    out, killed, stop = tmp_path / "out", [], threading.Event()
    killer = threading.Thread(target=_kill_first_worker, args=(os.getpid(), tmp_path, killed, stop))
    killer.start()
    try:
        summary = convert(raw, out, jobs=2)
    finally:
        stop.set()
        killer.join()
    assert len(killed) == 1
    [failed] = summary.failed
    assert failed.error == f"{failed.episode_id}: its worker process died (killed by SIGKILL); the other trials went on"
    assert summary.count("converted") == 2  # the third trial had not started: it ran in a fresh worker
    assert validate(locate(out)) == []
    assert [r.status for r in convert(raw, out, jobs=2).results].count("converted") == 1


@pytest.mark.realtime
def test_sigterm_while_the_forkserver_warms_up_exits_within_a_second(raw, tmp_path):
    out = tmp_path / "out"
    process = subprocess.Popen([*CLI, "convert", str(raw), str(out), "--jobs", "2", "--quiet"],
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 60
    while not any(parent == process.pid for parent in _parents().values()) and time.monotonic() < deadline:
        time.sleep(0.01)  # the forkserver is started: it warms up for a second or more
    time.sleep(0.2)
    sent = time.monotonic()
    process.send_signal(signal.SIGTERM)
    assert process.stderr is not None and select.select([process.stderr], [], [], 30)[0]
    first = process.stderr.readline()
    said = time.monotonic() - sent
    _, stderr = process.communicate(timeout=30)
    assert [first.strip(), *stderr.strip().splitlines()] == ["error: terminated"]
    assert said < 1.0  # what is prompt: the answer; the interpreter's teardown follows, slower under load
    assert process.returncode == 143 and time.monotonic() - sent < 3.0
    deadline = time.monotonic() + 10  # the forkserver ends with it, once its imports are done
    while _group_alive(process.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _group_alive(process.pid) == []


@pytest.mark.realtime
def test_an_interrupted_main_in_a_process_that_goes_on_gives_sigterm_back(raw, tmp_path):
    """Only the console script, whose process ends next, leaves SIGTERM ignored (and the heap
    frozen) after an interrupted run: main() called in a process that goes on restores its caller's
    handler."""
    out, caught = tmp_path / "out", []
    frozen = gc.get_freeze_count()

    def terminate_once_started() -> None:
        deadline = time.monotonic() + 60
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.005)
        os.kill(os.getpid(), signal.SIGTERM)

    previous = signal.signal(signal.SIGTERM, lambda signum, frame: caught.append(signum))
    try:
        sender = threading.Thread(target=terminate_once_started)
        sender.start()
        assert main(["convert", str(raw), str(out), "--quiet"]) == 143
        sender.join()
        assert caught == []
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)  # the handler runs in this thread, between two bytecodes
        assert caught == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, previous)
    assert gc.get_freeze_count() == frozen


def test_a_convert_output_as_src_is_refused_and_nothing_is_made(out, tmp_path):
    result = run_cli("convert", str(out), str(tmp_path / "out2"), "--quiet")
    assert result.returncode == 2 and not (tmp_path / "out2").exists()
    assert result.stderr.splitlines() == [f"error: {out}: a convert output, not a raw session or trial (convert the "
                                          "raw session it came from)"]
    shutil.rmtree(out / ".tactile-data")  # episodes/ and dataset/ still say what it is
    with pytest.raises(InputError, match="a convert output"):
        convert(out, tmp_path / "out2")


def test_a_session_converted_into_itself_reads_only_its_trials(raw, tmp_path):
    first = convert(raw, raw)
    assert [r.status for r in first.results] == ["converted"] * 3 and first.notes == []
    again = convert(raw, raw)
    assert [r.status for r in again.results] == ["skipped"] * 3 and again.notes == []
    assert validate(locate(raw)) == []
    elsewhere = convert(raw, tmp_path / "out")  # still a session, though it holds an output
    assert [r.episode_id for r in elsewhere.results] == ["trial_000", "trial_001", "trial_002"]


@pytest.mark.parametrize("inside", ["trial", "session"])
def test_an_output_inside_a_trial_is_never_its_input(raw, inside):
    src = raw / "trial_000" if inside == "trial" else raw
    out = raw / "trial_000" / "out"
    assert not convert(src, out).failed
    again = convert(src, out)
    assert again.count("skipped") == len(again.results) and not again.failed


def test_a_frame_size_beyond_the_maximum_is_refused_up_front(raw, tmp_path):
    started = time.monotonic()
    result = run_cli("convert", str(raw), str(tmp_path / "out"), "--size", "20000", "--quiet")
    assert result.returncode == 2 and not (tmp_path / "out").exists() and time.monotonic() - started < 20
    assert result.stderr.splitlines() == ["error: --size 20000: the side of the ML-ready frames is 1 to 1024 pixels"]
    assert "at most 1024" in run_cli("convert", "--help").stdout


def test_clean_up_never_reaches_through_a_linked_folder(raw, tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    theirs = elsewhere / ".~td.123.4.tmp"  # another output's, being written
    theirs.write_text("in flight")
    out = tmp_path / "out"
    (out / "dataset" / "imu").mkdir(parents=True)
    (out / "episodes").symlink_to(elsewhere)
    ours = out / "dataset" / "imu" / ".~td.9.0.tmp"
    ours.write_text("left by a killed run")
    assert not convert(raw / "trial_000", out).failed
    assert theirs.read_text() == "in flight" and not ours.exists()
    assert (elsewhere / "trial_000.mcap").is_file()
