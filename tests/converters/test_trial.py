"""What every source shares: trial.json field types, labels.csv, inputs of the wrong kind."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import lines
from tactile_data.converters.trial import (
    MAX_META_BYTES,
    Trial,
    Unclaimed,
    apply_phases,
    read_csv,
    read_labels_csv,
    read_manual_phases,
    read_times,
    set_phases,
    time_outliers,
)
from tactile_data.episode import Episode, Note
from tactile_data.errors import TrialError
from tactile_data.phases import Signals


def open_trial(folder: Path, meta: object) -> Trial:
    folder.mkdir(exist_ok=True)
    (folder / "trial.json").write_text(json.dumps(meta))
    return Trial.open(folder)


@pytest.mark.parametrize("field, value, message", [
    ("interrupted", "no", '"interrupted" must be true or false, not "no"'),
    ("interrupted", 0, '"interrupted" must be true or false, not 0'),
    ("prototype", "two", '"prototype" must be an integer from 0 to 2147483647, not "two"'),
    ("prototype", True, '"prototype" must be an integer from 0 to 2147483647, not true'),
    ("prototype", 2.0, '"prototype" must be an integer from 0 to 2147483647, not 2.0'),
    ("object", 42, '"object" must be a string, not 42'),
    ("operator", ["ana"], '"operator" must be a string, not ["ana"]'),
    ("notes", {"a": 1}, '"notes" must be a string, not {"a": 1}'),
    ("label", "good", '"label" must be "stable" or "unstable", not "good"'),
    ("start_time_ns", -5, '"start_time_ns" must be an integer of ns from 0 to 2**63 - 1, not -5'),
    ("start_time_ns", 2**70, f'"start_time_ns" must be an integer of ns from 0 to 2**63 - 1, not {2**70}'),
    ("start_time_ns", 1.7e18, '"start_time_ns" must be an integer of ns from 0 to 2**63 - 1, not 1.7e+18'),
    ("start_time_ns", False, '"start_time_ns" must be an integer of ns from 0 to 2**63 - 1, not false'),
    ("imu_rate_hz", "fast", '"imu_rate_hz" must be a positive number of Hz, not "fast"'),
    ("imu_rate_hz", 0, '"imu_rate_hz" must be a positive number of Hz, not 0'),
    ("imu_rate_hz", -100.0, '"imu_rate_hz" must be a positive number of Hz, not -100.0'),
    ("imu_rate_hz", float("inf"), '"imu_rate_hz" must be a positive number of Hz, not Infinity'),
    ("imu_rate_hz", float("nan"), '"imu_rate_hz" must be a positive number of Hz, not NaN'),
    ("grasp", 3, '"grasp" must be an object {"x": px, "y": px, "angle_deg": degrees}, not 3'),
    ("grasp", {"x": 1, "y": "2"}, '"grasp.y" must be a number, not "2"'),
    ("grasp", {"angle_deg": "x" * 100}, f'"grasp.angle_deg" must be a number, not "{"x" * 36}...'),
])
def test_a_field_of_the_wrong_type_is_a_one_line_error_naming_it(tmp_path, field, value, message):
    with pytest.raises(TrialError) as error:
        open_trial(tmp_path / "trial_003", {"object": "mug", field: value})
    assert str(error.value) == f"trial_003/trial.json: {message}"


def test_typed_fields_come_back_typed_and_others_as_given(tmp_path):
    meta = {"object": "mug", "label": "stable", "operator": "ana", "prototype": 2,
            "grasp": {"x": 10, "y": 12.5, "angle_deg": 30, "score": "high"}, "notes": "", "start_time_ns": 2**63 - 1,
            "imu_rate_hz": 100, "interrupted": False, "rig": {"id": 7}}
    trial = open_trial(tmp_path / "t", meta)
    assert trial.meta == meta
    assert (trial.start_time_ns, trial.imu_rate_hz, trial.interrupted) == (2**63 - 1, 100.0, False)
    assert isinstance(trial.imu_rate_hz, float)
    assert (trial.object, trial.label) == ("mug", "stable")
    assert open_trial(tmp_path / "u", {"interrupted": True}).interrupted
    none = open_trial(tmp_path / "v", {k: None for k in meta})  # null: not given
    assert (none.start_time_ns, none.imu_rate_hz, none.interrupted, none.object, none.label) == (
        None, None, False, None, None)


def test_trial_json_of_the_wrong_kind(tmp_path):
    (tmp_path / "t").mkdir()
    (tmp_path / "t" / "trial.json").mkdir()
    with pytest.raises(TrialError, match=r"^t/trial.json: is a folder, a file was expected$"):
        Trial.open(tmp_path / "t")
    with pytest.raises(TrialError, match=r"^u/trial.json: must hold a JSON object$"):
        open_trial(tmp_path / "u", [1])
    (tmp_path / "u" / "trial.json").write_bytes(b" " * (MAX_META_BYTES + 1))
    with pytest.raises(TrialError, match=r"^u/trial.json: 16,777,217 bytes, larger than any plausible recording"):
        Trial.open(tmp_path / "u")


def test_inputs_that_are_no_regular_file_are_refused_without_opening_them(tmp_path):
    trial = Trial(tmp_path / "trial_001")
    trial.path.mkdir()
    os.mkfifo(trial.path / "imu.bin")  # opening it would wait for a writer for ever
    (trial.path / "zero.csv").symlink_to("/dev/zero")  # reading it would never end
    (trial.path / "gone.csv").symlink_to(trial.path / "absent")
    with pytest.raises(TrialError) as error:
        trial.find("imu.bin")
    assert str(error.value) == "trial_001/imu.bin: not a regular file (a FIFO); only regular files are read"
    with pytest.raises(TrialError) as error:
        read_csv(trial.path / "zero.csv", trial.rel("zero.csv"))
    assert str(error.value) == ("trial_001/zero.csv: not a regular file (a character device); "
                                "only regular files are read")
    with pytest.raises(TrialError) as error:
        trial.find("gone.csv")
    assert str(error.value) == "trial_001/gone.csv: cannot be read (No such file or directory)"
    assert trial.find("absent.csv") is None
    (trial.path / "big.csv").write_bytes(b"t_ns\n" + b"1\n" * 100)
    with pytest.raises(TrialError, match=r"^trial_001/big.csv: 205 bytes, larger than any plausible recording"):
        trial.find("big.csv", max_bytes=200)


def test_one_file_per_role(tmp_path):
    trial = Trial(tmp_path / "trial_001")
    trial.path.mkdir()
    (trial.path / "imu.csv").write_text("x")
    assert trial.find_one(("imu.txt", "imu.csv"), "the IMU text export") == trial.path / "imu.csv"
    (trial.path / "imu.txt").write_text("x")
    with pytest.raises(TrialError) as error:
        trial.find_one(("imu.txt", "imu.csv"), "the IMU text export")
    assert str(error.value) == "trial_001/imu.txt and trial_001/imu.csv: two files for the IMU text export (keep one)"


def write_labels(session: Path, text: str | bytes) -> None:
    session.mkdir(exist_ok=True)
    path = session / "labels.csv"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())


def test_labels_csv_in_utf8_with_or_without_bom(tmp_path):
    text = "trial,object,label\ntrial_000,tasse à café,stable\ntrial_001, mug ,unstable\n"
    write_labels(tmp_path / "a", text)
    write_labels(tmp_path / "b", b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    expected = {"trial_000": {"object": "tasse à café", "label": "stable"},
                "trial_001": {"object": "mug", "label": "unstable"}}
    assert read_labels_csv(tmp_path / "a") == read_labels_csv(tmp_path / "b") == expected
    assert read_labels_csv(tmp_path / "none") == {}


def test_labels_csv_in_another_encoding_names_the_file(tmp_path):
    write_labels(tmp_path, "trial,object,label\ntrial_000,tasse à café,stable\n".encode("latin-1"))
    with pytest.raises(TrialError) as error:
        read_labels_csv(tmp_path)
    assert str(error.value) == f"{tmp_path}/labels.csv: not UTF-8 (byte 0xe0 at offset 35); save it as UTF-8"


def test_labels_csv_rows_that_disagree_name_the_trial(tmp_path):
    write_labels(tmp_path, "trial,object,label\ntrial_000,mug,stable\ntrial_001,cup,stable\n"
                           "trial_000,mug,stable\ntrial_000,mug,unstable\n")
    with pytest.raises(TrialError) as error:
        read_labels_csv(tmp_path)
    assert str(error.value) == (f"{tmp_path}/labels.csv: rows for trial_000 disagree "
                                "(line 2: label 'stable'; line 5: label 'unstable')")
    write_labels(tmp_path, "trial,object,label\ntrial_000,mug,stable\ntrial_000,cup,\n")
    with pytest.raises(TrialError, match="line 2: label 'stable', object 'mug'; line 3: label '', object 'cup'"):
        read_labels_csv(tmp_path)


def test_labels_csv_exact_repeats_are_one_row(tmp_path):
    write_labels(tmp_path, "trial,object,label\ntrial_000,mug,stable\ntrial_000,mug ,stable\n")
    assert read_labels_csv(tmp_path) == {"trial_000": {"object": "mug", "label": "stable"}}


def test_labels_csv_that_is_no_csv_table(tmp_path):
    write_labels(tmp_path, "trial,object\ntrial_000," + "x" * 200_000 + "\n")  # beyond csv's field limit
    with pytest.raises(TrialError, match=r"labels.csv: not a readable CSV table \("):
        read_labels_csv(tmp_path)
    write_labels(tmp_path, "name,label\nx,stable\n")
    with pytest.raises(TrialError, match=r"labels.csv: needs a 'trial' column"):
        read_labels_csv(tmp_path)


def test_a_bad_label_in_labels_csv_fails_its_trial(tmp_path):
    with pytest.raises(TrialError, match=r"^labels.csv \(row t\): label must be stable or unstable, not 'ok'$"):
        Trial(tmp_path / "t", session_entry={"label": "ok"})
    assert Trial(tmp_path / "t", {"label": ""}, {"label": "stable"}).label == "stable"


def test_manual_phases_of_the_wrong_kind(tmp_path):
    trial = Trial(tmp_path / "trial_002")
    (trial.path / "phases.json").mkdir(parents=True)
    with pytest.raises(TrialError, match=r"^trial_002/phases.json: is a folder, a file was expected$"):
        read_manual_phases(trial)


@pytest.mark.parametrize("column, value", [("t_s", "inf"), ("t_s", "1e300"), ("t_ns", "99999999999999999999")])
def test_times_beyond_int64_ns_are_an_error(column, value):
    df = pd.DataFrame({column: ["1", value, "3"]}).astype({column: float})
    with pytest.raises(TrialError, match=r"^x.csv: 1 of 3 time stamps are not finite int64 ns$"):
        read_times(df, "x.csv")


def test_time_outliers_are_reported_by_line():
    t = np.array([0, 10, 20, 10**15, 40, 50]) * 1_000_000
    outliers, notes = time_outliers(t, "displacement.csv")
    assert outliers.tolist() == [False, False, False, True, False, False]
    assert notes == [Note("displacement.csv: 1 time stamps more than 60 s from both neighbours (the first on line "
                          "5); dropped", "repair")]
    assert time_outliers(t[:3], "x.csv")[1] == []


S = 1_000_000_000


def test_manual_phases_win_and_segmentation_fills_the_rest_in_one_place(tmp_path):
    """apply_phases is what both convert (set_phases) and annotate call."""
    t = np.arange(0, 10 * S, S // 100)
    contact = (t, np.clip((t / S - 4.0) / 0.5, 0, 1))  # contact from 4 s
    episode = Episode(episode_id="trial_000", source="x", report=[Note("x.csv: 10 samples"), Note("phases: old note")])
    apply_phases(episode, {"approach": (0, 2 * S)}, Signals(0, int(t[-1]), contact=contact), None)
    assert episode.phases_method == "manual" and episode.phases["approach"] == (0, 2 * S)
    assert episode.phases["grasp"][0] == 2 * S and episode.phases["lift"][1] == t[-1]
    assert episode.report[0] == Note("x.csv: 10 samples") and "phases: old note" not in lines(episode.report)
    apply_phases(episode, None, Signals(S, int(t[-1]), contact=contact), 0)  # the recording started at 0
    assert episode.phases_method == "auto" and episode.phases["approach"][0] == 0
    assert abs(episode.phases["grasp"][0] - 4 * S) < S // 10
    with pytest.raises(ValueError, match="approach"):
        apply_phases(episode, {"approach": (0, 20 * S)}, Signals(0, int(t[-1]), contact=contact), None)

    trial = tmp_path / "trial_000"
    trial.mkdir()
    (trial / "phases.json").write_text(json.dumps({"lift": [9 * S, 10 * S]}))
    set_phases(episode, Trial.open(trial), Signals(0, 10 * S, contact=contact))
    assert episode.phases_method == "manual" and episode.phases["lift"] == (9 * S, 10 * S)
    (trial / "phases.json").write_text(json.dumps({"lift": [9 * S, 11 * S]}))
    with pytest.raises(TrialError, match=r"^trial_000/phases.json: "):
        set_phases(episode, Trial.open(trial), Signals(0, 10 * S, contact=contact))


def test_unclaimed_findings_on_one_file_merge_into_one_line():
    a = Unclaimed("t/x.bag", "A (one)", "/j (J)")
    b = Unclaimed("t/x.bag", "B (two)", "/j (J)")
    assert str(Unclaimed.merge([a, b])) == "t/x.bag: no topic of type A (one) or B (two); has /j (J)"
    assert Unclaimed.merge([a, Unclaimed("t/y.bag", "B (two)", "nothing")]) is a
