"""The command line: exit codes, one-line errors, help, and the commands end to end."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import tactile_data as td
from tactile_data.cli import build_parser, main
from tactile_data.converters.trial import ConvertOptions, SynthSpec, Trial, read_csv, read_times, set_phases
from tactile_data.episode import Episode, Note
from tactile_data.errors import TrialError
from tactile_data.formats.episode_writer import EpisodeWriter
from tactile_data.phases import Signals

pytestmark = pytest.mark.xdist_group("test_cli")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def out(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("cli")
    assert main(["synth", str(root / "raw"), "--episodes", "2", "--width", "160", "--duration", "3", "--quiet"]) == 0
    assert main(["convert", str(root / "raw"), str(root / "out"), "--quiet"]) == 0
    return root


@pytest.mark.parametrize("command", ["synth", "convert", "info", "validate", "annotate", "demo"])
def test_every_command_explains_itself(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([command, "--help"])
    assert exit_info.value.code == 0
    text = capsys.readouterr().out
    assert "--quiet" in text and len(text.splitlines()) > 5


def test_bad_usage_exits_2(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["convert", "only-one-argument"])
    assert exit_info.value.code == 2


def test_unreadable_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["convert", str(tmp_path / "nothing"), str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err == f"error: {tmp_path / 'nothing'}: no such file or folder\n"
    assert main(["info", str(tmp_path)]) == 2
    assert capsys.readouterr().err.startswith(f"error: {tmp_path}: holds no episodes")


def test_a_failed_trial_exits_1_and_names_it(out, tmp_path, capsys):
    raw = Path(shutil.copytree(out / "raw", tmp_path / "raw"))
    (raw / "trial_001" / "tactip_0.avi").write_bytes(b"garbage")
    assert main(["convert", str(raw), str(tmp_path / "out"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "error: trial_001/tactip_0.avi: cannot open the video" in err
    assert "failed trials: trial_001" in err
    assert "Traceback" not in err


def test_label_conflicts_and_stray_label_rows_are_warned_about(out, tmp_path, capsys):
    raw = Path(shutil.copytree(out / "raw", tmp_path / "raw"))
    rows = (raw / "labels.csv").read_text().splitlines()
    trial, obj, label = rows[1].split(",")
    other = "stable" if label == "unstable" else "unstable"
    (raw / "labels.csv").write_text("\n".join([rows[0], f"{trial},{obj},{other}", *rows[2:], "trial_099,cup,stable"]))
    assert main(["convert", str(raw), str(tmp_path / "out"), "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "warning: raw/labels.csv: rows for trials that are not in the session: trial_099 (not read)"
    assert f"warning: {trial}/trial.json label {label!r}, labels.csv row {other!r}: trial.json's kept (warning)" in err


def test_info_lists_streams_labels_and_phases(out, capsys):
    assert main(["info", str(out / "out")]) == 0
    text = capsys.readouterr().out
    truth = json.loads((out / "raw" / "ground_truth.json").read_text())["trials"]
    assert text.startswith("2 episodes")
    for episode_id, gt in truth.items():
        assert f"{episode_id}  source=exo  object={gt['object']}  label={gt['label']}" in text
    assert "tactip_0" in text and "at 30.0 Hz" in text and "phases (auto): approach 0.00-" in text


def test_validate_finds_a_tampered_table(out, tmp_path, capsys):
    copy = Path(shutil.copytree(out / "out", tmp_path / "out"))
    assert main(["validate", str(copy)]) == 0
    imu = copy / "dataset" / "imu" / "trial_000.parquet"
    table = pq.read_table(imu)
    pq.write_table(table.set_column(1, "t_ns", pa.array(table["t_ns"].to_numpy().astype("float64"))), imu)
    assert main(["validate", str(copy)]) == 1
    assert "problem: dataset/imu/trial_000.parquet: column t_ns is double, not int64" in capsys.readouterr().out


def test_validate_finds_a_damaged_mcap(out, tmp_path, capsys):
    path = tmp_path / "trial_000.mcap"
    data = bytearray((out / "out" / "episodes" / "trial_000.mcap").read_bytes())
    path.write_bytes(bytes(data[: len(data) // 2]))
    assert main(["validate", str(path)]) == 1
    assert "problem: trial_000.mcap:" in capsys.readouterr().out


def test_annotate_applies_manual_phases_and_recomputes(out, tmp_path, capsys):
    copy = Path(shutil.copytree(out / "out", tmp_path / "out"))
    auto = td.open_dataset(copy).episode("trial_000").phases
    start, end = auto["approach"][0], auto["lift"][1]
    middle = (start + end) // 2
    manual = {"trial_000": {"approach": [start, middle - 1], "grasp": [middle - 1, middle], "lift": [middle, end]}}
    (tmp_path / "phases.json").write_text(json.dumps(manual))
    assert main(["annotate", str(copy), "--from", str(tmp_path / "phases.json")]) == 0
    for episode in (td.open_dataset(copy).episode("trial_000"), td.read_episode(copy / "episodes" / "trial_000.mcap")):
        assert episode.phases_method == "manual" and episode.phases["lift"] == (middle, end)
    assert main(["validate", str(copy)]) == 0
    capsys.readouterr()
    assert main(["annotate", str(copy)]) == 0  # automatic annotation: manual phases win
    assert "annotated 1 episode(s) with automatic phases; kept the manual phases of 1" in capsys.readouterr().out
    assert td.open_dataset(copy).episode("trial_000").phases["lift"] == (middle, end)
    assert td.open_dataset(copy).episode("trial_001").phases_method == "auto"
    (tmp_path / "other.csv").write_text("episode_id,phase,start_ns,end_ns\nnobody,grasp,1,2\n")
    assert main(["annotate", str(copy), "--from", str(tmp_path / "other.csv")]) == 1
    assert "no episode for nobody" in capsys.readouterr().err


def test_annotating_one_mcap_keeps_its_dataset_in_step(out, tmp_path, capsys):
    copy = Path(shutil.copytree(out / "out", tmp_path / "out"))
    auto = td.open_dataset(copy).episode("trial_001").phases
    start, end = auto["approach"][0], auto["lift"][1]
    manual = {"trial_001": {"approach": [start, start + 1], "grasp": [start + 1, start + 2], "lift": [start + 2, end]}}
    (tmp_path / "phases.json").write_text(json.dumps(manual))
    assert main(["annotate", str(copy / "episodes" / "trial_001.mcap"), "--from", str(tmp_path / "phases.json")]) == 0
    assert td.open_dataset(copy).episode("trial_001").phases_method == "manual"
    manifest = json.loads((copy / ".tactile-data" / "trial_001.json").read_text())
    assert manifest["row"]["lift_start_ns"] == start + 2
    assert main(["validate", str(copy)]) == 0


def test_info_reports_a_corrupt_mcap_and_summarises_the_rest(out, tmp_path, capsys):
    folder = tmp_path / "episodes"
    shutil.copytree(out / "out" / "episodes", folder)
    (folder / "trial_001.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    assert main(["info", str(folder)]) == 1
    captured = capsys.readouterr()
    assert captured.out.startswith("1 episodes") and "trial_000" in captured.out
    assert captured.err.startswith(f"error: {folder / 'trial_001.mcap'}: cannot read as an MCAP episode")
    assert main(["info", str(folder / "trial_001.mcap")]) == 2


def test_info_on_a_truncated_episodes_table_is_exit_2(out, tmp_path, capsys):
    copy = Path(shutil.copytree(out / "out", tmp_path / "out"))
    table = copy / "dataset" / "episodes.parquet"
    table.write_bytes(table.read_bytes()[:-50])
    assert main(["info", str(copy)]) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: {table}: cannot read as a Parquet table (truncated or corrupt")


def test_annotate_with_an_unreadable_mcap_counts_only_what_it_did(out, tmp_path, capsys):
    copy = Path(shutil.copytree(out / "out", tmp_path / "out"))
    (copy / "episodes" / "trial_001.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    assert main(["annotate", str(copy)]) == 1
    captured = capsys.readouterr()
    assert captured.out.startswith("annotated 1 episode(s) with automatic phases; left 1 unchanged (errors below)")
    assert "trial_001.mcap" in captured.err


def test_annotate_fills_partial_manual_phases_and_refuses_overlaps(out, tmp_path, capsys):
    copy = Path(shutil.copytree(out / "out", tmp_path / "out"))
    auto = td.open_dataset(copy).episode("trial_000").phases
    start, end = auto["approach"][0], auto["lift"][1]
    grasp = [start + 500_000_000, start + 1_500_000_000]
    (tmp_path / "partial.json").write_text(json.dumps({"trial_000": {"grasp": grasp}}))
    assert main(["annotate", str(copy), "--from", str(tmp_path / "partial.json")]) == 0
    for episode in (td.open_dataset(copy).episode("trial_000"), td.read_episode(copy / "episodes" / "trial_000.mcap")):
        assert episode.phases == {"approach": (start, grasp[0]), "grasp": tuple(grasp), "lift": (grasp[1], end)}
    before = td.read_episode(copy / "episodes" / "trial_001.mcap").phases
    t0 = before["approach"][0]
    overlapping = {"trial_001": {"approach": [t0, t0 + 10], "grasp": [t0 + 5, t0 + 20]}}
    (tmp_path / "bad.json").write_text(json.dumps(overlapping))
    capsys.readouterr()
    assert main(["annotate", str(copy), "--from", str(tmp_path / "bad.json")]) == 1
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith("error: trial_001.mcap: approach") and "overlap" in line
    assert td.read_episode(copy / "episodes" / "trial_001.mcap").phases == before
    assert main(["validate", str(copy)]) == 0


def test_info_shows_unlabelled_episodes_plainly(tmp_path, capsys):
    raw = tmp_path / "raw"
    assert main(["synth", str(raw), "--episodes", "1", "--width", "160", "--duration", "2", "--quiet"]) == 0
    (raw / "labels.csv").unlink()
    meta_path = raw / "trial_000" / "trial.json"
    meta = json.loads(meta_path.read_text())
    meta.pop("label"), meta.pop("object")
    meta_path.write_text(json.dumps(meta))
    assert main(["convert", str(raw), str(tmp_path / "out"), "--quiet"]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "out")]) == 0
    assert "trial_000  source=exo  object=-  label=-  duration=2.00 s" in capsys.readouterr().out


@pytest.mark.long
@pytest.mark.xdist_group("biotac")  # one worker converts the set for both
def test_the_real_biotac_set_converts_as_the_contract_shows(biotac):
    out, record = biotac
    first, again = record["runs"]
    assert first["code"] == 0
    episodes = td.open_dataset(out).episodes
    assert len(episodes) == 1276 and episodes["object"].nunique() == 41
    assert set(episodes["label"]) == {"stable", "unstable"}
    episode = td.open_dataset(out).episode("biotac-palmdown-grasps-00042")
    assert episode.stream("taxels")["pad"].tolist() == ["ff", "mf", "th"]
    assert again["code"] == 0
    assert "converted 0, skipped 1276" in again["stdout"]


def test_a_table_with_a_missing_column_is_an_input_error(tmp_path, capsys):
    path = tmp_path / "grasps.csv"
    path.write_text("object,ok,ff_1,ff_2\nmug,1,3,4\n")
    assert main(["convert", str(path), str(tmp_path / "out"), "--label-column", "slipped", "--unstable-when", "1",
                 "--pad", "ff=ff_"]) == 2
    assert capsys.readouterr().err == ("error: grasps.csv: no --label-column column 'slipped' "
                                       "(has object, ok, ff_1..2)\n")


def test_hand_inputs_that_are_ambiguous_are_refused_or_reported(tmp_path, capsys):
    raw = tmp_path / "raw"
    assert main(["synth", str(raw), "--source", "barrett", "--episodes", "2", "--duration", "3", "--quiet"]) == 0
    trial = raw / "trial_000"
    shutil.copy(trial / "grasp.bag", trial / "grasp.orig.bag")  # rosbag reindex leaves this: ignored
    shutil.copy(raw / "trial_001" / "grasp.bag", raw / "trial_001" / "other.bag")  # two recordings: refused
    assert main(["convert", str(raw), str(tmp_path / "out"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "error: trial_001: several bags (grasp.bag, other.bag); one recording per trial" in err
    episode = td.open_dataset(tmp_path / "out").episode("trial_000")
    assert episode.stream("taxels")["t_ns"].is_unique is False  # four pads per sample...
    assert episode.stream("taxels").groupby("t_ns").size().eq(4).all()  # ...and each sample once


def test_synth_storage_must_suit_the_source(tmp_path, capsys):
    assert main(["synth", str(tmp_path / "r"), "--source", "robotiq", "--storage", "ros1"]) == 2
    assert capsys.readouterr().err == "error: --storage ros1: --source robotiq writes csv, mcap\n"


def test_tabular_rows_that_leave_the_file_leave_no_episode(tmp_path):
    path = tmp_path / "grasps.csv"
    rows = "".join(f"obj{i % 2},{i % 2},{i},{i + 1}\n" for i in range(5))
    path.write_text("object,slipped,ff_1,ff_2\n" + rows)
    command = ["convert", str(path), str(tmp_path / "out"), "--label-column", "slipped", "--unstable-when", "1",
               "--pad", "ff=ff_", "--quiet"]
    assert main(command) == 0
    path.write_text("object,slipped,ff_1,ff_2\n" + "".join(rows.splitlines(keepends=True)[:2]))
    assert main(command) == 0
    assert td.open_dataset(tmp_path / "out").episodes["episode_id"].tolist() == ["grasps-00000", "grasps-00001"]
    assert main(["validate", str(tmp_path / "out")]) == 0
    assert main(["convert", str(tmp_path), str(tmp_path / "o2"), "--source", "taxel-csv"]) == 2


def test_a_table_row_with_a_bad_cell_fails_alone(tmp_path, capsys):
    path = tmp_path / "grasps.csv"
    path.write_text("object,slipped,ff_1,ff_2\nmug,1,3,4\ncup,0,abc,4\nmug,0,5,6\n")
    assert main(["convert", str(path), str(tmp_path / "out"), "--label-column", "slipped", "--unstable-when", "1",
                 "--pad", "ff=ff_", "--quiet"]) == 1
    assert ("error: grasps.csv: row 1: 1 taxel cells are not numbers (first: column ff_1: 'abc')"
            in capsys.readouterr().err)
    assert td.open_dataset(tmp_path / "out").episodes["episode_id"].tolist() == ["grasps-00000", "grasps-00002"]


def test_annotate_holds_the_lock_of_an_mcap_only_output_and_rewrites_nothing_unchanged(tmp_path, capsys):
    from tactile_data.lock import output_lock

    raw, out = tmp_path / "raw", tmp_path / "out"
    assert main(["synth", str(raw), "--episodes", "1", "--width", "160", "--duration", "2", "--quiet"]) == 0
    assert main(["convert", str(raw), str(out), "--format", "mcap", "--quiet"]) == 0
    with output_lock(out):
        assert main(["annotate", str(out)]) == 2
    assert "is in use by tactile-data pid" in capsys.readouterr().err
    mcap = out / "episodes" / "trial_000.mcap"
    stamp = (mcap.stat().st_ino, mcap.stat().st_mtime_ns)
    assert main(["annotate", str(out)]) == 0
    assert main(["annotate", str(out)]) == 0  # the same phases again: nothing is rewritten
    assert (mcap.stat().st_ino, mcap.stat().st_mtime_ns) == stamp
    assert main(["validate", str(out)]) == 0


@pytest.mark.parametrize(("text", "message"), [
    ("episode_id,phase,start_ns,end_ns\ntrial_000,grasp,5\n",
     "line 2: start_ns and end_ns must be integer ns, not '5', ''"),
    ("episode_id,phase\n", "needs the columns episode_id,phase,start_ns,end_ns (lacks start_ns, end_ns)"),
    (None, "not a regular file (a FIFO)"),
])
def test_annotation_files_that_cannot_be_used_are_one_line_and_exit_2(out, tmp_path, capsys, text, message):
    path = tmp_path / "phases.csv"
    if text is None:
        os.mkfifo(path)  # would block for ever
    else:
        path.write_text(text)
    assert main(["annotate", str(out / "out"), "--from", str(path)]) == 2
    [line] = capsys.readouterr().err.splitlines()
    assert line.startswith(f"error: {path}: ") and message in line


# --- a new source, written as the README's "Adding a sensor" says ---------------------------------

class Gauge:
    """A one-cell force gauge: a trial is ``gauge.csv`` (``t_ns,force``, N), stored as a 1x1 taxel
    pad; phases from the force alone (contact onset, then closing stopped + the settle time)."""

    SOURCE = "gauge"
    EXPECTS = "gauge.csv"
    SYNTH = SynthSpec(unit="sample", total=lambda episodes, options: episodes * GAUGE_SAMPLES)

    def detect(self, trial_dir: Path) -> float:
        return (trial_dir / "gauge.csv").is_file()

    def convert_trial(self, trial: Trial, writer: EpisodeWriter, *, size: int = 256,
                      options: ConvertOptions | None = None) -> Episode:
        rel = trial.rel("gauge.csv")
        table = read_csv(trial.path / "gauge.csv", rel)
        if table is None or "force" not in table:
            raise TrialError(f"{rel}: needs a force column")
        t_ns, force = read_times(table, rel), table["force"].to_numpy(float)
        cells = list(force[:, None].astype(np.float32))  # one 1x1 pad per sample
        writer.add_stream("taxels", pd.DataFrame({"t_ns": t_ns, "pad": "gauge", "rows": np.int16(1),
                                                  "cols": np.int16(1), "values": cells}))
        episode = Episode(episode_id=trial.episode_id, source=self.SOURCE, object=trial.object, label=trial.label,
                          meta=dict(trial.meta), report=[Note(f"gauge.csv: {len(t_ns)} samples")])
        set_phases(episode, trial, Signals(int(t_ns[0]), int(t_ns[-1]), contact=(t_ns, force)))
        return episode

    def phase_signals(self, episode: Episode) -> Signals:
        taxels = episode.stream("taxels")
        t_ns = taxels["t_ns"].to_numpy(np.int64)
        force = np.array([values[0] for values in taxels["values"]], float)
        return Signals(int(t_ns[0]), int(t_ns[-1]), contact=(t_ns, force))


GAUGE_SAMPLES = 300  # 3 s at 100 Hz


def synth_gauge_session(out: Path, *, episodes: int = 2, seed: int = 0, progress=None, duration_s: float = 3.0) -> dict:
    """The gauge's synthesiser: the force rises from 1 s to 1.5 s, to 5 N (held) or 1 N (slipped)."""
    rng = np.random.default_rng(seed)
    trials = {}
    for k in range(episodes):
        trial = out / f"trial_{k:03d}"
        trial.mkdir(parents=True)
        s = np.arange(GAUGE_SAMPLES) / 100
        label = "stable" if k % 2 == 0 else "unstable"
        force = np.clip((s - 1.0) / 0.5, 0, 1) * (5.0 if label == "stable" else 1.0) + rng.normal(0, 0.01, s.size)
        t_ns = 1_700_000_000_000_000_000 + k * 10**11 + (s * 1e9).astype(np.int64)
        pd.DataFrame({"t_ns": t_ns, "force": force}).to_csv(trial / "gauge.csv", index=False)
        (trial / "trial.json").write_text(json.dumps({"label": label, "object": f"box{k % 2}"}))
        trials[trial.name] = {"label": label, "grasp_start_ns": int(t_ns[100])}
        if progress is not None:
            progress(GAUGE_SAMPLES)
    truth = {"source": "gauge", "trials": trials}
    (out / "ground_truth.json").write_text(json.dumps(truth))
    return truth


def test_a_new_source_works_in_synth_convert_annotate_and_info(tmp_path, monkeypatch, capsys):
    from tactile_data.converters import SOURCES, TrialSource
    from tactile_data.synth import SYNTHESISERS

    gauge = Gauge()
    assert isinstance(gauge, TrialSource)
    monkeypatch.setitem(SOURCES, "gauge", gauge)
    monkeypatch.setitem(SYNTHESISERS, "gauge", synth_gauge_session)
    raw, out = tmp_path / "raw", tmp_path / "out"
    assert main(["synth", str(raw), "--source", "gauge", "--episodes", "3", "--quiet"]) == 0
    assert "wrote 3 gauge trials" in capsys.readouterr().out
    assert main(["convert", str(raw), str(out), "--source", "gauge", "--quiet"]) == 0
    assert main(["convert", str(raw), str(tmp_path / "auto"), "--quiet"]) == 0  # detected among all sources
    truth = json.loads((raw / "ground_truth.json").read_text())["trials"]
    dataset = td.open_dataset(out / "dataset")
    for trial, expected in truth.items():
        episode = dataset.episode(trial)
        assert (episode.source, episode.label, episode.phases_method) == ("gauge", expected["label"], "auto")
        assert abs(episode.phases["grasp"][0] - expected["grasp_start_ns"]) < 50_000_000  # the contact onset
    converted = {trial: dataset.episode(trial).phases for trial in truth}
    capsys.readouterr()
    assert main(["annotate", str(out), "--quiet"]) == 0
    assert capsys.readouterr().out == "annotated 3 episode(s) with automatic phases\n"
    assert {trial: td.read_episode(out / "episodes" / f"{trial}.mcap").phases for trial in truth} == converted
    assert main(["info", str(out), "--quiet"]) == 0
    info = capsys.readouterr().out
    assert "trial_000  source=gauge  object=box0  label=stable" in info and "phases (auto)" in info
    assert main(["validate", str(out), "--quiet"]) == 0
    capsys.readouterr()
    (raw / "trial_001" / "gauge.csv").unlink()
    assert main(["convert", str(raw), str(tmp_path / "again"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "trial_001: not a trial of any known source (exo needs tactip_0" in err and "; gauge gauge.csv)" in err


def test_synth_choices_storages_and_progress_come_from_the_sources(tmp_path, capsys):
    from tactile_data.converters import FILE_SOURCES, SOURCES, TableSource, TrialSource, synth_sources

    assert all(isinstance(source, TrialSource) for source in SOURCES.values())
    assert all(isinstance(source, TableSource) for source in FILE_SOURCES.values())
    with pytest.raises(SystemExit):
        build_parser().parse_args(["synth", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--source {exo,barrett,robotiq}" in text and "--storage {ros1,ros2,mcap,csv}" in text
    assert "barrett: ros1, ros2, mcap, csv (default ros1); robotiq: csv, mcap (default csv)" in text
    assert synth_sources()["barrett"].storages == ("ros1", "ros2", "mcap", "csv")
    assert synth_sources()["exo"].progress_total(2, {"duration_s": 3.0}) == 2 * 2 * 90  # two cameras at 30 fps
    assert synth_sources()["robotiq"].progress_total(2, {}) is None
    assert main(["synth", str(tmp_path / "r"), "--source", "barrett", "--width", "160"]) == 2
    assert capsys.readouterr().err == ("error: --width and --height set the tactile video size: only for "
                                       "--source exo\n")
