"""An episode is its id and its origin: convert never replaces one that came from elsewhere."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tactile_data.convert import InputError, convert
from tactile_data.converters.trial import ConvertOptions
from tactile_data.locate import locate
from tactile_data.manifest import STATE_DIR, manifest_path, read_manifest
from tactile_data.synth.exo import synth_exo_session
from tactile_data.validate import validate

TINY = {"width": 64, "height": 36, "duration_s": 1.2}
TABLE = ConvertOptions(label_column="slipped", unstable_when="1", pads={"a": "a_"})


pytestmark = pytest.mark.xdist_group("test_provenance")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def sessions(tmp_path_factory) -> tuple[Path, Path]:
    """Two sessions whose trials share names: ``a`` with trial_000..001, ``b`` with trial_000..002."""
    root = tmp_path_factory.mktemp("sessions")
    synth_exo_session(root / "a", episodes=2, seed=1, **TINY)
    synth_exo_session(root / "b", episodes=3, seed=2, **TINY)
    return root / "a", root / "b"


def episode_bytes(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / "episodes").glob("*.mcap"))}


def write_table(path: Path, rows: int) -> Path:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["slipped", "a_1", "a_2"])
        writer.writerows([[i % 2, i, i + 1] for i in range(rows)])
    return path


def strip_origins(out: Path) -> None:
    """Makes OUT's manifests as an earlier version wrote them: without an origin."""
    for path in (out / STATE_DIR).glob("*.json"):
        manifest = json.loads(path.read_text())
        del manifest["origin"]
        path.write_text(json.dumps(manifest))


def test_a_second_session_never_replaces_the_first_ones_episodes(sessions, tmp_path):
    a, b = sessions
    out = tmp_path / "out"
    assert not convert(a, out).failed
    before = episode_bytes(out)
    summary = convert(b, out)
    assert {r.episode_id: r.status for r in summary.results} == {
        "trial_000": "failed", "trial_001": "failed", "trial_002": "converted"}
    error = summary.failed[0].error
    assert error == (f"trial_000: OUT holds the episode of this id converted from {(a / 'trial_000').resolve()} "
                     f"(exo), kept; {(b / 'trial_000').resolve()} (exo) would replace it (convert with --prefix "
                     "NAME to keep both, or --overwrite to replace it)")
    assert {k: v for k, v in episode_bytes(out).items() if k in before} == before
    assert read_manifest(out, "trial_000")["origin"] == {"source": "exo", "path": str((a / "trial_000").resolve()),
                                                         "prefix": ""}
    assert validate(locate(out)) == []

    merged = convert(b, out, prefix="b-")
    assert [r.status for r in merged.results] == ["converted"] * 3
    assert sorted(p.stem for p in (out / "episodes").glob("*.mcap")) == [
        "b-trial_000", "b-trial_001", "b-trial_002", "trial_000", "trial_001", "trial_002"]
    assert validate(locate(out)) == []

    replaced = convert(b, out, overwrite=True)
    assert not replaced.failed
    assert read_manifest(out, "trial_000")["origin"]["path"] == str((b / "trial_000").resolve())


def test_the_cli_fails_only_the_reused_ids_and_refuses_a_prefix_that_is_no_name(sessions, tmp_path):
    a, b = sessions
    out = tmp_path / "out"
    convert(a, out)
    result = subprocess.run([sys.executable, "-m", "tactile_data.cli", "convert", str(b), str(out), "--quiet"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 1
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert [e.split(":")[1].strip() for e in errors] == ["trial_000", "trial_001"]
    assert "converted 1, skipped 0 (unchanged), failed 2 of 3 trials" in result.stdout
    for prefix in ("../b-", ".b-", "b\n"):
        with pytest.raises(InputError, match="--prefix"):
            convert(b, tmp_path / "new", prefix=prefix)
    assert not (tmp_path / "new").exists()


def test_a_moved_session_resumes_and_old_manifests_gain_an_origin(sessions, tmp_path):
    a, _ = sessions
    out = tmp_path / "out"
    convert(a, out)
    strip_origins(out)
    moved = Path(shutil.copytree(a, tmp_path / "moved"))
    assert convert(moved, out).count("skipped") == 2  # the same inputs make the same episodes
    assert read_manifest(out, "trial_000")["origin"]["path"] == str((moved / "trial_000").resolve())


def test_rows_are_removed_only_when_they_came_from_the_same_file(sessions, tmp_path):
    a, _ = sessions
    out = tmp_path / "out"
    trial = Path(shutil.copytree(a / "trial_000", tmp_path / "raw" / "grasps-00004"))
    assert not convert(trial, out).failed  # a trial folder whose name looks like a row's id
    table = write_table(tmp_path / "grasps.csv", 3)
    (tmp_path / "other").mkdir()
    other = write_table(tmp_path / "other" / "grasps.csv", 2)  # another file of the same name
    assert not convert(table, out, source="taxel-csv", options=TABLE).failed
    assert not convert(other, out, source="taxel-csv", options=TABLE, prefix="o-").failed
    write_table(table, 2)  # grasps-00002 leaves the file
    convert(table, out, source="taxel-csv", options=TABLE)
    ids = sorted(p.stem for p in (out / STATE_DIR).glob("*.json"))
    assert ids == ["grasps-00000", "grasps-00001", "grasps-00004", "o-grasps-00000", "o-grasps-00001"]

    strip_origins(out)  # as an earlier version left them: judged by the id and the source
    write_table(table, 1)
    convert(table, out, source="taxel-csv", options=TABLE)
    ids = sorted(p.stem for p in (out / STATE_DIR).glob("*.json"))
    assert ids == ["grasps-00000", "grasps-00004", "o-grasps-00000", "o-grasps-00001"]
    assert not manifest_path(out, "grasps-00001").exists() and (out / "episodes" / "grasps-00004.mcap").exists()
    assert validate(locate(out)) == []


def test_rows_converted_with_another_prefix_are_never_removed(tmp_path):
    """The prefix is part of a row's origin: the same file converted again with another prefix,
    or none, adds episodes beside the earlier ones; only its own prefix's rows that left go."""
    table, out = write_table(tmp_path / "grasps.csv", 3), tmp_path / "out"
    assert not convert(table, out, source="taxel-csv", options=TABLE, prefix="p-").failed
    assert not convert(table, out, source="taxel-csv", options=TABLE).failed
    assert not convert(table, out, source="taxel-csv", options=TABLE, prefix="q-").failed
    assert read_manifest(out, "q-grasps-00000")["origin"]["prefix"] == "q-"
    write_table(table, 2)  # grasps-00002 leaves the file: of the prefix converted now only
    assert not convert(table, out, source="taxel-csv", options=TABLE, prefix="p-").failed
    ids = sorted(p.stem for p in (out / STATE_DIR).glob("*.json"))
    assert ids == ["grasps-00000", "grasps-00001", "grasps-00002", "p-grasps-00000", "p-grasps-00001",
                   "q-grasps-00000", "q-grasps-00001", "q-grasps-00002"]
    assert validate(locate(out)) == []
