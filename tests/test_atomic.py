"""Staged atomic writes: all files of a unit in place together, or none; signals held back while they move."""

from __future__ import annotations

import errno
import os
import signal

import pytest

from tactile_data.atomic import TEMPORARY, DiskFull, Stage, atomic_path, remove_stale_temporaries, signals_deferred


def test_a_stage_moves_every_file_at_commit_and_none_before(tmp_path):
    old = {tmp_path / "a" / "x.mcap": b"old x", tmp_path / "b" / "y.json": b"old y"}
    for path, data in old.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    stale = tmp_path / "a" / "stale.parquet"
    stale.write_bytes(b"stale")
    stage = Stage()
    for path in old:
        stage.write_bytes(path, b"new " + path.name.encode())
    stage.remove([stale])
    assert {p: p.read_bytes() for p in old} == old and stale.exists()  # nothing moved yet
    assert all(TEMPORARY.fullmatch(tmp.name) for tmp in stage.files.values())
    stage.commit()
    assert {p.name: p.read_bytes() for p in old} == {"x.mcap": b"new x.mcap", "y.json": b"new y.json"}
    assert not stale.exists() and sorted(p.name for p in tmp_path.rglob("*") if p.is_file()) == ["x.mcap", "y.json"]


def test_a_full_disk_at_commit_moves_nothing(tmp_path, monkeypatch):
    target = tmp_path / "x.mcap"
    target.write_bytes(b"old")
    stage = Stage()
    stage.write_bytes(target, b"new")
    stage.write_bytes(tmp_path / "x.json", b"manifest")

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(DiskFull, match=rf"^out of disk space writing {target} \(0\.0 MB written of it, "):
        stage.commit()
    monkeypatch.undo()
    stage.discard()
    assert target.read_bytes() == b"old" and [p.name for p in tmp_path.iterdir()] == ["x.mcap"]


def test_atomic_path_keeps_the_old_file_on_an_exception(tmp_path):
    target = tmp_path / "t.parquet"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError
    assert target.read_bytes() == b"old" and list(tmp_path.iterdir()) == [target]


def test_signals_wait_for_the_block_and_then_act(tmp_path):
    done = []
    with pytest.raises(KeyboardInterrupt):
        with signals_deferred():
            os.kill(os.getpid(), signal.SIGINT)
            done.append("the renames finished")
    assert done == ["the renames finished"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler


def test_clean_up_takes_only_exact_temporary_names(tmp_path):
    ours = tmp_path / ".~td.12.3.tmp"
    theirs = [tmp_path / ".~td.12.3.tmp.bak", tmp_path / ".x.tmp-3", tmp_path / "~td.1.2.tmp"]
    for path in [ours, *theirs]:
        path.write_text("x")
    (tmp_path / "sub").mkdir()
    deeper = tmp_path / "sub" / ".~td.1.1.tmp"
    deeper.write_text("x")
    assert remove_stale_temporaries([tmp_path, tmp_path / "missing"]) == 1
    assert not ours.exists() and all(p.exists() for p in [*theirs, deeper])


def test_the_deferred_handler_is_restored_when_the_block_raises():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(ValueError), signals_deferred():
        raise ValueError
    assert signal.getsignal(signal.SIGTERM) == before


def test_a_stage_without_commit_leaves_nothing(tmp_path):
    stage = Stage()
    stage.write_bytes(tmp_path / "x", b"data")
    stage.discard()
    assert list(tmp_path.iterdir()) == []
