"""Barrett hand trials: every bag kind and barrett.csv into one episode; q labels; phases; bad input."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import tactile_data as td
from bagtools import CUSTOM, T0, custom_store, joint_state, stamp, write_bag
from conftest import lines
from tactile_data.assessment import AssessmentParams, grasp_quality
from tactile_data.convert import convert
from tactile_data.converters import detect_source
from tactile_data.converters.barrett import BARRETT, angle_class
from tactile_data.converters.trial import ConvertOptions
from tactile_data.errors import TrialError
from tactile_data.phases import SETTLE_S, Signals, closed_at, segment_phases
from tactile_data.ros.typestore import typestore

TACTILE = "bhand_controller/msg/TactileArray"
JOINT_STATE = "sensor_msgs/msg/JointState"
TOPICS = {"taxels": "/bhand_node/tact_array", "joints": "/joint_states"}
JOINTS = ["bh_j11_joint", "bh_j12_joint", "bh_j13_joint", "bh_j21_joint", "bh_j22_joint", "bh_j23_joint",
          "bh_j32_joint", "bh_j33_joint"]
STRAIN_AT = [1, 4, 6]  # indices of bh_j12, bh_j22, bh_j32
RATE_HZ = 50.0
CLOSING_S = (1.0, 1.6)


@dataclass
class Samples:
    """A small synthetic grasp: the hand closes in CLOSING_S, contact builds, then holds (or slips)."""

    t_ns: np.ndarray
    fingers: np.ndarray  # [n, 3, 24]
    palm: np.ndarray  # [n, 24]
    position: np.ndarray  # [n, 8]
    strain: np.ndarray  # [n, 3]


def grasp(n: int = 150, peak: float = 3.0, strain: float = 0.8, slips: bool = False) -> Samples:
    t = T0 + (np.arange(n) * 1e9 / RATE_HZ).astype(np.int64)
    s = np.arange(n) / RATE_HZ
    closure = np.clip((s - CLOSING_S[0]) / (CLOSING_S[1] - CLOSING_S[0]), 0, 1)
    load = np.clip((s - 1.3) / 0.3, 0, 1) * (np.where(s > 2.6, 0.05, 1.0) if slips else 1.0)
    pattern = np.linspace(0.2, 1.0, 24, dtype=np.float32)
    fingers = (load[:, None, None] * peak * pattern[None, None, :] * np.array([1.0, 0.9, 0.8])[None, :, None])
    position = np.zeros((n, 8))
    position[:, STRAIN_AT] = 1.2 * closure[:, None]
    position[:, [2, 5, 7]] = 0.4 * closure[:, None]
    return Samples(t, fingers.astype(np.float32), (0.1 * load[:, None] * pattern).astype(np.float32), position,
                   strain * load[:, None] * np.array([1.0, 0.8, 0.9]))


def final_q(samples: Samples, params: AssessmentParams = AssessmentParams()) -> float:
    return grasp_quality(samples.fingers[-1].max(axis=1), samples.strain[-1], params)


def records(samples: Samples, topics: dict[str, str] = TOPICS, cells: dict[int, int] | None = None,
            palm: bool = True) -> list:
    types = typestore().types
    out = []
    for i, t in enumerate(samples.t_ns):
        f = [samples.fingers[i, k] for k in range(3)]
        if cells and i in cells:
            f[1] = f[1][: cells[i]]
        msg = types[TACTILE](header=stamp(int(t)), finger1=f[0], finger2=f[1], finger3=f[2],
                             palm=samples.palm[i] if palm else np.zeros(0, np.float32))
        out.append((topics["taxels"], TACTILE, int(t), msg))
        effort = np.full(8, np.nan)
        effort[STRAIN_AT] = samples.strain[i]
        joints = joint_state(int(t) + 1, JOINTS, samples.position[i], effort)
        out.append((topics["joints"], JOINT_STATE, int(t) + 1, joints))
    return out


def bag_trial(root: Path, kind: str, samples: Samples, name: str = "trial_000", **kwargs) -> Path:
    trial = root / name
    trial.mkdir(parents=True)
    target = trial / {"ros1": "grasp.bag", "bare-mcap": "grasp.mcap"}.get(kind, "grasp")
    write_bag(target, kind, records(samples, **kwargs))
    return trial


def csv_trial(root: Path, samples: Samples, name: str = "trial_000", positions: bool = True) -> Path:
    trial = root / name
    trial.mkdir(parents=True)
    columns = {"t_ns": samples.t_ns}
    for k in range(3):
        columns |= {f"finger{k + 1}_{c}": samples.fingers[:, k, c] for c in range(24)}
    columns |= {f"palm_{c}": samples.palm[:, c] for c in range(24)}
    columns |= {f"strain_{k}": samples.strain[:, k] for k in range(3)}
    if positions:
        columns |= {f"pos_{j}": samples.position[:, k] for k, j in enumerate(JOINTS)}
    pd.DataFrame(columns).to_csv(trial / "barrett.csv", index=False)
    return trial


def write_json(path: Path, value: object) -> None:
    path.write_text(json.dumps(value))


def only_failure(summary, out: Path, episode_id: str = "trial_000") -> str:
    assert [r.status for r in summary.results] == ["failed"]
    assert not (out / "episodes" / f"{episode_id}.mcap").exists()
    assert not (out / "dataset" / "taxels" / f"{episode_id}.parquet").exists()
    return summary.results[0].error


# --- the same episode from every input kind -----------------------------------------------------

def test_every_bag_kind_and_the_csv_give_the_same_episode(tmp_path):
    samples = grasp()
    trials = {kind: bag_trial(tmp_path / kind, kind, samples) for kind in ("ros1", "sqlite3", "mcap", "bare-mcap")}
    trials["csv"] = csv_trial(tmp_path / "csv", samples)
    episodes = {}
    for kind, trial in trials.items():
        out = tmp_path / f"out-{kind}"
        summary = convert(trial, out)
        assert summary.count("converted") == 1, summary.results[0].error
        from_mcap = td.read_episode(out / "episodes" / "trial_000.mcap")
        from_parquet = td.open_dataset(out / "dataset").episode("trial_000")
        for stream in ("taxels", "joints"):
            pd.testing.assert_frame_equal(from_mcap.stream(stream), from_parquet.stream(stream), check_dtype=False)
        episodes[kind] = from_parquet
    reference = episodes["ros1"]
    taxels = reference.stream("taxels")
    assert taxels["pad"].tolist()[:4] == ["finger1", "finger2", "finger3", "palm"]
    assert len(taxels) == 4 * 150 and set(taxels["rows"]) == {3} and set(taxels["cols"]) == {8}
    np.testing.assert_array_equal(np.stack(taxels["values"][1::4]), samples.fingers[:, 1])
    joints = reference.stream("joints")
    strain = joints[joints["joint"] == "bh_j22_joint"]["effort"].to_numpy()
    np.testing.assert_allclose(strain, samples.strain[:, 1])
    assert reference.source == "barrett" and reference.label == "stable"
    assert reference.meta["q_final"] == pytest.approx(final_q(samples))
    for kind, episode in episodes.items():
        pd.testing.assert_frame_equal(episode.stream("taxels"), taxels, obj=kind)
        got = episode.stream("joints")
        if kind == "csv":  # the csv has no joint times of its own: its joints sit on the taxel times
            got = got.assign(t_ns=got["t_ns"] + 1)
        pd.testing.assert_frame_equal(got, joints, obj=kind)
        assert (episode.label, episode.meta["q_final"]) == (reference.label, reference.meta["q_final"])
        assert episode.phases.keys() == reference.phases.keys()


def test_detect_tells_barrett_from_exo_and_robotiq(tmp_path):
    samples = grasp(20)
    assert detect_source(bag_trial(tmp_path, "ros1", samples, "bag")) == "barrett"
    assert detect_source(csv_trial(tmp_path, samples, "csv")) == "barrett"
    exo = bag_trial(tmp_path, "ros1", samples, "exo")
    (exo / "tactip_0.mp4").write_bytes(b"")
    assert detect_source(exo) == "exo"
    assert detect_source(tmp_path) is None  # a session: no bag of its own


def test_barrett_detection_does_not_look_at_pads_json(tmp_path):
    trial = bag_trial(tmp_path, "ros1", grasp(20), "bag")
    assert BARRETT.detect(trial) == 1
    (trial / "pads.json").write_text('{"pads": []}')  # a stray one: the bag holds no Robotiq taxels
    assert BARRETT.detect(trial) == 1 and detect_source(trial) == "barrett"


class Fake:
    """A source that claims every folder with a fixed score, or fails."""

    EXPECTS, SYNTH = "anything", None

    def __init__(self, name: str, score: float | Exception) -> None:
        self.SOURCE, self.score = name, score

    def detect(self, trial_dir: Path) -> float:
        if isinstance(self.score, Exception):
            raise self.score
        return self.score

    def convert_trial(self, trial, writer, *, size=256, options=None):
        raise NotImplementedError

    def phase_signals(self, episode):
        raise NotImplementedError


def test_the_highest_detection_score_wins_and_ties_go_to_the_first(tmp_path, monkeypatch):
    def registry(*sources: Fake) -> None:
        monkeypatch.setattr("tactile_data.converters.SOURCES", {s.SOURCE: s for s in sources})

    registry(Fake("a", 1), Fake("b", 2), Fake("c", 2))
    assert detect_source(tmp_path) == "b"
    assert detect_source(tmp_path, ["a", "c"]) == "c"
    registry(Fake("a", True), Fake("b", 1.0))
    assert detect_source(tmp_path) == "a"
    registry(Fake("a", RuntimeError("crash")), Fake("b", TrialError("t: broken")), Fake("c", 1))
    assert detect_source(tmp_path) == "c"  # what others found is said only when no source claims the folder
    registry(Fake("a", 0), Fake("b", TrialError("t: broken")), Fake("c", RuntimeError("crash")))
    with pytest.raises(TrialError, match="^t: broken$"):
        detect_source(tmp_path)
    registry(Fake("a", False))
    assert detect_source(tmp_path) is None


def detect_error(trial: Path) -> str:
    with pytest.raises(TrialError) as error:
        detect_source(trial)
    return str(error.value)


def test_a_bag_of_neither_hand_says_what_it_holds_and_what_is_expected(tmp_path):
    samples = grasp(20)
    trial = tmp_path / "trial_004"
    trial.mkdir()
    write_bag(trial / "grasp.bag", "ros1", records(samples)[1::2])
    assert detect_error(trial) == (
        "trial_004/grasp.bag: no topic of type bhand_controller/msg/TactileArray (barrett) or "
        "tactile_msgs/msg/TaxelArray (robotiq); has /joint_states (sensor_msgs/msg/JointState)")
    text = typestore().types["std_msgs/msg/String"](data="hello")
    write_bag(trial / "grasp_1.bag", "ros1", [(TOPICS["taxels"], "std_msgs/msg/String", T0, text)])
    (trial / "grasp.bag").rename(trial / "grasp_0.bag")
    assert detect_error(trial) == ("trial_004/grasp_0.bag, grasp_1.bag: topic /bhand_node/tact_array is "
                                   "std_msgs/msg/String, barrett expects bhand_controller/msg/TactileArray")


# --- labels, q and meta -----------------------------------------------------------------------------

def test_label_is_computed_from_both_q_and_both_are_stored(tmp_path):
    samples = grasp(slips=True)
    trial = bag_trial(tmp_path, "ros1", samples)
    write_json(trial / "trial.json", {"object": "mug", "grasp": {"x": 120, "y": 80, "angle_deg": 47.0}})
    out = tmp_path / "out"
    convert(trial, out)
    episode = td.read_episode(out / "episodes" / "trial_000.mcap")
    meta = episode.meta
    assert episode.label == "unstable" and episode.object == "mug"
    assert meta["q_final"] == pytest.approx(final_q(samples)) and meta["q_final"] < 0.6
    assert meta["q_closed"] > 0.6  # held when the closing stopped, slipped in the swing
    closed = meta["closed_ns"]
    assert abs(closed - (T0 + int(CLOSING_S[1] * 1e9))) < 0.1e9
    assert meta["assessment"] == {"t_star": 2.0, "s_star": 0.5, "k_t": 6.0, "k_s": 6.0, "threshold": 0.6}
    assert meta["grasp"] == {"x": 120, "y": 80, "angle_deg": 47.0, "angle_class": 5}
    assert any(line.startswith("assessment: q_closed") and line.endswith(": unstable")
               for line in lines(episode.report))


def test_stable_needs_q_above_the_threshold_at_the_closing_too(tmp_path):
    """Guo et al.: stable when q is *still* above the threshold after the lift-and-swing: a grip
    that was weak when the closing ended is unstable, however firm it is at the end."""
    samples = grasp()
    late = np.arange(len(samples.t_ns)) / RATE_HZ > 2.6  # after closed_ns (fingers stopped + SETTLE_S)
    samples.fingers *= np.where(late, 1.0, 1 / 6)[:, None, None].astype(np.float32)
    samples.strain *= np.where(late, 1.0, 1 / 6)[:, None]
    out = tmp_path / "out"
    convert(bag_trial(tmp_path, "ros1", samples), out)
    episode = td.read_episode(out / "episodes" / "trial_000.mcap")
    assert episode.meta["closed_ns"] < T0 + int(2.6e9)
    assert episode.meta["q_closed"] < 0.6 < episode.meta["q_final"]
    assert episode.label == "unstable"
    assert AssessmentParams().stable(episode.meta["q_final"])  # q_final alone would say stable


def test_without_a_closing_q_final_alone_decides_and_the_report_says_so(tmp_path):
    samples = grasp()
    for array in (samples.fingers, samples.palm, samples.strain):
        array[:] = array[-1]  # holding from the first sample: no closing to find
    out = tmp_path / "out"
    convert(csv_trial(tmp_path, samples, positions=False), out)
    episode = td.read_episode(out / "episodes" / "trial_000.mcap")
    assert episode.meta["closed_ns"] is None and episode.meta["q_closed"] is None
    assert episode.meta["q_final"] == pytest.approx(final_q(samples)) and episode.meta["q_final"] > 0.6
    assert episode.label == "stable"
    assert any(line.startswith("assessment: q_closed none (no closing found: q_final alone decides), q_final ")
               and line.endswith(": stable") for line in lines(episode.report))


def test_given_label_wins_and_q_is_still_stored(tmp_path):
    samples = grasp(slips=True)
    trial = bag_trial(tmp_path, "sqlite3", samples)
    write_json(trial / "trial.json", {"label": "stable", "operator": "B"})
    out = tmp_path / "out"
    convert(trial, out)
    episode = td.open_dataset(out / "dataset").episode("trial_000")
    assert episode.label == "stable" and episode.meta["operator"] == "B"
    assert episode.meta["q_final"] < 0.6


def test_labels_csv_wins_too(tmp_path):
    session = tmp_path / "session"
    bag_trial(session, "ros1", grasp(slips=True))
    (session / "labels.csv").write_text("trial,object,label\ntrial_000,cup,stable\n")
    out = tmp_path / "out"
    convert(session, out)
    episode = td.open_dataset(out / "dataset").episode("trial_000")
    assert (episode.label, episode.object) == ("stable", "cup")


def test_assessment_options_change_the_label_and_are_stored(tmp_path):
    samples = grasp()
    trial = bag_trial(tmp_path, "ros1", samples)
    out = tmp_path / "out"
    convert(trial, out, options=ConvertOptions(assessment={"threshold": 5.0, "t_star": 3.0}))
    episode = td.open_dataset(out / "dataset").episode("trial_000")
    params = AssessmentParams(t_star=3.0, threshold=5.0)
    assert episode.label == "unstable"
    assert episode.meta["q_final"] == pytest.approx(final_q(samples, params))
    assert episode.meta["assessment"]["t_star"] == 3.0 and episode.meta["assessment"]["threshold"] == 5.0
    summary = convert(trial, tmp_path / "bad", options=ConvertOptions(assessment={"tstar": 1.0}))
    assert only_failure(summary, tmp_path / "bad").startswith("trial_000: unknown assessment parameter 'tstar'")


def test_angle_class_rounds_to_ten_degree_classes_modulo_180():
    angles = (0.0, 4.9, 5.0, 47.0, 355.0, 359.0, -3.0, -7.0, 725.0, 170.0, 174.9, 175.0, 180.0, 190.0, 265.0)
    assert [angle_class(a) for a in angles] == [0, 0, 1, 5, 0, 0, 0, 17, 1, 17, 17, 0, 0, 1, 9]


def test_a_grasp_turned_by_180_degrees_is_the_same_class():
    """Guo et al.: 18 rotation classes, 0°, 10°, ..., 170°."""
    angles = np.arange(-360.0, 360.0, 2.5)
    classes = [angle_class(a) for a in angles]
    assert set(classes) == set(range(18))
    assert classes == [angle_class(a + 180.0) for a in angles] == [angle_class(a - 180.0) for a in angles]
    assert [angle_class(10.0 * k) for k in range(18)] == list(range(18))


# --- phases -----------------------------------------------------------------------------------------

def test_phases_from_joints_and_settle_time(tmp_path):
    trial = bag_trial(tmp_path, "ros1", grasp())
    out = tmp_path / "out"
    convert(trial, out)
    episode = td.open_dataset(out / "dataset").episode("trial_000")
    assert episode.phases_method == "auto"
    grasp_start, lift_start = episode.phases["grasp"][0], episode.phases["lift"][0]
    assert abs(grasp_start - (T0 + int(CLOSING_S[0] * 1e9))) < 0.1e9
    assert abs(lift_start - (T0 + int((CLOSING_S[1] + SETTLE_S) * 1e9))) < 0.1e9  # stopped + settle time
    assert episode.meta["closed_ns"] <= lift_start
    assert episode.phases["approach"][0] == T0


@pytest.mark.parametrize("positions", [True, False])
def test_phase_signals_of_the_episode_give_the_converted_phases(tmp_path, positions):
    trial = csv_trial(tmp_path, grasp(), positions=positions)
    convert(trial, tmp_path / "out")
    for episode in (td.read_episode(tmp_path / "out" / "episodes" / "trial_000.mcap"),
                    td.open_dataset(tmp_path / "out" / "dataset").episode("trial_000")):
        assert segment_phases(BARRETT.phase_signals(episode))[0] == episode.phases


def signals(squeeze_s: float, settle_s: float) -> Signals:
    """Fingers stop at 1.0 s; the pressure rises from 0.9 s for ``squeeze_s``; flat after."""
    t = T0 + np.arange(300) * 10_000_000
    s = np.arange(300) / 100
    aperture = -np.clip((s - 0.5) / 0.5, 0, 1)
    pressure = np.clip((s - 0.9) / squeeze_s, 0, 1) + (s > 0.9) * settle_s * s  # settle_s > 0: still rising
    return Signals(int(t[0]), int(t[-1]), (t, aperture), None, (t, pressure))


def test_closed_when_fingers_stopped_and_pressure_settled():
    stopped = T0 + 1_000_000_000
    assert closed_at(signals(0.05, 0.0)) == pytest.approx(stopped, abs=60_000_000)  # pressure settled first
    squeeze = closed_at(signals(0.4, 0.0))
    assert squeeze == pytest.approx(T0 + 1_300_000_000, abs=60_000_000)  # the grip builds until 1.3 s
    capped = closed_at(signals(0.4, 5.0))  # never after the assumed lift onset
    assert capped == pytest.approx(stopped + int(SETTLE_S * 1e9), abs=60_000_000)


def test_csv_without_positions_segments_on_contact(tmp_path):
    trial = csv_trial(tmp_path, grasp(), positions=False)
    out = tmp_path / "out"
    convert(trial, out)
    episode = td.open_dataset(out / "dataset").episode("trial_000")
    assert episode.phases_method == "auto"
    assert abs(episode.phases["grasp"][0] - (T0 + int(1.3e9))) < 0.1e9  # contact onset
    assert "barrett.csv: no pos_ columns; phases from the taxels alone" in lines(episode.report)
    assert np.isnan(episode.stream("joints")["position"]).all()


def test_manual_phases_win(tmp_path):
    trial = bag_trial(tmp_path, "mcap", grasp())
    phases = {"approach": [T0, T0 + 10], "grasp": [T0 + 10, T0 + 20], "lift": [T0 + 20, T0 + 30]}
    write_json(trial / "phases.json", phases)
    out = tmp_path / "out"
    convert(trial, out)
    episode = td.read_episode(out / "episodes" / "trial_000.mcap")
    assert episode.phases_method == "manual" and episode.phases["grasp"] == (T0 + 10, T0 + 20)


# --- topics and definitions -------------------------------------------------------------------------

def test_topic_override(tmp_path):
    topics = {"taxels": "/hand/tactile", "joints": "/hand/joints"}
    trial = bag_trial(tmp_path, "ros1", grasp(40), topics=topics)
    summary = convert(trial, tmp_path / "default")
    assert only_failure(summary, tmp_path / "default").startswith(
        "trial_000/grasp.bag: no topic /bhand_node/tact_array (has /hand/joints, /hand/tactile)")
    summary = convert(trial, tmp_path / "out", options=ConvertOptions(topics=topics))
    assert summary.count("converted") == 1, summary.results[0].error


def test_topic_override_of_the_wrong_type_is_one_line(tmp_path):
    topics = {"taxels": "/hand/tactile", "joints": "/hand/joints"}
    trial = bag_trial(tmp_path, "ros1", grasp(20), topics=topics)
    summary = convert(trial, tmp_path / "out", options=ConvertOptions(topics={"taxels": "/hand/joints",
                                                                             "joints": "/hand/tactile"}))
    assert only_failure(summary, tmp_path / "out") == (
        "trial_000/grasp.bag: topic /hand/joints is of type sensor_msgs/msg/JointState, expected "
        "bhand_controller/msg/TactileArray")
    summary = convert(trial, tmp_path / "out", options=ConvertOptions(topics={"taxels": "/hand/joints",
                                                                             "joints": "/hand/joints"}))
    assert only_failure(summary, tmp_path / "out") == (
        "trial_000: --topic gives taxels and joints one topic, /hand/joints; each stream needs its own")


def test_bag_without_definitions_converts_with_schemas(tmp_path):
    trial = tmp_path / "trial_000"
    trial.mkdir()
    write_bag(trial / "grasp", "sqlite3", records(grasp(40)), definitions=False)
    summary = convert(trial, tmp_path / "out")
    assert summary.count("converted") == 1, summary.results[0].error


def test_bag_without_definitions_of_a_type_we_do_not_ship(tmp_path):
    store = custom_store()
    hand = [r for r in records(grasp(20)) if r[1] == TACTILE]
    grips = [("/joint_states", CUSTOM, t, store.types[CUSTOM](header=stamp(t, store), force=1.0))
             for _, _, t, _ in hand]
    trial = tmp_path / "trial_000"
    trial.mkdir()
    write_bag(trial / "grasp", "sqlite3", hand + grips, store=store, definitions=False)
    summary = convert(trial, tmp_path / "out")
    assert only_failure(summary, tmp_path / "out") == (
        f"trial_000/grasp: topic /joint_states is of type {CUSTOM}, which neither the bag nor schemas/ defines")


# --- bad input --------------------------------------------------------------------------------------

def test_wrong_cell_count_is_an_error(tmp_path):
    trial = bag_trial(tmp_path, "ros1", grasp(50), cells={3: 23, 9: 23, 10: 23, 40: 23})
    summary = convert(trial, tmp_path / "out")
    assert only_failure(summary, tmp_path / "out") == (
        "trial_000/grasp.bag: finger2 has 23 cells in 4 of 50 messages, expected 24")


def test_nan_taxels_are_an_error(tmp_path):
    samples = grasp(50)
    samples.fingers[[5, 7], 2, :3] = np.nan
    trial = bag_trial(tmp_path, "ros1", samples)
    summary = convert(trial, tmp_path / "out")
    assert (only_failure(summary, tmp_path / "out")
            == "trial_000/grasp.bag: finger3 has 6 NaN values in 2 of 50 messages")


def test_out_of_order_stamps_are_sorted_as_a_repair(tmp_path):
    samples = grasp(60)
    recs = records(samples)
    (topic, kind, t10, m10), (_, _, t11, m11) = recs[20], recs[22]  # tactile messages 10 and 11
    recs[20], recs[22] = (topic, kind, t10, m11), (topic, kind, t11, m10)  # in bag order, stamps reversed
    trial = tmp_path / "trial_000"
    trial.mkdir()
    write_bag(trial / "grasp.bag", "ros1", recs)
    out = tmp_path / "out"
    summary = convert(trial, out)
    assert ("grasp.bag: /bhand_node/tact_array time stamps were not in order; sorted (repair)"
            in lines(summary.results[0].report))
    taxels = td.open_dataset(out / "dataset").episode("trial_000").stream("taxels")
    assert taxels["t_ns"].is_monotonic_increasing
    np.testing.assert_array_equal(np.stack(taxels["values"][::4]), samples.fingers[:, 0])


def test_a_message_stamped_a_million_seconds_late_is_dropped_as_a_repair(tmp_path):
    samples = grasp(60)
    recs = records(samples)
    topic, kind, t, msg = recs[20]  # tactile message 10
    msg.header.stamp.sec += 10**6
    trial = tmp_path / "trial_000"
    trial.mkdir()
    write_bag(trial / "grasp.bag", "ros1", recs)
    summary = convert(trial, tmp_path / "out")
    assert ("grasp.bag: /bhand_node/tact_array: 1 of 60 time stamps more than 60 s from both neighbours; dropped "
            "(repair)") in lines(summary.results[0].report)
    episode = td.open_dataset(tmp_path / "out" / "dataset").episode("trial_000")
    assert episode.time_range == (T0, samples.t_ns[-1] + 1)  # the last joint state, 1 ns after the last taxels
    taxels = episode.stream("taxels")
    np.testing.assert_array_equal(np.stack(taxels["values"][::4]), np.delete(samples.fingers[:, 0], 10, axis=0))


def test_csv_row_stamped_far_from_both_neighbours_is_dropped(tmp_path):
    samples = grasp(30)
    trial = csv_trial(tmp_path, samples)
    df = pd.read_csv(trial / "barrett.csv")
    df.loc[7, "t_ns"] -= 10**15
    df.to_csv(trial / "barrett.csv", index=False)
    summary = convert(trial, tmp_path / "out")
    assert any(line.startswith("barrett.csv: 1 ") and line.endswith(" (repair)")
               for line in lines(summary.results[0].report))
    assert "barrett.csv: 29 samples" in lines(summary.results[0].report)
    episode = td.open_dataset(tmp_path / "out" / "dataset").episode("trial_000")
    assert episode.time_range == (T0, samples.t_ns[-1])


def test_csv_missing_column_and_bad_values(tmp_path):
    trial = csv_trial(tmp_path, grasp(30))
    df = pd.read_csv(trial / "barrett.csv")
    df.drop(columns=["strain_1", "finger3_7"]).to_csv(trial / "barrett.csv", index=False)
    summary = convert(trial, tmp_path / "out")
    assert only_failure(summary, tmp_path / "out") == "trial_000/barrett.csv: missing columns finger3_7, strain_1"
    df.loc[4, "strain_2"] = np.nan
    df["finger1_0"] = df["finger1_0"].astype(object)
    df.loc[6, "finger1_0"] = "x"
    df.to_csv(trial / "barrett.csv", index=False)
    summary = convert(trial, tmp_path / "out")
    assert only_failure(summary, tmp_path / "out") == (
        "trial_000/barrett.csv: 2 values are not numbers (the first on line 6, column strain_2)")


def test_unreadable_bag_fails_its_trial_alone_naming_the_file(tmp_path):
    session = tmp_path / "session"
    bag_trial(session, "ros1", grasp(20), "trial_000")
    (session / "trial_001").mkdir()
    (session / "trial_001" / "grasp.bag").write_bytes(np.random.default_rng(0).bytes(3000))
    summary = convert(session, tmp_path / "out")
    assert [(r.episode_id, r.status) for r in summary.results] == [("trial_000", "converted"), ("trial_001", "failed")]
    assert summary.results[1].error == ("trial_001/grasp.bag: cannot read the bag (not a readable ROS1 bag: bytes "
                                        "that should be text are not UTF-8)")


def test_csv_rows_out_of_order_are_sorted(tmp_path):
    samples = grasp(40)
    trial = csv_trial(tmp_path, samples)
    df = pd.read_csv(trial / "barrett.csv")
    df.iloc[[5, 6]] = df.iloc[[6, 5]].to_numpy()
    df.to_csv(trial / "barrett.csv", index=False)
    summary = convert(trial, tmp_path / "out")
    assert "barrett.csv: time stamps were not in order; sorted (repair)" in lines(summary.results[0].report)


def test_the_bags_frame_ids_are_kept_and_an_empty_one_becomes_the_streams_name(tmp_path):
    from tactile_data.formats.mcap_episode import open_mcap
    from tactile_data.ros.typestore import typestore
    from tactile_data.synth.barrett import synth_barrett_session

    raw = tmp_path / "raw"
    synth_barrett_session(raw, episodes=1, seed=3, duration_s=2.0, storage="ros1")
    summary = convert(raw, tmp_path / "out")
    assert not summary.failed
    frame_ids = {}
    with open_mcap(tmp_path / "out" / "episodes" / "trial_000.mcap") as reader:
        for schema, channel, message in reader.iter_messages(topics=["/joint_states", "/taxels"]):
            frame_ids[channel.topic] = typestore().deserialize_cdr(message.data, schema.name).header.frame_id
    # the driver stamps its tactile arrays in the palm's frame and leaves the joint states' empty
    assert frame_ids == {"/joint_states": "joints", "/taxels": "bhand_palm_link"}
