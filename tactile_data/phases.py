"""Automatic grasp phase segmentation: approach / grasp / lift.

- *grasp* starts at the onset of closing: the hand's aperture leaves its open value (the
  exoskeleton's displacement sensor; a robot hand's finger joints). Without an aperture signal:
  the onset of contact (tactile frames changing, taxel pressure rising).
- *lift* starts at the onset of upward motion in the IMU (vertical specific force, in the world
  frame when the IMU gives its orientation). Without an IMU: when the finger load (a robot
  hand's strain gauges) leaves its level of the hold, as the object's weight passes from the
  table to the hand. Without either: when the closing has stopped, plus :data:`SETTLE_S`.
- *approach* runs from the start of the recording to the grasp onset, *lift* to its end.

Onsets are found where a smoothed signal first leaves its resting level by a margin set by its
own noise, walked back to where the departure began.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from tactile_data.episode import PHASES
from tactile_data.units import STANDARD_GRAVITY

__all__ = ["SETTLE_S", "FrameChange", "Signals", "closed_at", "segment_phases"]

SETTLE_S = 0.8  # closing stopped -> lift onset without an IMU: a typical hold before lifting
SMOOTH_S = 0.05  # detection smoothing of the opening
FINE_S = 0.03  # light smoothing for walking an onset back
REST_NS = 300_000_000  # the resting stretch that sets a signal's level and noise
NOISE_SIGMAS = 5.0
LIFT_MIN_ACCEL = 0.3  # m/s^2 of upward specific force that count as a lift
HOLD_REST_NS = 150_000_000  # the start of the hold that sets the finger load's level
HOLD_BACK_SIGMAS = 3.0  # the walk back to a finger load onset stops this near the (short) hold's level


class FrameChange:
    """Accumulates the tactile frame change signal: mean |frame - first frame| on a coarse grid."""

    STEP = 4

    def __init__(self) -> None:
        self.t: list[int] = []
        self.values: list[float] = []
        self._reference: np.ndarray | None = None

    def add(self, t_ns: int, pixels: np.ndarray) -> None:
        """Adds one ML-ready (grayscale, square) frame."""
        small = pixels[:: self.STEP, :: self.STEP].astype(np.float32)
        if self._reference is None:
            self._reference = small
        self.t.append(int(t_ns))
        self.values.append(float(np.abs(small - self._reference).mean()))

    def signal(self) -> tuple[np.ndarray, np.ndarray] | None:
        return (np.array(self.t, np.int64), np.array(self.values)) if self.t else None


@dataclass
class Signals:
    """What segmentation may use; any part may be missing."""

    start_ns: int
    end_ns: int
    aperture: tuple[np.ndarray, np.ndarray] | None = None  # (t_ns, value that falls as the hand closes)
    imu: pd.DataFrame | None = None  # the imu table columns
    contact: tuple[np.ndarray, np.ndarray] | None = None  # (t_ns, value that rises with contact)
    load: tuple[np.ndarray, np.ndarray] | None = None  # (t_ns, finger load: changes as the hand takes the weight)


def _smooth(t: np.ndarray, x: np.ndarray, window_s: float = SMOOTH_S) -> np.ndarray:
    """Centred moving average over ``window_s`` (in samples at the signal's median rate)."""
    if len(t) < 3:
        return x.astype(float)
    dt = float(np.median(np.diff(t))) / 1e9 or 1e-3
    n = max(1, int(round(window_s / dt)) | 1)
    padded = np.pad(x.astype(float), n // 2, mode="edge")
    return np.convolve(padded, np.ones(n) / n, mode="valid")


def _departure(t: np.ndarray, x: np.ndarray, rest: np.ndarray, direction: float, *, window_s: float,
               min_margin: float, from_index: int = 0, back_sigmas: float = 1.0) -> int | None:
    """Index where a signal leaves its rest level for good.

    Found on a smoothing over ``window_s`` (robust to noise), where ``direction * x`` first exceeds
    rest by a noise margin; then walked back on a light smoothing (which shifts the onset less)
    to its last sample within ``back_sigmas`` noise levels of rest (more where a short rest
    leaves its level uncertain). ``rest`` masks the resting samples.
    """
    coarse, fine = _smooth(t, x, window_s), _smooth(t, x, FINE_S)
    y = direction * (coarse - float(np.median(coarse[rest])))
    margin = max(NOISE_SIGMAS * float(np.std(coarse[rest])), min_margin)
    above = np.flatnonzero(y[from_index:] > margin)
    if not above.size:
        return None
    i = from_index + int(above[0])
    y_fine = direction * (fine - float(np.median(fine[rest])))
    noise_fine = float(np.std(fine[rest]))
    while i > from_index and y_fine[i - 1] > back_sigmas * noise_fine:
        i -= 1
    return i


def _rest(t: np.ndarray, since_ns: int, until_ns: int) -> np.ndarray:
    """Mask of the samples in [since, until]; the first tenth of the signal if that is too few."""
    mask = (t >= since_ns) & (t <= until_ns)
    if mask.sum() < 3:
        mask = np.zeros(len(t), bool)
        mask[: max(3, len(t) // 10)] = True
    return mask


def _rate(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """dx/dt per second; repeated time stamps give inf/NaN there, not a warning."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.gradient(x, t / 1e9)


def closing(aperture: tuple[np.ndarray, np.ndarray]) -> tuple[int, int] | None:
    """Returns (onset, stop) of the closing from an aperture signal, ``None`` if it never closes."""
    t, raw = np.asarray(aperture[0], np.int64), np.asarray(aperture[1], float)
    if len(t) < 5:
        return None
    d = _smooth(t, raw)
    amplitude = float(d[: max(3, len(d) // 20)].mean() - d.min())
    rest = _rest(t, t[0], t[0] + REST_NS)
    onset = _departure(t, raw, rest, -1.0, window_s=SMOOTH_S, min_margin=0.005 * amplitude)
    if onset is None or amplitude <= 0:
        return None
    # The closing has stopped when its speed falls to 5 % of the fastest so far: a later snap
    # (the object slipping out) must not count as the closing.
    speed = -_rate(d, t)[onset:]
    fastest = np.maximum.accumulate(speed)
    moving = fastest > NOISE_SIGMAS * float(np.std(_rate(d, t)[rest]))
    stopped = np.flatnonzero(moving & (speed < 0.05 * fastest))
    stop = onset + int(stopped[0]) if stopped.size else len(t) - 1
    return int(t[onset]), int(t[stop])


def vertical_specific_force(imu: pd.DataFrame) -> np.ndarray:
    """Upward specific force minus g: world frame when orientation is known, else |a| - g."""
    accel = imu[[f"linear_acceleration_{a}" for a in "xyz"]].to_numpy(float)
    quat = imu[[f"orientation_{a}" for a in "xyzw"]].to_numpy(float)
    norm = np.linalg.norm(accel, axis=1) - STANDARD_GRAVITY
    x, y, z, w = quat.T
    # third row of the rotation matrix body -> world: the world z component of a body vector
    world_z = (
        2 * (x * z - w * y) * accel[:, 0] + 2 * (y * z + w * x) * accel[:, 1] + (1 - 2 * (x * x + y * y)) * accel[:, 2]
    ) - STANDARD_GRAVITY
    return np.where(np.isnan(world_z), norm, world_z)


def lift_onset(imu: pd.DataFrame, after_ns: int) -> int | None:
    """Returns the onset of upward motion after ``after_ns``, ``None`` if there is none."""
    imu = imu.dropna(subset=[f"linear_acceleration_{a}" for a in "xyz"])
    t = imu["t_ns"].to_numpy(np.int64)
    if len(t) < 10:
        return None
    start = int(np.searchsorted(t, after_ns))
    rest = _rest(t, after_ns - REST_NS, after_ns)
    i = _departure(t, vertical_specific_force(imu), rest, 1.0, window_s=0.1, min_margin=LIFT_MIN_ACCEL,
                   from_index=start)
    return None if i is None else int(t[i])


def contact(signal: tuple[np.ndarray, np.ndarray]) -> tuple[int, int] | None:
    """Returns (onset, settled) of contact from a signal that rises with it."""
    t, raw = np.asarray(signal[0], np.int64), np.asarray(signal[1], float)
    if len(t) < 5:
        return None
    onset = _departure(t, raw, _rest(t, t[0], t[0] + REST_NS), 1.0, window_s=0.1, min_margin=0.05 * float(np.ptp(raw)))
    if onset is None:
        return None
    c = _smooth(t, raw, 0.1)
    rise = _rate(c, t)
    peak = onset + int(np.argmax(rise[onset:]))
    flat = np.flatnonzero(rise[peak:] < 0.1 * rise[peak])
    settled = peak + int(flat[0]) if flat.size else len(t) - 1
    return int(t[onset]), int(t[settled])


def load_onset(load: tuple[np.ndarray, np.ndarray], after_ns: int) -> int | None:
    """Returns when the finger load leaves, either way, the level it holds from ``after_ns``
    (the hand closed) for :data:`HOLD_REST_NS`; ``None`` if it never does or the hold is
    shorter. The margin is set by the unsmoothed noise of that stretch: a short rest
    underestimates the noise of a smoothing."""
    t, x = np.asarray(load[0], np.int64), np.asarray(load[1], float)
    rest = (t >= after_ns) & (t <= after_ns + HOLD_REST_NS)
    if rest.sum() < 3:
        return None
    start, margin = int(np.searchsorted(t, after_ns)), NOISE_SIGMAS * float(np.std(x[rest]))
    found = [i for direction in (1.0, -1.0)
             if (i := _departure(t, x, rest, direction, window_s=SMOOTH_S, min_margin=margin, from_index=start,
                                 back_sigmas=HOLD_BACK_SIGMAS)) is not None]
    return int(t[min(found)]) if found else None


def closed_at(signals: Signals) -> int | None:
    """The moment the hand is closed: the fingers have stopped (aperture) and the pressure has
    settled (contact), whichever comes later, but no later than the lift onset the settle time
    assumes (fingers stopped + :data:`SETTLE_S`); either signal alone when only one shows it.

    The squeeze after the fingers meet the object barely moves the joints, so the aperture alone
    says "stopped" while the grip is still building.
    """
    stopped = closing(signals.aperture) if signals.aperture is not None else None
    settled = contact(signals.contact) if signals.contact is not None else None
    if stopped is None:
        return None if settled is None else settled[1]
    if settled is None:
        return stopped[1]
    return min(max(stopped[1], settled[1]), stopped[1] + int(SETTLE_S * 1e9))


def _lift(signals: Signals, stopped: int) -> tuple[int, str | None]:
    """The lift onset after the closing stopped, and a note on how it was found (``None``: the IMU)."""
    if signals.imu is not None and len(signals.imu) and (lift := lift_onset(signals.imu, stopped)) is not None:
        return lift, None
    closed = closed_at(signals)
    if signals.load is not None and closed is not None and (lift := load_onset(signals.load, closed)) is not None:
        return lift, "phases: no IMU; lift onset from the finger load (strain gauges)"
    return (min(stopped + int(SETTLE_S * 1e9), signals.end_ns),
            f"phases: no lift in the IMU{'' if signals.load is None else ' or the finger load'}; "
            f"lift onset = closing stopped + {SETTLE_S} s")


def segment_phases(signals: Signals) -> tuple[dict[str, tuple[int, int]], list[str]]:
    """Returns the phases (empty when they cannot be found) and notes on how they were found."""
    notes: list[str] = []
    grasp = closing(signals.aperture) if signals.aperture is not None else None
    if grasp is None and signals.contact is not None:
        grasp = contact(signals.contact)
        if grasp is not None:
            notes.append("phases: no closing in the aperture (displacement or joints); grasp onset from tactile contact")
    if grasp is None:
        return {}, ["phases: neither the aperture nor the tactile signal shows the grasp; no phases"]
    onset, stopped = grasp
    lift, how = _lift(signals, stopped)
    notes += [how] if how else []
    bounds = [signals.start_ns, onset, max(onset, lift), signals.end_ns]
    return {p: (bounds[i], bounds[i + 1]) for i, p in enumerate(PHASES)}, notes
