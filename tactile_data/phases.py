"""Grasp phases: approach / grasp / lift, segmented automatically or given (partly) by hand.

- *grasp* starts at the onset of closing: the hand's aperture leaves its open value (the
  exoskeleton's displacement sensor; a robot hand's finger joints). Without an aperture signal:
  the onset of contact (tactile frames changing, taxel pressure rising).
- *lift* starts at the onset of upward motion in the IMU (vertical specific force, in the world
  frame when the IMU gives its orientation). Without an IMU: when the finger load (a robot
  hand's strain gauges) leaves its level of the hold, as the object's weight passes from the
  table to the hand. Without either: when the closing has stopped, plus :data:`SETTLE_S`.
- *approach* runs from the start of the recording to the grasp onset, *lift* to its end.

Signals are cleaned first (:func:`clean_signals`), each change a reported repair. Onsets are
found where a smoothed signal first leaves its resting level by a margin set by its own noise
(and, for the closing, by its amplitude), walked back to where the departure began.
:func:`resolve_phases` is where manual phases win over segmentation.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from itertools import groupby

import numpy as np
import pandas as pd

from tactile_data.episode import PHASES, Note
from tactile_data.stamps import MAX_JUMP_NS, jump_outliers
from tactile_data.units import STANDARD_GRAVITY

__all__ = ["SETTLE_S", "FrameChange", "Signals", "check_manual", "clean_signals", "closed_at", "merge_phases",
           "needs_segmentation", "resolve_phases", "segment_phases"]

Series = tuple[np.ndarray, np.ndarray]
Bounds = tuple[int, int]

SETTLE_S = 0.8  # closing stopped -> lift onset without an IMU: a typical hold before lifting
SMOOTH_S = 0.05  # detection smoothing of the opening
FINE_S = 0.03  # light smoothing for walking an onset back
REST_NS = 300_000_000  # the resting stretch that sets a signal's level and noise
NOISE_SIGMAS = 5.0
CLOSING_FRACTION = 0.02  # of the closing's amplitude: the least departure that counts as closing
LIFT_MIN_ACCEL = 0.1  # m/s^2 of upward specific force: the least that counts as a lift
HOLD_REST_NS = 150_000_000  # the start of the hold that sets the finger load's level
HOLD_BACK_SIGMAS = 3.0  # the walk back to a finger load onset stops this near the (short) hold's level
SIGNAL_NAMES = {"aperture": "aperture (displacement or finger joints)", "imu": "imu",
                "contact": "contact (tactile frames or taxels)", "load": "finger load (strain gauges)"}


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

    def started_at(self, start_time_ns: int | None) -> Signals:
        """These signals with the recording starting at ``start_time_ns`` (trial.json's) when
        that is before the first sample."""
        if start_time_ns is None or start_time_ns >= self.start_ns:
            return self
        return replace(self, start_ns=start_time_ns)


def _repair(signal: str, count: int, what: str) -> list[Note]:
    """A repair note on a segmentation signal, none when ``count`` is 0."""
    return [Note(f"phases: {SIGNAL_NAMES[signal]}: {count} {what}", "repair")] if count else []


def _stamp_order(signal: str, t: np.ndarray, max_jump_ns: int) -> tuple[np.ndarray, list[Note]]:
    """Indices of the samples to keep, in time order: stamps far from both neighbours dropped
    (in recording order, where a late stamp is still among its neighbours), then sorted."""
    keep = np.flatnonzero(~jump_outliers(t, max_jump_ns))
    notes = _repair(signal, len(t) - len(keep), f"time stamp(s) more than {max_jump_ns / 1e9:g} s from both "
                                                 "neighbours dropped")
    if np.any(np.diff(t[keep]) < 0):
        keep = keep[np.argsort(t[keep], kind="stable")]
        notes.append(Note(f"phases: {SIGNAL_NAMES[signal]}: time stamps were not in order; sorted", "repair"))
    return keep, notes


def _merged_note(signal: str, counts: np.ndarray) -> list[Note]:
    """The repair note on merging samples that share a stamp (``counts``: samples per stamp)."""
    repeated = counts[counts > 1]
    what = f"repeated time stamp(s) ({int(repeated.sum())} samples) merged into their mean"
    return _repair(signal, len(repeated), what)


def _clean_series(signal: str, series: Series, max_jump_ns: int) -> tuple[Series, list[Note]]:
    """A (t_ns, value) signal without non-finite values, stamp outliers or repeated stamps (their
    samples' mean), sorted."""
    t, x = np.asarray(series[0], np.int64), np.asarray(series[1], float)
    finite = np.isfinite(x)
    notes = _repair(signal, int((~finite).sum()), "non-finite value(s) dropped")
    order, stamp_notes = _stamp_order(signal, t[finite], max_jump_ns)
    t, x = t[finite][order], x[finite][order]
    stamps, first, counts = np.unique(t, return_index=True, return_counts=True)
    if len(stamps) < len(t):
        x = np.add.reduceat(x, first) / counts
    return (stamps, x), notes + stamp_notes + _merged_note(signal, counts)


def _clean_imu(imu: pd.DataFrame, max_jump_ns: int) -> tuple[pd.DataFrame, list[Note]]:
    """The imu table without infinite values (absent, NaN, as lost packets are), stamp outliers or
    repeated stamps (one row of their columns' means), sorted."""
    values = imu.select_dtypes(np.floating)
    infinite = np.isinf(values.to_numpy())
    notes = _repair("imu", int(infinite.sum()), "infinite value(s) dropped")
    if infinite.any():
        imu = imu.assign(**values.mask(infinite))
    order, stamp_notes = _stamp_order("imu", imu["t_ns"].to_numpy(np.int64), max_jump_ns)
    imu = imu.iloc[order]
    counts = imu["t_ns"].value_counts().to_numpy()
    if (counts > 1).any():
        imu = imu.groupby("t_ns", as_index=False, sort=True).mean(numeric_only=True)
    return imu, notes + stamp_notes + _merged_note("imu", counts)


def clean_signals(signals: Signals, max_jump_ns: int = MAX_JUMP_NS) -> tuple[Signals, list[Note]]:
    """Returns the signals ready for segmentation, and a repair note per change.

    Per signal, in this order: non-finite values dropped (the imu's infinite ones become absent,
    NaN); stamps more than ``max_jump_ns`` from both neighbours dropped (see
    :func:`tactile_data.stamps.jump_outliers`); samples sorted by time; samples sharing one stamp
    merged into their mean. Notes read ``phases: <signal>: <count> <what> (repair)``.
    """
    notes: list[Note] = []

    def cleaned(name: str, series: Series | None) -> Series | None:
        if series is None:
            return None
        series, changes = _clean_series(name, series, max_jump_ns)
        notes.extend(changes)
        return series

    aperture = cleaned("aperture", signals.aperture)
    contact = cleaned("contact", signals.contact)
    load = cleaned("load", signals.load)
    imu = signals.imu
    if imu is not None:
        imu, changes = _clean_imu(imu, max_jump_ns)
        notes += changes
    return replace(signals, aperture=aperture, contact=contact, load=load, imu=imu), notes


def _window(t: np.ndarray, window_s: float) -> int:
    """An odd sample count spanning ``window_s`` at the signal's median rate (1 below 3 samples)."""
    if len(t) < 3:
        return 1
    dt = float(np.median(np.diff(t))) / 1e9 or 1e-3
    return max(1, int(round(window_s / dt)) | 1)


def _smooth(t: np.ndarray, x: np.ndarray, window_s: float = SMOOTH_S) -> np.ndarray:
    """Centred moving average over ``window_s`` (in samples at the signal's median rate)."""
    n = _window(t, window_s)
    padded = np.pad(x.astype(float), n // 2, mode="edge")
    return np.convolve(padded, np.ones(n) / n, mode="valid")


def _deviation(t: np.ndarray, x: np.ndarray, rest: np.ndarray, window_s: float) -> tuple[np.ndarray, float]:
    """A smoothing over ``window_s`` minus its rest level, and its noise at rest: its own spread
    there, but no less than the raw spread over the square root of the window (over a short rest,
    neighbouring smoothed samples share their noise, so their spread underestimates it)."""
    smooth = _smooth(t, x, window_s)
    noise = max(float(np.std(smooth[rest])), float(np.std(x[rest])) / np.sqrt(_window(t, window_s)))
    return smooth - float(np.median(smooth[rest])), noise


def _departure(t: np.ndarray, x: np.ndarray, rest: np.ndarray, direction: float, *, window_s: float,
               min_margin: float, from_index: int = 0, back_sigmas: float = 1.0) -> int | None:
    """Index where a signal leaves its rest level for good.

    Found on a smoothing over ``window_s`` (robust to noise), where ``direction * x`` first exceeds
    rest by :data:`NOISE_SIGMAS` noise levels, and by ``min_margin`` at least; then walked back on
    a light smoothing (which shifts the onset less) to its last sample within ``back_sigmas``
    noise levels of rest (more where a short rest leaves its level uncertain). ``rest`` masks the
    resting samples.
    """
    coarse, noise = _deviation(t, x, rest, window_s)
    above = np.flatnonzero(direction * coarse[from_index:] > max(NOISE_SIGMAS * noise, min_margin))
    if not above.size:
        return None
    i = from_index + int(above[0])
    fine, noise_fine = _deviation(t, x, rest, FINE_S)
    while i > from_index and direction * fine[i - 1] > back_sigmas * noise_fine:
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
    """dx/dt per second (stamps strictly increasing, as :func:`clean_signals` leaves them)."""
    return np.gradient(x, t / 1e9)


def closing(aperture: tuple[np.ndarray, np.ndarray]) -> tuple[int, int] | None:
    """Returns (onset, stop) of the closing from an aperture signal, ``None`` if it never closes.

    The onset needs a departure of :data:`NOISE_SIGMAS` noise levels and :data:`CLOSING_FRACTION`
    of the amplitude (the open level minus the lowest; a snap shut after a drop overstates it,
    which only raises the margin), so that small closings count and large ones ignore fidgeting.
    """
    t, raw = np.asarray(aperture[0], np.int64), np.asarray(aperture[1], float)
    if len(t) < 5:
        return None
    d = _smooth(t, raw)
    rest = _rest(t, t[0], t[0] + REST_NS)
    amplitude = float(np.median(d[rest]) - d.min())
    onset = _departure(t, raw, rest, -1.0, window_s=SMOOTH_S, min_margin=CLOSING_FRACTION * amplitude)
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
    """Returns the onset of upward motion after ``after_ns``, ``None`` if there is none (a
    departure of :data:`NOISE_SIGMAS` noise levels and :data:`LIFT_MIN_ACCEL` at least)."""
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


def _closed_at(signals: Signals) -> int | None:
    """:func:`closed_at` of clean signals."""
    stopped = closing(signals.aperture) if signals.aperture is not None else None
    settled = contact(signals.contact) if signals.contact is not None else None
    if stopped is None:
        return None if settled is None else settled[1]
    if settled is None:
        return stopped[1]
    return min(max(stopped[1], settled[1]), stopped[1] + int(SETTLE_S * 1e9))


def closed_at(signals: Signals, max_jump_ns: int = MAX_JUMP_NS) -> int | None:
    """The moment the hand is closed: the fingers have stopped (aperture) and the pressure has
    settled (contact), whichever comes later, but no later than the lift onset the settle time
    assumes (fingers stopped + :data:`SETTLE_S`); either signal alone when only one shows it.
    The signals are cleaned first (:func:`clean_signals`; :func:`segment_phases` reports it).

    The squeeze after the fingers meet the object barely moves the joints, so the aperture alone
    says "stopped" while the grip is still building.
    """
    return _closed_at(clean_signals(signals, max_jump_ns)[0])


def _lift(signals: Signals, stopped: int) -> tuple[int, str | None]:
    """The lift onset after the closing stopped, and a note on how it was found (``None``: the IMU)."""
    if signals.imu is not None and len(signals.imu) and (lift := lift_onset(signals.imu, stopped)) is not None:
        return lift, None
    closed = _closed_at(signals)
    if signals.load is not None and closed is not None and (lift := load_onset(signals.load, closed)) is not None:
        return lift, "phases: no IMU; lift onset from the finger load (strain gauges)"
    return (min(stopped + int(SETTLE_S * 1e9), signals.end_ns),
            f"phases: no lift in the IMU{'' if signals.load is None else ' or the finger load'}; "
            f"lift onset = closing stopped + {SETTLE_S} s")


def _segment(signals: Signals) -> tuple[dict[str, Bounds], list[Note]]:
    """:func:`segment_phases` of clean signals."""
    notes: list[Note] = []
    grasp = closing(signals.aperture) if signals.aperture is not None else None
    if grasp is None and signals.contact is not None:
        grasp = contact(signals.contact)
        if grasp is not None:
            notes.append(Note("phases: no closing in the aperture (displacement or joints); grasp onset from tactile "
                              "contact"))
    if grasp is None:
        return {}, [Note("phases: neither the aperture nor the tactile signal shows the grasp; no phases", "warning")]
    onset, stopped = grasp
    lift, how = _lift(signals, stopped)
    notes += [Note(how)] if how else []
    bounds = [signals.start_ns, onset, max(onset, lift), signals.end_ns]
    return {p: (bounds[i], bounds[i + 1]) for i, p in enumerate(PHASES)}, notes


def segment_phases(signals: Signals, max_jump_ns: int = MAX_JUMP_NS) -> tuple[dict[str, Bounds], list[Note]]:
    """Returns the phases (empty when they cannot be found) and notes: the repairs of
    :func:`clean_signals` first, then how the phases were found."""
    clean, notes = clean_signals(signals, max_jump_ns)
    phases, found = _segment(clean)
    return phases, notes + found


def check_manual(manual: Mapping[str, Bounds], start_ns: int, end_ns: int) -> None:
    """Checks manual phases against each other and the recording [start_ns, end_ns].

    Raises:
        ValueError: One line naming the phase(s) and bounds: an unknown phase, a phase that ends
            before it starts or lies outside the recording, two that overlap or are out of order.
    """
    if unknown := sorted(set(manual) - set(PHASES)):
        raise ValueError(f"unknown phase(s) {', '.join(unknown)} (known: {', '.join(PHASES)})")
    given = [(p, manual[p]) for p in PHASES if p in manual]
    for phase, (start, end) in given:
        if start > end:
            raise ValueError(f"{phase} [{start}, {end}] ends before it starts")
        if start < start_ns or end > end_ns:
            raise ValueError(f"{phase} [{start}, {end}] lies outside the recording [{start_ns}, {end_ns}]")
    for (first, a), (second, b) in zip(given, given[1:]):
        if a[1] > b[0]:
            raise ValueError(f"{first} [{a[0]}, {a[1]}] and {second} [{b[0]}, {b[1]}] overlap or are out of order")


def _gaps(manual: Mapping[str, Bounds]) -> list[tuple[str, ...]]:
    """The runs of consecutive phases not given manually."""
    return [tuple(run) for given, run in groupby(PHASES, key=manual.__contains__) if not given]


def _room(run: tuple[str, ...], manual: Mapping[str, Bounds], start_ns: int, end_ns: int) -> Bounds:
    """What a run of missing phases fills: from the end of the manual phase before it (else the
    recording's start) to the start of the one after it (else the recording's end)."""
    before, after = PHASES.index(run[0]) - 1, PHASES.index(run[-1]) + 1
    return (manual[PHASES[before]][1] if before >= 0 else start_ns,
            manual[PHASES[after]][0] if after < len(PHASES) else end_ns)


def _fill(run: tuple[str, ...], room: Bounds, auto: Mapping[str, Bounds]) -> tuple[dict[str, Bounds], list[Note]]:
    """Phases ``run`` filling ``room``, split at the automatic onsets clamped into it."""
    if any(phase not in auto for phase in run[1:]):
        return {}, [Note(f"phases: {' and '.join(run)} not filled: no automatic phases to split them", "warning")]
    notes: list[Note] = []
    bounds = [room[0]]
    for phase in run[1:]:
        onset = min(max(auto[phase][0], bounds[-1]), room[1])
        if onset != auto[phase][0]:
            notes.append(Note(f"phases: the automatic {phase} onset {auto[phase][0]} lies outside [{room[0]}, "
                              f"{room[1]}], left by the manual phases; moved to {onset}"))
        bounds.append(onset)
    bounds.append(room[1])
    return {p: (bounds[i], bounds[i + 1]) for i, p in enumerate(run)}, notes


def needs_segmentation(manual: Mapping[str, Bounds]) -> bool:
    """Whether filling the phases missing from ``manual`` takes automatic onsets: a run of two or
    three missing phases (none given, or only the first or the last)."""
    return any(len(run) > 1 for run in _gaps(manual))


def merge_phases(manual: Mapping[str, Bounds], start_ns: int, end_ns: int, auto: Mapping[str, Bounds],
                 notes: list[Note] | None = None) -> tuple[dict[str, Bounds], str | None, list[Note]]:
    """:func:`resolve_phases` with the automatic phases given (``auto``, found with ``notes``)
    instead of segmented: the recording is [start_ns, end_ns]; ``auto`` is used only where
    :func:`needs_segmentation`.

    Raises:
        ValueError: The manual phases are invalid (see :func:`check_manual`).
    """
    manual = _as_bounds(manual)
    check_manual(manual, start_ns, end_ns)
    return _merge(manual, start_ns, end_ns, auto, list(notes or []))


def resolve_phases(manual: Mapping[str, Bounds] | None, signals: Signals, max_jump_ns: int = MAX_JUMP_NS
                   ) -> tuple[dict[str, Bounds], str | None, list[Note]]:
    """Returns an episode's (phases, method, notes): manual phases win, segmentation fills the rest.

    Any subset of the phases may be given manually; each is kept exactly. Each run of missing
    phases fills the room between its manual neighbours (the recording's start or end where there
    is none): one missing phase takes it all (a manual grasp alone gives approach = [start,
    grasp.start], lift = [grasp.end, end]); two are split at the automatic onset of the second
    (grasp or lift), clamped into the room, so that a manual approach ending after the automatic
    lift onset leaves an empty grasp at approach.end (and a note says so). Without automatic
    phases, two missing phases are left out. Two manual neighbours stay as given, a gap between
    them included. With no manual phases this is :func:`segment_phases`; segmentation runs only
    where a split needs it (:func:`needs_segmentation`).

    ``method`` is ``"manual"`` when any phase was given, ``"auto"`` when none was and phases were
    found, ``None`` without phases. ``notes``: the segmentation's, then which phases were filled.

    Raises:
        ValueError: The manual phases are invalid (see :func:`check_manual`).
    """
    manual = _as_bounds(manual or {})
    check_manual(manual, signals.start_ns, signals.end_ns)
    auto, notes = segment_phases(signals, max_jump_ns) if needs_segmentation(manual) else ({}, [])
    return _merge(manual, signals.start_ns, signals.end_ns, auto, notes)


def _as_bounds(manual: Mapping[str, Bounds]) -> dict[str, Bounds]:
    return {p: (int(b[0]), int(b[1])) for p, b in manual.items()}


def _merge(manual: dict[str, Bounds], start_ns: int, end_ns: int, auto: Mapping[str, Bounds], notes: list[Note]
           ) -> tuple[dict[str, Bounds], str | None, list[Note]]:
    """Checked manual phases with the missing ones filled from ``auto`` (see :func:`resolve_phases`)."""
    if not manual:
        return dict(auto), "auto" if auto else None, notes
    phases = dict(manual)
    for run in _gaps(manual):
        filled, lines = _fill(run, _room(run, manual, start_ns, end_ns), auto)
        phases.update(filled)
        notes += lines
    if automatic := [p for p in PHASES if p in phases and p not in manual]:
        notes.append(Note(f"phases: {', '.join(p for p in PHASES if p in manual)} manual; {', '.join(automatic)} "
                          "filled automatically"))
    return {p: phases[p] for p in PHASES if p in phases}, "manual", notes
