"""Live recorders (CONTRACT §7): cameras through OpenCV, the WitMotion IMU and the displacement
sensor over serial ports, one trial at a time into the raw layout of CONTRACT §3, crash-safe.

    setup = TrialSetup(Path("session"), "trial_000", cameras=["0"], imu=Port("/dev/ttyUSB0", 115200))
    recorder = TrialRecorder(setup)
    recorder.start(); ...; recorder.stop()
"""

from tactile_data.recorders.console import record_trial
from tactile_data.recorders.trial import Port, RecordError, TrialRecorder, TrialSetup, parse_port

__all__ = ["Port", "RecordError", "TrialRecorder", "TrialSetup", "parse_port", "record_trial"]
