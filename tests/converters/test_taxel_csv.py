"""Tabular grasp sets (taxel-csv): ids, text label rules, pads, per-row input hashes, every
validation error, a round trip through the writers, and the real BioTac SP set."""

from __future__ import annotations

import csv
import os
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import lines
from tactile_data.converters.taxel_csv import SOURCE, TableError, detect_file, read_table
from tactile_data.converters.trial import ConvertOptions
from tactile_data.errors import TrialError

REAL = Path(os.environ.get("TACTILE_DATA_REAL", Path(__file__).parents[2] / ".." / "shared" / "real")) / "bts3"
REAL_FILE = REAL / "biotac-palmdown-grasps.csv"
BIOTAC = ConvertOptions(label_column="slipped", unstable_when="1", object_column="object",
                        pads={"ff": "ff_biotac_", "mf": "mf_biotac_", "th": "th_biotac_"})


def write_csv(path: Path, header: list[str], rows: list[list[object]]) -> Path:
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)
    return path


def grasps(tmp_path: Path, n: int = 3, name: str = "grasps.csv") -> Path:
    """``object, slipped, a_1..a_3, b_1..b_2`` with values row*10 + column number."""
    header = ["object", "slipped", "a_1", "a_2", "a_3", "b_1", "b_2"]
    rows = [[f"obj{i % 2}", "1" if i % 2 else "0", *(i * 10 + k for k in (1, 2, 3)), *(i * 10 + k for k in (1, 2))]
            for i in range(n)]
    return write_csv(tmp_path / name, header, rows)


OPTIONS = ConvertOptions(label_column="slipped", unstable_when="1", object_column="object", pads={"a": "a_", "b": "b_"})


def error_of(path: Path, options: ConvertOptions) -> str:
    with pytest.raises(TableError) as info:
        read_table(path, options)
    message = str(info.value)
    assert isinstance(info.value, TrialError)
    assert "\n" not in message
    assert message.startswith(path.name + ":")
    return message


# --- episodes --------------------------------------------------------------------------------

def test_ids_are_stem_and_zero_padded_row(tmp_path: Path) -> None:
    episodes, report = read_table(grasps(tmp_path, 12, "my-set.csv"), OPTIONS)
    assert [e.episode_id for e in episodes] == [f"my-set-{i:05d}" for i in range(12)]
    assert episodes[11].episode_id == "my-set-00011"
    assert all(e.source == SOURCE == "taxel-csv" for e in episodes)
    assert all(not e.phases and e.phases_method is None for e in episodes)
    assert lines(report) == ["my-set.csv: 12 rows; pads a 3, b 2; labels 6 unstable, 6 stable, 0 none"]


def test_snapshot_meta_and_object(tmp_path: Path) -> None:
    episodes, _ = read_table(grasps(tmp_path), OPTIONS)
    episode = episodes[2]
    assert episode.object == "obj0" and episodes[1].object == "obj1"
    assert episode.meta == {"file": "grasps.csv", "row": 2, "columns": {"object": "obj0", "slipped": "0"}}
    assert episode.streams == ["taxels"]
    taxels = episode.stream("taxels")
    assert list(taxels.columns) == ["t_ns", "pad", "rows", "cols", "values"]
    assert taxels["t_ns"].tolist() == [0, 0] and taxels["t_ns"].dtype == np.int64
    assert taxels["pad"].tolist() == ["a", "b"]
    assert taxels["rows"].tolist() == [1, 1] and taxels["cols"].tolist() == [3, 2]
    assert all(v.dtype == np.float32 for v in taxels["values"])
    np.testing.assert_array_equal(taxels["values"][0], [21, 22, 23])
    np.testing.assert_array_equal(taxels["values"][1], [21, 22])
    assert episode.time_range == (0, 0)


def test_no_object_or_label_columns(tmp_path: Path) -> None:
    episodes, report = read_table(grasps(tmp_path), ConvertOptions(pads={"a": "a_"}))
    assert all(e.object is None and e.label is None for e in episodes)
    assert episodes[0].meta["columns"] == {"object": "obj0", "slipped": "0", "b_1": "1", "b_2": "2"}
    assert lines(report) == ["grasps.csv: 3 rows; pads a 3"]


def test_label_polarity_is_text(tmp_path: Path) -> None:
    cells = ["1", "1.0", "", "0", " 1 ", "yes", "   ", "01"]
    path = write_csv(tmp_path / "labels.set.csv", ["slipped", "t1"], [[c, 5] for c in cells])
    episodes, _ = read_table(path, ConvertOptions(label_column="slipped", unstable_when="1", pads={"t": "t"}))
    assert [e.label for e in episodes] == ["unstable", "stable", None, "stable", "unstable", "stable", None, "stable"]
    # the other way round: 1.0 is the unstable text, so 1 is not
    episodes, _ = read_table(path, ConvertOptions(label_column="slipped", unstable_when="1.0", pads={"t": "t"}))
    assert [e.label for e in episodes] == ["stable", "unstable", None, "stable", "stable", "stable", None, "stable"]
    # the text stays as written in meta
    assert episodes[4].meta["columns"] == {"slipped": " 1 "}


def test_na_like_text_is_not_missing(tmp_path: Path) -> None:
    """dtype=str and keep_default_na=False: "NA", "null", "nan" are labels' and objects' text."""
    rows = [["NA", "NA", 1], ["null", "nan", 2], ["", "", 3]]
    path = write_csv(tmp_path / "na.csv", ["object", "slipped", "t1"], rows)
    episodes, _ = read_table(path, ConvertOptions(label_column="slipped", unstable_when="NA", object_column="object",
                                                  pads={"t": "t"}))
    assert [(e.object, e.label) for e in episodes] == [("NA", "unstable"), ("null", "stable"), (None, None)]


def test_pads_ordered_by_number(tmp_path: Path) -> None:
    numbers = [10, 2, 1, 3, 4, 5, 6, 7, 8, 9, 11]
    header = ["object", *(f"ff_{k}" for k in numbers)]
    path = write_csv(tmp_path / "order.csv", header, [["x", *(100 + k for k in numbers)]])
    (episode,), _ = read_table(path, ConvertOptions(pads={"ff": "ff_"}))
    values = episode.stream("taxels")["values"][0]
    np.testing.assert_array_equal(values, 100 + np.arange(1, 12))


def test_prefixes_do_not_swallow_longer_names(tmp_path: Path) -> None:
    """``--pad f=f_`` takes f_1, f_2 only, not ff_1 or f_1x."""
    path = write_csv(tmp_path / "p.csv", ["f_1", "f_2", "ff_1", "f_1x", "xf_1"], [[1, 2, 3, "a", 5]])
    (episode,), _ = read_table(path, ConvertOptions(pads={"f": "f_", "ff": "ff_"}))
    taxels = episode.stream("taxels")
    assert taxels["cols"].tolist() == [2, 1]
    assert episode.meta["columns"] == {"f_1x": "a", "xf_1": "5"}


def test_values_as_recorded(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "v.csv", ["t1", "t2", "t3", "t4", "t5"], [["-2.5", " 7", "1e3", "nan", "3071"]])
    (episode,), _ = read_table(path, ConvertOptions(pads={"t": "t"}))
    expected = np.array([-2.5, 7, 1000, np.nan, 3071], np.float32)
    np.testing.assert_array_equal(episode.stream("taxels")["values"][0], expected)


def test_header_only_gives_no_episodes(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "empty.csv", ["object", "slipped", "a_1"], [])
    episodes, report = read_table(path, ConvertOptions(label_column="slipped", unstable_when="1", pads={"a": "a_"}))
    assert episodes == []
    assert lines(report) == ["empty.csv: 0 rows; pads a 1; labels 0 unstable, 0 stable, 0 none"]


def test_byte_order_mark(tmp_path: Path) -> None:
    path = tmp_path / "bom.csv"
    path.write_bytes("\ufeffobject,a_1\r\nmug,4\r\n".encode())
    (episode,), _ = read_table(path, ConvertOptions(object_column="object", pads={"a": "a_"}))
    assert episode.object == "mug"


# --- inputs ----------------------------------------------------------------------------------

def test_inputs_change_only_for_the_edited_row(tmp_path: Path) -> None:
    path = grasps(tmp_path, 5)
    before = [e.inputs for e in read_table(path, OPTIONS)[0]]
    assert before[3] == {"grasps.csv#00003": before[3]["grasps.csv#00003"]}
    assert all(len(h) == 64 for inputs in before for h in inputs.values())
    assert len({h for inputs in before for h in inputs.values()}) == 5
    lines = path.read_text().splitlines()
    lines[1 + 3] = lines[1 + 3].replace("31", "32", 1)  # one cell of row 3
    path.write_text("\n".join(lines) + "\n")
    after = [e.inputs for e in read_table(path, OPTIONS)[0]]
    assert [i for i in range(5) if before[i] != after[i]] == [3]
    # the same content read again: the same hashes
    assert after == [e.inputs for e in read_table(path, OPTIONS)[0]]


# --- errors ----------------------------------------------------------------------------------

def test_missing_label_column(tmp_path: Path) -> None:
    message = error_of(grasps(tmp_path), ConvertOptions(label_column="stable", unstable_when="1", pads={"a": "a_"}))
    assert message == "grasps.csv: no --label-column column 'stable' (has object, slipped, a_1..3, b_1..2)"


def test_missing_object_column(tmp_path: Path) -> None:
    message = error_of(grasps(tmp_path), ConvertOptions(object_column="item", pads={"a": "a_"}))
    assert message == "grasps.csv: no --object-column column 'item' (has object, slipped, a_1..3, b_1..2)"


def test_pad_prefix_matching_nothing(tmp_path: Path) -> None:
    message = error_of(grasps(tmp_path), ConvertOptions(pads={"a": "a_", "ff": "ff_biotac_"}))
    assert message.startswith("grasps.csv: --pad ff=ff_biotac_ matches no column ff_biotac_1")
    assert "(has object, slipped, a_1..3, b_1..2)" in message


def test_pad_columns_with_a_gap(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "gap.csv", ["a_1", "a_2", "a_4"], [[1, 2, 4]])
    message = error_of(path, ConvertOptions(pads={"a": "a_"}))
    assert message == "gap.csv: pad a: columns a_1..a_n must run from 1 without gaps (missing a_3)"


def test_pad_columns_numbered_twice_or_from_zero(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "twice.csv", ["a_1", "a_01", "a_2"], [[1, 1, 2]])
    assert "numbered twice: a_1, a_01" in error_of(path, ConvertOptions(pads={"a": "a_"}))
    path = write_csv(tmp_path / "zero.csv", ["a_0", "a_1"], [[0, 1]])
    assert "numbered from 0" in error_of(path, ConvertOptions(pads={"a": "a_"}))


def row_errors(path: Path, options: ConvertOptions) -> list[str]:
    return [str(item) for item in read_table(path, options)[0] if isinstance(item, TableError)]


def test_non_numeric_taxel_cells_fail_their_row_only(tmp_path: Path) -> None:
    header = ["object", "a_1", "a_2", "b_1"]
    rows = [["x", 1, 2, 3], ["y", 1, "oops", 3], ["z", "", 2, "n/a"], ["w", 1, 2, 3]]
    path = write_csv(tmp_path / "bad.csv", header, rows)
    items = read_table(path, ConvertOptions(pads={"a": "a_", "b": "b_"}))[0]
    assert [type(item).__name__ for item in items] == ["Episode", "RowError", "RowError", "Episode"]
    assert row_errors(path, ConvertOptions(pads={"a": "a_", "b": "b_"})) == [
        "bad.csv: row 1: 1 taxel cells are not numbers (first: column a_2: 'oops')",
        "bad.csv: row 2: 2 taxel cells are not numbers (first: column a_1: '')",
    ]
    assert row_errors(path, ConvertOptions(pads={"b": "b_"})) == [
        "bad.csv: row 2: 1 taxel cells are not numbers (first: column b_1: 'n/a')"]


def test_short_row_is_not_read_as_nan(tmp_path: Path) -> None:
    path = tmp_path / "short.csv"
    path.write_text("object,a_1,a_2\nx,1\ny,1,2\n")
    assert row_errors(path, ConvertOptions(pads={"a": "a_"})) == [
        "short.csv: row 0: 1 taxel cells are not numbers (first: column a_2: '')"]


def test_no_pad(tmp_path: Path) -> None:
    message = error_of(grasps(tmp_path), ConvertOptions(label_column="slipped", unstable_when="1"))
    assert message.startswith("grasps.csv: at least one --pad NAME=PREFIX is needed")


def test_label_column_without_unstable_when(tmp_path: Path) -> None:
    message = error_of(grasps(tmp_path), ConvertOptions(label_column="slipped", pads={"a": "a_"}))
    assert message == ("grasps.csv: --label-column slipped needs --unstable-when VALUE "
                       "(the label text that means unstable)")


def test_unstable_when_without_label_column(tmp_path: Path) -> None:
    message = error_of(grasps(tmp_path), ConvertOptions(unstable_when="1", pads={"a": "a_"}))
    assert "--unstable-when needs --label-column" in message


def test_unreadable_files(tmp_path: Path) -> None:
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert error_of(empty, ConvertOptions(pads={"a": "a_"})) == "empty.csv: empty file (no header)"
    ragged = tmp_path / "ragged.csv"
    ragged.write_text("a_1,a_2\n1,2\n1,2,3,4\n")
    assert error_of(ragged, ConvertOptions(pads={"a": "a_"})).startswith("ragged.csv: not a readable CSV table (")
    latin = tmp_path / "latin.csv"
    latin.write_bytes("object,a_1\ncaf\xe9,1\n".encode("latin-1"))
    assert error_of(latin, ConvertOptions(pads={"a": "a_"})).startswith("latin.csv: not a readable CSV table (")


# --- detection -------------------------------------------------------------------------------

def test_detect_file(tmp_path: Path) -> None:
    assert detect_file(grasps(tmp_path))
    trial = tmp_path / "trial_001"
    trial.mkdir()
    for name in ("barrett.csv", "robotiq.csv", "displacement.csv", "imu.csv", "tactip_0.frames.csv",
                 "imu.bin.times.csv", "labels.csv"):
        assert not detect_file(grasps(trial, name=name)), name
    timed = write_csv(tmp_path / "forces.csv", ["t_ns", "f1"], [[0, 1]])
    assert not detect_file(timed)
    assert not detect_file(write_csv(tmp_path / "forces_s.csv", ["t_s", "f1"], [[0, 1]]))
    assert not detect_file(tmp_path / "absent.csv")
    assert not detect_file(trial)
    (tmp_path / "grasps.txt").write_text("object,a_1\nx,1\n")
    assert not detect_file(tmp_path / "grasps.txt")


# --- the writers -----------------------------------------------------------------------------

def test_round_trip_through_the_writers(tmp_path: Path) -> None:
    from tactile_data import open_dataset, read_episode
    from tactile_data.formats.episode_writer import write_episode
    from tactile_data.formats.parquet_dataset import write_episodes_table

    episodes, _ = read_table(grasps(tmp_path, 2), OPTIONS)
    out = tmp_path / "out"
    rows = [write_episode(e, out) for e in episodes]
    write_episodes_table(out / "dataset", rows)
    assert [(s["stream"], s["count"]) for s in rows[1]["streams"]] == [("taxels", 1)]
    assert rows[1]["label"] == "unstable" and rows[1]["object"] == "obj1"
    mcap, dataset = read_episode(out / "episodes" / "grasps-00001.mcap"), open_dataset(out / "dataset")
    for back in (mcap, dataset.episode("grasps-00001")):
        assert (back.episode_id, back.source, back.object, back.label) == ("grasps-00001", SOURCE, "obj1", "unstable")
        assert back.meta == episodes[1].meta and back.inputs == episodes[1].inputs
        taxels = back.stream("taxels")
        assert taxels["pad"].tolist() == ["a", "b"] and taxels["cols"].tolist() == [3, 2]
        np.testing.assert_array_equal(taxels["values"][0], [11, 12, 13])


# --- the real BioTac SP set ------------------------------------------------------------------

@pytest.fixture(scope="module")
def real_file() -> Path:
    if not REAL_FILE.is_file():
        pytest.skip(f"real BioTac SP set not available: {REAL_FILE} is absent "
                    "(set TACTILE_DATA_REAL to the shared/real folder)")
    return REAL_FILE


def test_real_biotac_set(real_file: Path) -> None:
    start = time.perf_counter()
    episodes, report = read_table(real_file, BIOTAC)
    elapsed = time.perf_counter() - start
    with real_file.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(episodes) == len(rows) == 1276
    assert len({e.object for e in episodes}) == 41
    assert {e.object for e in episodes} == {r["object"] for r in rows}
    unstable = sum(r["slipped"] == "1" for r in rows)
    assert sum(e.label == "unstable" for e in episodes) == unstable
    assert sum(e.label == "stable" for e in episodes) == len(rows) - unstable
    assert lines(report) == [f"biotac-palmdown-grasps.csv: 1276 rows; pads ff 24, mf 24, th 24; "
                      f"labels {unstable} unstable, {len(rows) - unstable} stable, 0 none"]

    episode = next(e for e in episodes if e.episode_id == "biotac-palmdown-grasps-00042")
    assert episode is episodes[42]
    assert episode.object == rows[42]["object"]
    assert episode.label == ("unstable" if rows[42]["slipped"] == "1" else "stable")
    assert episode.meta == {"file": real_file.name, "row": 42,
                            "columns": {"object": rows[42]["object"], "slipped": rows[42]["slipped"]}}
    for e in (episodes[0], episode, episodes[-1]):
        taxels = e.stream("taxels")
        assert taxels["pad"].tolist() == ["ff", "mf", "th"]
        assert taxels["rows"].tolist() == [1, 1, 1] and taxels["cols"].tolist() == [24, 24, 24]
        row = rows[e.meta["row"]]
        for pad, values in zip(("ff", "mf", "th"), taxels["values"]):
            assert values.dtype == np.float32 and values.shape == (24,)
            np.testing.assert_array_equal(values, [float(row[f"{pad}_biotac_{k}"]) for k in range(1, 25)])
    assert len({h for e in episodes for h in e.inputs.values()}) == len({tuple(r.values()) for r in rows})
    assert elapsed < 5, f"reading the real set took {elapsed:.2f} s"
