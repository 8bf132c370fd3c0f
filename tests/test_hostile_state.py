"""Our own state and outputs, replaced by someone: a FIFO never hangs a tool (real processes, with a
timeout), and JSON nested 100,000 deep is one line naming its file, never a RecursionError."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from faulttools import deadline

from tactile_data.cli import main
from tactile_data.errors import FileError
from tactile_data.manifest import manifest_path, read_manifest
from tactile_data.torch import TripletDataset
from tactile_data.torch.splits import load_split

CLI = [sys.executable, "-m", "tactile_data.cli"]
DEEP = "[" * 100_000 + "]" * 100_000


pytestmark = pytest.mark.xdist_group("test_hostile_state")  # one xdist worker: its module fixtures built once


@pytest.fixture
def session(exo_session) -> Path:
    return exo_session


@pytest.fixture
def out(exo_output, tmp_path) -> Path:
    return Path(shutil.copytree(exo_output, tmp_path / "out"))


def fifo(path: Path) -> Path:
    path.unlink()
    os.mkfifo(path)
    return path


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    """Runs the CLI in its own process; a FIFO that it waits on makes this time out."""
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=60)


def test_a_fifo_manifest_neither_hangs_validate_nor_convert_which_converts_it_again(session, out):
    manifest = fifo(manifest_path(out, "trial_000"))
    checked = run_cli("validate", str(out))
    assert checked.returncode == 1
    assert ".tactile-data/trial_000.json: unreadable or malformed manifest (run convert again)" in checked.stdout
    converted = run_cli("convert", str(session), str(out), "--quiet")
    assert converted.returncode == 0, converted.stderr
    assert manifest.is_file() and read_manifest(out, "trial_000") is not None


def test_a_fifo_dataset_card_neither_hangs_validate_nor_convert_overwrite(session, out, capsys):
    card = fifo(out / "dataset" / "README.md")
    checked = run_cli("validate", str(out))
    assert checked.returncode == 1
    assert ("dataset/README.md: cannot be read (not a regular file (a FIFO); only regular files are read)"
            in checked.stdout)
    converted = run_cli("convert", str(session), str(out), "--quiet", "--overwrite")
    assert converted.returncode == 0, converted.stderr
    assert card.is_file() and main(["validate", str(out)]) == 0


def test_a_deep_manifest_is_converted_again_with_one_line_at_most(session, out, capsys):
    manifest_path(out, "trial_001").write_text(DEEP)
    assert main(["validate", str(out)]) == 1
    assert main(["info", str(out)]) == 0
    assert main(["convert", str(session), str(out)]) == 0
    captured = capsys.readouterr()
    assert "RecursionError" not in captured.out + captured.err
    assert "converted 1, skipped 1" in captured.out
    assert len([line for line in captured.err.splitlines() if "trial_001.json" in line]) <= 1
    assert read_manifest(out, "trial_001") is not None


@pytest.mark.parametrize("damage", ["deep", "fifo"])
def test_a_deep_or_fifo_model_json_or_split_json_is_one_line_naming_it(out, tmp_path, capsys, damage):
    model, split = tmp_path / "model" / "model.json", tmp_path / "model" / "split.json"
    model.parent.mkdir()
    for path in (model, split):
        path.write_text(DEEP)
        if damage == "fifo":
            fifo(path)
    with deadline():
        assert main(["eval", "ndconv", str(out / "dataset"), "--model", str(model.parent),
                     "--out", str(tmp_path / "report")]) == 2
        with pytest.raises(FileError, match=rf"^{split}: (JSON nested too deeply|not a regular file \(a FIFO\))"):
            load_split(split)
    [line] = capsys.readouterr().err.splitlines()
    expected = "JSON nested too deeply" if damage == "deep" else "not a regular file (a FIFO)"
    assert line.startswith(f"error: {model}: {expected}")


def test_a_fifo_cache_record_is_a_damaged_entry_built_again(out, tmp_path):
    TripletDataset(out / "dataset", dtype="uint8", size=16, progress=False)[0]
    record = sorted((tmp_path / "cache").glob("*.json"))[0]
    fifo(record)
    with deadline(), pytest.warns(UserWarning, match=rf"^{record}: unreadable record \(not a regular file \(a FIFO\)"):
        TripletDataset(out / "dataset", dtype="uint8", size=16, progress=False)[0]
    assert record.is_file()
