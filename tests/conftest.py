"""Shared fixtures: small episodes built in memory, and the real recordings folder."""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from hypothesis import settings

from tactile_data.episode import Episode, Frame, Note
from tactile_data.opencv import cv2

# Property tests draw 25 examples each in `make test` (those that set their own number keep it: fewer, for costly
# examples); HYPOTHESIS_PROFILE=thorough draws 500.
settings.register_profile("suite", max_examples=25, deadline=None)
settings.register_profile("thorough", max_examples=500, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "suite"))
if os.environ.get("PYTEST_XDIST_WORKER"):  # a worker per core: torch's thread pools would fight
    os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("RERUN_ANALYTICS", "off")  # rerun-sdk writes no analytics config under ~/.config

T0 = 1_700_000_000_000_000_000
IMU_COLUMNS = (
    [f"orientation_{a}" for a in "xyzw"]
    + [f"angular_velocity_{a}" for a in "xyz"]
    + [f"linear_acceleration_{a}" for a in "xyz"]
    + [f"angle_{a}_deg" for a in "xyz"]
    + [f"magnetic_{a}" for a in "xyz"]
    + ["temperature_c"]
)


@pytest.hookimpl(trylast=True)  # after pytest-randomly's shuffle
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The ``long`` tests first: xdist hands out tests in this order, and the others fill the other worker."""
    items.sort(key=lambda item: item.get_closest_marker("long") is None)


@pytest.fixture(autouse=True)
def private_cache(tmp_path, monkeypatch):
    """Every test builds its own frame and feature cache (tactile_data.torch)."""
    monkeypatch.setenv("TACTILE_DATA_CACHE", str(tmp_path / "cache"))


def real_folder(name: str) -> Path:
    """Returns ``../shared/real/<name>`` (or ``$TACTILE_DATA_REAL/<name>``); skips when absent."""
    root = Path(os.environ.get("TACTILE_DATA_REAL", Path(__file__).parents[1] / ".." / "shared" / "real"))
    folder = root / name
    if not folder.is_dir():
        pytest.skip(f"real recordings not available: {folder} is absent")
    return folder


def built_once(factory: pytest.TempPathFactory, name: str, build: Callable[[Path], dict[str, Any]]
               ) -> tuple[Path, dict[str, Any]]:
    """``build(folder)`` run once per test run, whichever xdist worker asks first (the others wait for it):
    the folder and the JSON record that ``build`` returned. Tests only read them."""
    base = factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # the run's folder, above the workers'
    folder, record = root / name, root / f"{name}.json"
    with (root / f"{name}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not record.exists():
            record.write_text(json.dumps(build(folder)))
    return folder, json.loads(record.read_text())


BIOTAC_OPTIONS = ["--source", "taxel-csv", "--label-column", "slipped", "--unstable-when", "1", "--object-column",
                  "object", "--pad", "ff=ff_biotac_", "--pad", "mf=mf_biotac_", "--pad", "th=th_biotac_"]


@pytest.fixture(scope="session")
def biotac(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The real BioTac SP set converted (Parquet) as CONTRACT shows it, then converted again: the output folder
    and each run's exit code and stdout. Converted once for every test that reads it."""
    csv_path = real_folder("bts3") / "biotac-palmdown-grasps.csv"

    def build(folder: Path) -> dict[str, Any]:
        from tactile_data.cli import main

        runs = []
        for _ in range(2):
            with contextlib.redirect_stdout(io.StringIO()) as printed:
                code = main(["convert", str(csv_path), str(folder), *BIOTAC_OPTIONS, "--quiet", "--format", "parquet"])
            runs.append({"code": code, "stdout": printed.getvalue()})
        return {"runs": runs}

    return built_once(tmp_path_factory, "biotac", build)


@pytest.fixture(scope="session")
def exo_session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A raw exoskeleton session of two small trials (64x36, 2 s), made once per worker; tests
    that change it copy it first."""
    from tactile_data.synth.exo import synth_exo_session

    raw = tmp_path_factory.mktemp("exo") / "raw"
    synth_exo_session(raw, episodes=2, seed=1, width=64, height=36, duration_s=2.0)
    return raw


@pytest.fixture(scope="session")
def exo_output(exo_session: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The convert output of :func:`exo_session`; tests that change it copy it first."""
    from tactile_data.convert import convert

    out = tmp_path_factory.mktemp("exo") / "out"
    assert convert(exo_session, out).failed == []
    return out


def lines(report: Iterable[Note]) -> list[str]:
    """A report as the CLI prints it: each note's text, with its kind unless it is info."""
    return [str(note) for note in report]


def imu_frame(n: int = 50, rate_hz: float = 100.0, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    df = pd.DataFrame(rng.normal(size=(n, len(IMU_COLUMNS))), columns=IMU_COLUMNS)
    df.insert(0, "t_ns", T0 + (np.arange(n) * 1e9 / rate_hz).astype(np.int64))
    df.loc[3, [f"orientation_{a}" for a in "xyzw"]] = np.nan  # a cycle whose quaternion was lost
    df.loc[7, ["magnetic_x", "magnetic_y", "magnetic_z", "temperature_c"]] = np.nan
    df.loc[12, "angular_velocity_y"] = np.nan  # one axis missing (a text export's None)
    df.loc[10, "t_ns"] = df.loc[9, "t_ns"]  # two samples with one stamp
    return df


def jpeg_frames(n: int, stream_offset_ns: int = 0, size: tuple[int, int] = (120, 160)) -> pd.DataFrame:
    rng = np.random.default_rng(n)
    base = cv2.GaussianBlur(rng.integers(0, 255, (*size, 3), dtype=np.uint8), (9, 9), 3)
    images = []
    for i in range(n):
        image = np.roll(base, i, axis=1)
        images.append(Frame(cv2.imencode(".jpg", image)[1].tobytes(), "jpeg"))
    index = np.arange(n, dtype=np.int32) + (np.arange(n) >= 2)  # frame 2 did not decode
    t = T0 + stream_offset_ns + (index * 1e9 / 30).astype(np.int64)
    return pd.DataFrame({"t_ns": t, "frame": index, "image": images})


@pytest.fixture
def episode() -> Episode:
    """An exoskeleton-like episode with every stream kind of the foundation."""
    displacement = pd.DataFrame({
        "t_ns": T0 + np.arange(40, dtype=np.int64) * 12_500_000,
        "gripper_opening": np.linspace(0.085, 0.052, 40),
    })
    return Episode(
        episode_id="trial_042",
        source="exo",
        object="mug",
        label="unstable",
        meta={"object": "mug", "operator": "ana", "grasp": {"x": 10, "y": 12, "angle_deg": 30.0}, "prototype": 2},
        phases={"approach": (T0, T0 + 100_000_000), "grasp": (T0 + 100_000_000, T0 + 300_000_000),
                "lift": (T0 + 300_000_000, T0 + 490_000_000)},
        phases_method="manual",
        inputs={"tactip_0.avi": "ab" * 32, "imu.bin": "cd" * 32},
        report=[Note("imu.bin: 50 packets"), Note("imu.bin: 2 samples sorted", "repair")],
        converter_version="0.1.0",
        sources={"tactip_0": jpeg_frames(12), "tactip_1": jpeg_frames(6, 5_000_000), "imu": imu_frame(),
                 "displacement": displacement},
    )
