"""Annotations are never lost: annotate puts each episode in place whole, refuses an id held by two
files, and convert re-applies the manual phases it finds (or says why it cannot)."""

from __future__ import annotations

import io
import json
import resource
import shutil
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

import tactile_data as td
from tactile_data.cli import main
from tactile_data.locate import locate
from tactile_data.validate import validate

MS = 1_000_000


pytestmark = pytest.mark.xdist_group("test_annotate_safety")  # one xdist worker: its module fixtures built once


@pytest.fixture
def session(exo_session) -> Path:
    return exo_session


@pytest.fixture
def read_only_out(exo_output) -> Path:
    """A convert output that tests leave as it is."""
    return exo_output


@pytest.fixture
def root(session, tmp_path) -> Path:
    """A raw session and its convert output (converted here: an episode's origin is its trial folder)."""
    shutil.copytree(session, tmp_path / "raw")
    assert main(["convert", str(tmp_path / "raw"), str(tmp_path / "out"), "--quiet"]) == 0
    return tmp_path


def manual_phases(out: Path, episode_id: str, *, start: int | None = None) -> dict[str, list[int]]:
    """Three contiguous manual phases inside the episode's recording (from ``start``, by default
    its first phase's start)."""
    phases = td.open_dataset(out).episode(episode_id).phases
    first = phases["approach"][0] if start is None else start
    return {"approach": [first, first + 300 * MS], "grasp": [first + 300 * MS, first + 900 * MS],
            "lift": [first + 900 * MS, phases["lift"][1]]}


def write_json(path: Path, value: object) -> Path:
    path.write_text(json.dumps(value))
    return path


def files_of(folder: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file() and p.name != "lock"}


def manifest(out: Path, episode_id: str) -> dict:
    return json.loads((out / ".tactile-data" / f"{episode_id}.json").read_text())


def retype(path: Path, **fields: str) -> None:
    """Rewrites an MCAP episode as another tool might, its metadata fields replaced (JSON text)."""
    reader = make_reader(io.BytesIO(path.read_bytes()))
    summary = reader.get_summary()
    assert summary is not None
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="another tool")
        schemas = {i: writer.register_schema(s.name, s.encoding, s.data) for i, s in summary.schemas.items()}
        channels = {i: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id])
                    for i, c in summary.channels.items()}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            writer.add_message(channels[channel.id], message.log_time, message.data, message.publish_time,
                               message.sequence)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, {**record.metadata, **fields})
        writer.finish()


def problems_of(out: Path, episode_id: str) -> list[str]:
    return [p for p in validate(locate(out)) if episode_id in p]


def test_an_unreadable_episode_is_one_line_and_the_others_are_annotated_whole(root, capsys):
    out = root / "out"
    annotations = write_json(root / "phases.json", {i: manual_phases(out, i) for i in ("trial_000", "trial_001")})
    retype(out / "episodes" / "trial_001.mcap", meta="[]")  # a wrong-typed episode
    untouched = {p: b for p, b in files_of(out).items() if "trial_001" in p.name}
    capsys.readouterr()
    assert main(["annotate", str(out), "--from", str(annotations)]) == 1
    captured = capsys.readouterr()
    [line] = captured.err.splitlines()
    assert line.startswith("error: ") and "trial_001.mcap" in line and line.endswith("left as it was")
    assert captured.out.startswith("annotated 1 episode(s)")
    assert {p: b for p, b in files_of(out).items() if "trial_001" in p.name} == untouched
    given = {p: tuple(b) for p, b in manual_phases(out, "trial_000").items()}
    for episode in (td.read_episode(out / "episodes" / "trial_000.mcap"), td.open_dataset(out).episode("trial_000")):
        assert (episode.phases, episode.phases_method) == (given, "manual")
    assert manifest(out, "trial_000")["row"]["annotated_phases"] == manual_phases(out, "trial_000")
    assert problems_of(out, "trial_000") == []  # its MCAP, row and manifest agree


def test_an_episode_id_held_by_two_files_is_refused_naming_both(root, capsys):
    out = root / "out"
    episodes = out / "episodes"
    shutil.copy(episodes / "trial_000.mcap", episodes / "trial_000_backup.mcap")
    annotations = write_json(root / "phases.json", {i: manual_phases(out, i) for i in ("trial_000", "trial_001")})
    before = {p: b for p, b in files_of(out).items() if "trial_000" in p.name}
    capsys.readouterr()
    assert main(["annotate", str(out), "--from", str(annotations)]) == 1
    [line] = capsys.readouterr().err.splitlines()
    assert line == (f"error: episode trial_000 is held by 2 files, {episodes / 'trial_000.mcap'} and "
                    f"{episodes / 'trial_000_backup.mcap'}: annotated none of them (keep one)")
    assert {p: b for p, b in files_of(out).items() if "trial_000" in p.name} == before
    assert td.open_dataset(out).episode("trial_001").phases_method == "manual"
    (episodes / "trial_000.mcap").unlink()  # the copy alone is still not where its episode goes
    mine = write_json(root / "mine.json", {"trial_000": json.loads(annotations.read_text())["trial_000"]})
    assert main(["annotate", str(episodes / "trial_000_backup.mcap"), "--from", str(mine)]) == 1
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: {episodes / 'trial_000_backup.mcap'}: holds episode trial_000, whose file in "
                           "this output is episodes/trial_000.mcap")
    assert manifest(out, "trial_000")["row"]["phases_method"] == "auto"


def test_a_full_disk_leaves_every_episode_as_it_was_with_one_line_each(root, capsys):
    out = root / "out"
    annotations = write_json(root / "phases.json", {i: manual_phases(out, i) for i in ("trial_000", "trial_001")})
    before = files_of(out)
    limit = min(p.stat().st_size for p in (out / "episodes").glob("*.mcap")) // 2  # no MCAP file fits
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))  # Python ignores SIGXFSZ: the writes fail
    try:
        status = main(["annotate", str(out), "--from", str(annotations)])
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert status == 1
    lines = capsys.readouterr().err.splitlines()
    assert lines == [f"error: trial_00{i}.mcap: File too large; left as it was" for i in (0, 1)]
    assert files_of(out) == before
    assert validate(locate(out)) == []


def test_convert_reapplies_the_manual_phases_of_annotate(root, capsys):
    out = root / "out"
    given = manual_phases(out, "trial_000")
    grasp = {"grasp": given["grasp"]}  # partial: approach and lift are filled
    assert main(["annotate", str(out), "--from", str(write_json(root / "grasp.json", {"trial_000": grasp}))]) == 0
    annotated = td.read_episode(out / "episodes" / "trial_000.mcap").phases
    assert main(["convert", str(root / "raw"), str(out), "--overwrite", "--quiet"]) == 0
    for episode in (td.read_episode(out / "episodes" / "trial_000.mcap"), td.open_dataset(out).episode("trial_000")):
        assert (episode.phases, episode.phases_method) == (annotated, "manual")
    assert manifest(out, "trial_000")["row"]["annotated_phases"] == grasp
    assert td.open_dataset(out).episode("trial_001").phases_method == "auto"
    assert validate(locate(out)) == []
    # An output annotated by an earlier version records no annotated phases: its manual row is kept too.
    old = manifest(out, "trial_000")
    del old["row"]["annotated_phases"]
    write_json(out / ".tactile-data" / "trial_000.json", old)
    assert main(["convert", str(root / "raw"), str(out), "--overwrite", "--quiet"]) == 0
    assert td.read_episode(out / "episodes" / "trial_000.mcap").phases == annotated
    assert "annotate" not in capsys.readouterr().err  # re-applied: no warning


@pytest.mark.parametrize("change", ["start_time_ns removed", "phases.json written"])
def test_convert_says_in_one_line_why_it_cannot_reapply_manual_phases(root, capsys, change):
    out, trial = root / "out", root / "raw" / "trial_000"
    meta = json.loads((trial / "trial.json").read_text())
    given = manual_phases(out, "trial_000", start=meta["start_time_ns"])  # the recording starts at start_time_ns
    assert main(["annotate", str(out), "--from", str(write_json(root / "mine.json", {"trial_000": given}))]) == 0
    if change == "start_time_ns removed":  # the recording now starts at its first sample, after the approach
        del meta["start_time_ns"]
        write_json(trial / "trial.json", meta)
        why = "approach ["
    else:  # a newer manual annotation
        write_json(trial / "phases.json", {"grasp": given["grasp"]})
        why = "its phases.json changed since, and its phases are used"
    capsys.readouterr()
    assert main(["convert", str(root / "raw"), str(out), "--quiet"]) == 0
    [line] = [line for line in capsys.readouterr().err.splitlines() if "annotate" in line]
    assert line.startswith(f"warning: trial_000/phases: the manual phases of an earlier annotate, {json.dumps(given)}, "
                           f"not re-applied: {why}")
    episode = td.read_episode(out / "episodes" / "trial_000.mcap")
    assert episode.phases_method == ("auto" if change == "start_time_ns removed" else "manual")
    assert "annotated_phases" not in manifest(out, "trial_000")["row"]


@pytest.mark.parametrize(("text", "message"), [
    ("[" * 50_000 + "]" * 50_000, "JSON nested too deeply"),
    ('{"trial_000": ' + "[" * 50_000 + "]" * 50_000 + "}", "JSON nested too deeply"),
    ('{"trial_000": []}', "trial_000: phases must be an object {phase: [start_ns, end_ns]}"),
    ('{"trial_000": {"grasp": "x"}}', 'trial_000: grasp must be [start_ns, end_ns] in integer ns, not "x"'),
])
def test_a_deep_or_wrong_typed_annotation_file_is_one_line_naming_it(read_only_out, tmp_path, capsys, text,
                                                                       message):
    path = tmp_path / "phases.json"
    path.write_text(text)
    assert main(["annotate", str(read_only_out), "--from", str(path)]) == 2
    assert capsys.readouterr().err == f"error: {path}: {message}\n"


def test_a_deep_phases_json_of_a_trial_is_one_line_naming_it(session, tmp_path, capsys):
    trial = Path(shutil.copytree(session / "trial_000", tmp_path / "trial_000"))
    (trial / "phases.json").write_text("[" * 50_000 + "]" * 50_000)
    assert main(["convert", str(trial), str(tmp_path / "out"), "--quiet"]) == 1
    assert "error: trial_000/phases.json: JSON nested too deeply\n" in capsys.readouterr().err
