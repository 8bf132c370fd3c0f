"""stderr carries only our own lines, even when FFmpeg meets a broken video or libjpeg a damaged frame."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

from tactile_data.cli import main
from tactile_data.episode import Frame
from tactile_data.opencv import _without_libjpeg_warnings, cv2, imdecode
from tactile_data.synth.exo import synth_exo_session


def test_ffmpeg_and_opencv_stay_silent(tmp_path):
    raw = tmp_path / "raw"
    synth_exo_session(raw, episodes=2, seed=3, width=160, height=90, duration_s=2.0)
    video = raw / "trial_001" / "tactip_0.avi"
    data = bytearray(video.read_bytes())
    data[len(data) // 3 : len(data) // 3 + 4000] = bytes(4000)  # damage frames in the middle
    video.write_bytes(bytes(data))
    (raw / "trial_000" / "tactip_1.avi").write_bytes(b"RIFF\0\0\0\0AVI garbage")
    result = subprocess.run(
        [sys.executable, "-m", "tactile_data.cli", "convert", str(raw), str(tmp_path / "out"), "--quiet"],
        capture_output=True, text=True, check=False,
    )
    assert result.returncode == 1
    lines = result.stderr.splitlines()
    assert lines and all(line.startswith(("error: ", "warning: ", "failed trials: ")) for line in lines), lines
    assert any(line.startswith("error: trial_000/tactip_1.avi: cannot open the video") for line in lines)
    assert any(re.fullmatch(r"error: trial_001/tactip_0.avi: decodes [1-5]\d frames but its frame log lists 60", line)
               for line in lines), lines



def damage_a_frame(video: Path, k: int) -> None:
    """Puts an end-of-image marker in the middle of frame ``k``'s compressed data: libjpeg decodes
    the frame but prints "Corrupt JPEG data: premature end of data segment" to fd 2."""
    data = bytearray(video.read_bytes())
    start = -1
    for _ in range(k + 1):
        start = data.index(b"\xff\xd8", start + 1)
    scan = data.index(b"\xff\xda", start)
    middle = (scan + data.index(b"\xff\xd9", scan)) // 2
    data[middle : middle + 2] = b"\xff\xd9"
    video.write_bytes(bytes(data))


def test_libjpeg_warnings_stay_off_stderr(tmp_path, capfd):
    raw = tmp_path / "raw"
    synth_exo_session(raw, episodes=1, seed=3, width=64, height=36, duration_s=1.5)
    damage_a_frame(raw / "trial_000" / "tactip_0.avi", 5)
    assert main(["convert", str(raw), str(tmp_path / "out"), "--quiet", "--jobs", "1"]) == 0
    err = capfd.readouterr().err  # what reaches file descriptor 2, C libraries' writes included
    assert err and all(line.startswith("warning: ") for line in err.splitlines()), err


def test_a_corrupt_jpeg_decodes_quietly_and_other_lines_pass(capfd):
    image = cv2.GaussianBlur(np.random.default_rng(0).integers(0, 255, (48, 64), dtype=np.uint8), (9, 9), 3)
    jpeg = bytearray(cv2.imencode(".jpg", image)[1].tobytes())
    scan = jpeg.index(b"\xff\xda")
    jpeg[(scan + len(jpeg)) // 2 : (scan + len(jpeg)) // 2 + 2] = b"\xff\xd9"
    assert Frame(bytes(jpeg), "jpeg").to_numpy().shape == (48, 64)
    cv2.imdecode(np.frombuffer(bytes(jpeg), np.uint8), cv2.IMREAD_GRAYSCALE)  # as OpenCV alone does
    assert "Corrupt JPEG data" in capfd.readouterr().err
    assert imdecode(bytes(jpeg), cv2.IMREAD_GRAYSCALE) is not None
    with _without_libjpeg_warnings():  # what others write meanwhile comes out after the decode
        os.write(2, b"Premature end of JPEG file\nsomeone else's line\n")
    assert capfd.readouterr().err == "someone else's line\n"
