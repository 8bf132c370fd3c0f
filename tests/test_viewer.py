"""The Rerun browser, without a display: saved .rrd files read back with the pinned SDK's reader."""

from __future__ import annotations

import collections
import os
import shutil
import socket
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest
from rerun.chunk import RrdReader

import tactile_data as td
from tactile_data.cli import main
from tactile_data.features import pad_moments
from tactile_data.synth.barrett import synth_barrett_session
from tactile_data.synth.exo import synth_exo_session
from tactile_data.viewer import save, show
from tactile_data.viewer.record import TAXEL_SCALE
from torchtools import converted

EXPANDED, COLLAPSED = 3, 2  # rerun.blueprint.components.PanelState


def contents(path, store) -> tuple[collections.Counter, set[str], dict[str, dict]]:
    """Rows per entity over time, the static entities, and each entity's data columns."""
    rows: collections.Counter = collections.Counter()
    static, columns = set(), {}
    for chunk in RrdReader(path).stream(store=store):
        batch = chunk.to_record_batch().to_pydict()
        if chunk.is_static:
            static.add(chunk.entity_path)
        else:
            rows[chunk.entity_path] += chunk.num_rows
        columns.setdefault(chunk.entity_path, {}).update(batch)
    return rows, static, columns


def layout(path) -> tuple[list[str], dict[str, int]]:
    """The view origins of an .rrd's (first) blueprint, and its panels' states."""
    origins, panels = [], {}
    for chunk in RrdReader(path).stream(store=RrdReader(path).blueprints()[0]):
        batch = chunk.to_record_batch().to_pydict()
        origins += [origin for [origin] in batch.get("ViewBlueprint:space_origin", [])]
        panels.update({chunk.entity_path: state for [state] in batch.get("PanelBlueprint:state", [])})
    return origins, panels


def assert_every_series_has_a_view_and_its_own_colours(path, store) -> set[str]:
    """Every entity with scalars lies under some view's origin, each of its lines in a colour of
    its own; returns the series entities."""
    _, _, columns = contents(path, store)
    origins, _ = layout(path)
    series = {entity for entity, batch in columns.items() if "Scalars:scalars" in batch}
    for entity in series:
        assert any(entity == o or entity.startswith(o.rstrip("/") + "/") for o in origins), entity
        [colours] = columns[entity]["SeriesLines:colors"]
        [names] = columns[entity]["SeriesLines:names"]
        assert len(set(colours)) == len(colours) == len(names), entity
    return series


pytestmark = pytest.mark.xdist_group("test_viewer")  # one xdist worker: its module fixtures built once


@pytest.fixture(scope="module")
def exo(tmp_path_factory):
    return converted(tmp_path_factory.mktemp("exo"), synth_exo_session, 2, ("mcap", "parquet"), width=160,
                     duration_s=2.0)


def test_one_recording_per_episode_with_every_stream_phase_and_property(exo, tmp_path):
    out = tmp_path / "all.rrd"
    assert main(["view", str(exo), "--save", str(out), "--quiet"]) == 0
    reader = RrdReader(out)
    recordings = reader.recordings()
    episodes = [td.read_episode(p) for p in sorted((exo / "episodes").glob("*.mcap"))]
    assert [r.recording_id for r in recordings] == [e.episode_id for e in episodes]
    assert {r.application_id for r in recordings} == {"tactile-data-exo"} and reader.blueprints()
    for store, episode in zip(recordings, episodes):
        rows, static, columns = contents(out, store)
        for camera in ("tactip_0", "tactip_1"):
            assert rows[f"/{camera}/image"] == len(episode.stream(camera))
        imu = len(episode.stream("imu"))
        assert rows["/imu/linear_acceleration_mps2"] == rows["/imu/angular_velocity_radps"] == imu
        assert rows["/imu/orientation"] <= imu and rows["/displacement/gripper_opening_mm"] == imu
        spans = sorted(episode.phases.items(), key=lambda p: p[1][0])
        assert columns["/phases"]["StateChange:state"] == [[name] for name, _ in spans] + [["after"]]
        assert "/__properties/episode" in static
        properties = columns["/__properties/episode"]
        assert (properties["label"], properties["object"]) == ([[episode.label]], [[episode.object]])


def test_barrett_pads_are_heat_maps_of_their_grid_and_strains_are_series(tmp_path):
    root = converted(tmp_path, synth_barrett_session, 1, ("mcap", "parquet"))
    out = tmp_path / "b.rrd"
    assert main(["view", str(root / "dataset"), "--save", str(out), "--quiet"]) == 0
    (store,) = RrdReader(out).recordings()
    rows, static, columns = contents(out, store)
    episode = td.open_dataset(root).episode(store.recording_id)
    taxels = episode.stream("taxels")
    for pad, grid in taxels.groupby("pad"):
        assert rows[f"/taxels/{pad}"] == len(grid)
        (image_format,) = columns[f"/taxels/{pad}"]["DepthImage:format"]
        assert (image_format[0]["width"], image_format[0]["height"]) == (grid["cols"].iloc[0], grid["rows"].iloc[0])
    strains = [e for e in rows if e.startswith("/joints/effort/")]
    assert sorted(strains) == [f"/joints/effort/bh_j{i}2_joint" for i in (1, 2, 3)]
    first = np.frombuffer(bytes(columns[f"/taxels/{taxels['pad'].iloc[-1]}"]["DepthImage:buffer"][-1][0]), np.float32)
    assert first.size == taxels["rows"].iloc[-1] * taxels["cols"].iloc[-1]
    for pad, grid in taxels.groupby("pad"):  # moment features: 3 for a fingertip, m00 for the palm
        assert rows[f"/moments/{pad}"] == len(grid)
        last = np.asarray(columns[f"/moments/{pad}"]["Scalars:scalars"][-1])
        cells = np.asarray(grid["values"].iloc[-1], np.float64).reshape(grid["rows"].iloc[0], grid["cols"].iloc[0])
        expected = pad_moments(cells, 0 if pad == "palm" else 1)
        np.testing.assert_allclose(last, expected, rtol=1e-5)
    texts = [t for chunk in RrdReader(out).stream(store=store) if chunk.entity_path == "/episode"
             for [t] in chunk.to_record_batch().to_pydict().get("TextLog:text", [])]
    assert "hand closed: the moment features are taken here" in texts
    series = assert_every_series_has_a_view_and_its_own_colours(out, store)
    assert {e for e in series if e.startswith("/joints/position_rad/")}


def test_a_dataset_shows_its_ml_ready_frames(exo, tmp_path):
    out = tmp_path / "ds.rrd"
    assert main(["view", str(exo / "dataset"), "--save", str(out), "--episodes", "trial_000", "--quiet"]) == 0
    (store,) = RrdReader(out).recordings()
    rows, _, columns = contents(out, store)
    (image_format,) = columns["/tactip_0/image"]["Image:format"]
    assert (image_format[0]["width"], image_format[0]["height"]) == (256, 256)
    assert rows["/tactip_0/image"] == len(td.open_dataset(exo).episode("trial_000").stream("tactip_0"))


def test_without_a_display_the_viewer_is_not_spawned_but_explained(exo, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", str(exo), "--quiet"]) == 2
    assert capsys.readouterr().err == (f"error: {exo}: no display to open a viewer on (DISPLAY is not set): "
                                       "use --save FILE.rrd or --connect\n")


def test_filters_and_bad_paths_are_one_line_errors(exo, tmp_path, capsys):
    out = tmp_path / "one.rrd"
    assert main(["view", str(exo), "--save", str(out), "--episodes", "trial_001", "--quiet"]) == 0
    assert [r.recording_id for r in RrdReader(out).recordings()] == ["trial_001"]
    assert main(["view", str(exo), "--save", str(tmp_path / "x.rrd"), "--object", "no-such-object"]) == 2
    assert main(["view", str(exo), "--save", str(tmp_path / "missing" / "x.rrd")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"error: {exo}: no episode matches the selection",
                   f"error: {tmp_path / 'missing' / 'x.rrd'}: its folder {tmp_path / 'missing'} does not exist"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.rrd"]  # nothing left behind


def test_an_unreadable_episode_is_skipped_with_a_warning_and_exit_1(exo, tmp_path, capsys):
    copy = tmp_path / "out"
    shutil.copytree(exo, copy)
    damaged = copy / "episodes" / "trial_000.mcap"
    data = bytearray(damaged.read_bytes())
    data[len(data) // 2] ^= 0xFF  # a flipped bit in the middle: a CRC no longer matches
    damaged.write_bytes(bytes(data))
    (copy / "episodes" / "folder.mcap").mkdir()  # not a file at all
    out = tmp_path / "rest.rrd"
    assert main(["view", str(copy), "--save", str(out), "--quiet"]) == 1
    captured = capsys.readouterr()
    folder, damage = captured.err.splitlines()
    assert folder == f"warning: {copy / 'episodes' / 'folder.mcap'}: not a regular file (a folder); only regular " \
                     "files are read (skipped)"
    assert damage.startswith(f"warning: {damaged}: ") and damage.endswith("(skipped)")
    assert "2 unreadable, skipped" in captured.out
    assert [r.recording_id for r in RrdReader(out).recordings()] == ["trial_001"]
    assert main(["view", str(damaged), "--save", str(tmp_path / "none.rrd")]) == 2
    assert capsys.readouterr().err.splitlines()[-1] == f"error: {damaged}: no readable episode (1 skipped)"


def test_a_pad_that_changes_its_grid_is_drawn_in_each_and_names_stay_one_entity(tmp_path):
    t0 = 1_700_000_000_000_000_000
    taxels = pd.DataFrame({"t_ns": [t0, t0 + 10_000_000, t0, t0 + 10_000_000], "pad": ["palm pad"] * 2 + ["f1"] * 2,
                           "rows": np.int16([2, 3, 1, 1]), "cols": np.int16([3, 2, 2, 2]),
                           "values": [np.arange(6, dtype=np.float32)] * 2 + [np.ones(2, np.float32)] * 2})
    episode = td.Episode(episode_id="e", source="barrett", sources={"taxels": taxels.sort_values("t_ns")})
    out = tmp_path / "e.rrd"
    save([episode], out)
    (store,) = RrdReader(out).recordings()
    rows, _, columns = contents(out, store)
    palm = "/taxels/palm\\ pad"
    assert rows[palm] == 2 and rows["/taxels/f1"] == 2  # one entity, the space escaped
    formats = [f for chunk in RrdReader(out).stream(store=store) if chunk.entity_path == palm and not chunk.is_static
               for [f] in chunk.to_record_batch().to_pydict().get("DepthImage:format", [])]
    assert [(f["height"], f["width"]) for f in formats] == [(2, 3), (3, 2)]  # each sample in its own grid
    assert "/moments/palm\\ pad" not in rows and rows["/moments/f1"] == 2  # moments only of one grid


def test_every_imu_series_has_a_view_and_the_episode_list_is_open(exo, tmp_path):
    out = tmp_path / "one.rrd"
    assert main(["view", str(exo), "--save", str(out), "--episodes", "trial_000", "--quiet"]) == 0
    (store,) = RrdReader(out).recordings()
    series = assert_every_series_has_a_view_and_its_own_colours(out, store)
    assert {"/imu/angle_deg", "/imu/magnetic_counts", "/imu/temperature_c", "/imu/quaternion"} <= series
    _, panels = layout(out)
    assert panels["/blueprint_panel"] == EXPANDED and panels["/selection_panel"] == COLLAPSED  # the recordings


def test_pads_share_one_scale_with_a_legend(tmp_path):
    t = 1_700_000_000_000_000_000 + np.arange(3, dtype=np.int64) * 10_000_000
    def pad(name: str, peak: float) -> pd.DataFrame:
        return pd.DataFrame({"t_ns": t, "pad": name, "rows": np.int16(2), "cols": np.int16(2),
                             "values": [np.full(4, peak * i / 2, np.float32) for i in range(3)]})
    taxels = pd.concat([pad("palm", 1.0), pad("f1_distal", 50.0)]).sort_values("t_ns", kind="stable")
    out = tmp_path / "pads.rrd"
    save([td.Episode(episode_id="e", source="robotiq", sources={"taxels": taxels})], out)
    (store,) = RrdReader(out).recordings()
    _, static, columns = contents(out, store)
    ranges = {e: columns[e]["DepthImage:depth_range"] for e in ("/taxels/palm", "/taxels/f1_distal",
                                                                 f"/{TAXEL_SCALE}/bar")}
    assert all(r == [[[0.0, 50.0]]] for r in ranges.values()), ranges  # the idle palm is not drawn hot
    assert columns[f"/{TAXEL_SCALE}/values"]["Points2D:labels"] == [["0", "25", "50"]]
    assert f"/{TAXEL_SCALE}" in layout(out)[0]
    assert_every_series_has_a_view_and_its_own_colours(out, store)


def view(*args: str, timeout: float = 60) -> tuple[subprocess.CompletedProcess[str], float]:
    """``tactile-data view ARGS`` in a process of its own, and how long it took."""
    start = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "tactile_data.cli", "view", *args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "RERUN_ANALYTICS": "off"}, check=False)
    return done, time.monotonic() - start


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def listening(port: int) -> bool:
    with socket.socket() as sock:
        return sock.connect_ex(("127.0.0.1", port)) == 0


def test_connect_without_a_viewer_is_one_line_at_once(exo):
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    start = time.monotonic()
    with pytest.raises(ValueError, match="no Rerun viewer is listening"):
        show(iter(()), connect=url)
    assert time.monotonic() - start < 2  # the SDK alone retries for 13 s, logging as it goes
    done, _ = view(str(exo), "--connect", url, "--quiet")  # Rerun's Rust log lines would go to fd 2
    assert done.returncode == 2
    assert done.stderr.splitlines() == [f"error: {exo}: --connect {url}: no Rerun viewer is listening at "
                                        f"{url.split('/')[2]} (Connection refused; start one with: rerun)"]


def test_connect_reaches_a_listening_viewer(exo, capfd):
    port = free_port()
    server = subprocess.Popen([sys.executable, "-m", "rerun", "--serve-grpc", "--port", str(port)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env={**os.environ, "RERUN_ANALYTICS": "off"})
    try:
        deadline = time.monotonic() + 30
        while not listening(port) and time.monotonic() < deadline:
            time.sleep(0.05)
        code = main(["view", str(exo), "--connect", f"rerun+http://127.0.0.1:{port}/proxy", "--episodes",
                     "trial_000", "--quiet"])
    finally:
        server.terminate()
        server.wait(10)
    captured = capfd.readouterr()
    assert (code, captured.err, captured.out) == (0, "", "1 episode(s) sent to the viewer\n")


def test_save_writes_only_rrd_files(exo, tmp_path, capsys):
    assert main(["view", str(exo), "--save", str(tmp_path / "x.txt"), "--quiet"]) == 2
    assert capsys.readouterr().err == (f"error: {tmp_path / 'x.txt'}: not an .rrd name (--save writes a Rerun "
                                       "recording file, FILE.rrd)\n")
    assert not list(tmp_path.iterdir())
