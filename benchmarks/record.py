"""Recorder timing with fake sources: the jitter of each source's time stamps, and how well the
sources agree on one shared event.

A WitMotion IMU and a displacement sensor on pseudo-terminals send 100 Hz samples and keep the
monotonic time at which each was written (the truth); a 1280x720 30 fps Motion JPEG file is the
camera, replayed in real time, so frame i's truth is when it fell due. One event is injected into
all three at a known time: a white frame, a vertical knock of the IMU and a jump of the opening
at the moment that frame is due. The recording is then read as ``convert`` reads it (the IMU's
cycles timed through ``imu.bin.times.csv``).

Jitter: the spread of (stamp - truth) over the samples, as its standard deviation and the 99th
percentile of |deviation from the median| (the median is the source's constant latency).
Alignment: the stamps of the event in the IMU and displacement streams against the white frame's.
Targets: alignment under one camera frame (33 ms), serial jitter under 5 ms.

    python benchmarks/record.py [--duration S] [--format raw|mcap]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import tactile_data as td  # noqa: E402
from recordtools import EVENT_MM, FakeDisplacement, FakeWitMotion, camera_video  # noqa: E402
from tactile_data.converters.witmotion import parse_imu_bin, read_times_csv  # noqa: E402
from tactile_data.recorders import Port, TrialRecorder, TrialSetup, record_trial  # noqa: E402
from tactile_data.recorders.camera import CameraSource  # noqa: E402

FPS = 30.0


def errors(stamps: np.ndarray, truth_ns: np.ndarray) -> np.ndarray:
    """stamp - truth (ns) for each stamp, paired with the nearest true time."""
    truth = np.sort(truth_ns)
    at = np.clip(np.searchsorted(truth, stamps), 1, len(truth) - 1)
    nearest = np.where(np.abs(stamps - truth[at - 1]) < np.abs(stamps - truth[at]), truth[at - 1], truth[at])
    return (stamps - nearest).astype(np.float64)


def spread(error_ns: np.ndarray) -> str:
    deviation = np.abs(error_ns - np.median(error_ns))
    return (f"latency {np.median(error_ns) / 1e6:6.2f} ms | jitter std {np.std(error_ns) / 1e6:5.2f} ms, "
            f"p99 {np.percentile(deviation, 99) / 1e6:5.2f} ms, max {deviation.max() / 1e6:5.2f} ms | "
            f"{len(error_ns)} samples")


def read_back(trial: Path, written: str) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """Frame stamps (``frame``, ``t_ns``), IMU samples and displacement (``t_ns``, ``mm``) as
    ``convert`` would time them."""
    if written == "mcap":
        episode = td.read_episode(trial / f"{trial.name}.mcap")
        opening = episode.stream("displacement")
        return (episode.stream("tactip_0"), episode.stream("imu"),
                pd.DataFrame({"t_ns": opening["t_ns"], "mm": opening["gripper_opening"] * 1000}))
    times = read_times_csv(trial / "imu.bin.times.csv")
    samples, _ = parse_imu_bin((trial / "imu.bin").read_bytes(), offset_times=times)
    return pd.read_csv(trial / "tactip_0.frames.csv"), samples, pd.read_csv(trial / "displacement.csv")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=6.0)
    parser.add_argument("--format", choices=["raw", "mcap"], default="raw", help="what the recorder writes")
    args = parser.parse_args()
    flash = int(FPS * args.duration / 2)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        video = camera_video(tmp / "camera.avi", int(FPS * (args.duration + 2)), fps=FPS, width=1280, height=720,
                            flash_at=flash)
        imu, displacement = FakeWitMotion(100.0), FakeDisplacement(100.0)
        imu.start(), displacement.start()
        recorder = TrialRecorder(TrialSetup(tmp / "session", "t", cameras=[str(video)], imu=Port(imu.port, 115200),
                                            configure_imu=False, displacement=Port(displacement.port, 9600),
                                            format=args.format))
        done = threading.Thread(target=record_trial, args=(recorder, args.duration))
        done.start()
        while not recorder.sources or (camera := recorder.sources[0]).replay_start_ns is None:
            time.sleep(0.001)
        assert isinstance(camera, CameraSource)
        event = camera.replay_start_ns + round(flash * 1e9 / FPS)
        imu.event_at = displacement.event_at = event
        done.join()
        imu.stop(), displacement.stop()
        clock, trial = recorder.clock, recorder.folder

        frames, samples, opening = read_back(trial, args.format)
        due = np.array([clock.at(camera.replay_start_ns + round(i * 1e9 / FPS)) for i in frames["frame"]])
        sent = {name: np.array([clock.at(t) for t in device.sent_ns], np.int64)
                for name, device in (("imu", imu), ("displacement", displacement))}
        print(f"recorded {args.duration:.0f} s ({args.format}): camera 1280x720 {FPS:.0f} fps (file replayed), "
              "IMU and displacement 100 Hz on pseudo-terminals")
        print(f"  tactip_0      {spread(frames['t_ns'].to_numpy() - due)}")
        imu_errors = errors(samples["t_ns"].to_numpy(), sent["imu"])
        print(f"  imu           {spread(imu_errors)} (target: jitter < 5 ms)")
        print(f"  displacement  {spread(errors(opening['t_ns'].to_numpy(), sent['displacement']))} (target: < 5 ms)")

        flash_ns = int(frames.loc[frames["frame"] == flash, "t_ns"].iloc[0])
        knock_ns = int(samples.loc[samples["linear_acceleration_z"].idxmax(), "t_ns"])
        jump_ns = int(opening.loc[(opening["mm"] - EVENT_MM).abs().idxmin(), "t_ns"])
        truth_ns = clock.at(event)
        offsets = ", ".join(f"{what} {(t - truth_ns) / 1e6:+.2f} ms" for what, t in
                            (("white frame", flash_ns), ("IMU knock", knock_ns), ("opening jump", jump_ns)))
        print(f"  shared event at {(truth_ns - recorder.started_ns) / 1e9:.2f} s: {offsets} from the truth")
        for name, t in (("imu", knock_ns), ("displacement", jump_ns)):
            error = abs(t - flash_ns) / 1e6
            print(f"  alignment {name:12} vs camera {error:6.2f} ms | ratio to one frame {error / (1e3 / FPS):4.2f} "
                  "(target < 1)")


if __name__ == "__main__":
    main()
