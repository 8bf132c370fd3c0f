"""Motion shared by every synthesiser: time profiles, random draws, the object's stick-slip.

* :func:`min_jerk` — the minimum-jerk 0 → 1 transition (reach, closing, lift, snapping shut).
* :func:`travel_at` / :func:`time_of_travel` — a motor's travel after an onset: a linear ramp-up
  of the speed, then constant speed (the hands' closing).
* :func:`stick_slip` — the object held by friction against a demand, sliding once the demand
  exceeds static friction (kinetic friction, viscous damping), dropping out after a length.
* :func:`uniform`, :func:`log_uniform` — the draws of the synthesisers' parameter ranges.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "DENSE_DT_S",
    "MIN_JERK_PEAK_ACCEL",
    "StickSlip",
    "log_uniform",
    "min_jerk",
    "min_jerk_peak_accel",
    "min_jerk_pos",
    "stick_slip",
    "time_of_travel",
    "travel_at",
    "uniform",
]

DENSE_DT_S = 0.001  # step of the physics simulations (s)


# --------------------------------------------------------------------------------------------
# Time profiles
# --------------------------------------------------------------------------------------------


def min_jerk(t: np.ndarray | float, t0: float, duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk 0→1 transition starting at ``t0``.

    Returns:
        Position (0..1), velocity (1/s) and acceleration (1/s²) at ``t``.
    """
    tau = np.clip((np.asarray(t, dtype=float) - t0) / duration, 0.0, 1.0)
    inside = (tau > 0.0) & (tau < 1.0)
    pos = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    vel = np.where(inside, 30.0 * tau**2 * (1.0 - tau) ** 2, 0.0) / duration
    acc = np.where(inside, 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * tau**2), 0.0) / duration**2
    return pos, vel, acc


def min_jerk_pos(t: np.ndarray, t0: float, duration: float) -> np.ndarray:
    """The position of :func:`min_jerk`; a zero ``duration`` is a step at ``t0``."""
    return min_jerk(t, t0, max(duration, 1e-6))[0]


MIN_JERK_PEAK_ACCEL = 10.0 * math.sqrt(3.0) / 3.0  # max of s''(τ), at τ = (3 - √3) / 6


def min_jerk_peak_accel(distance: float, duration: float) -> float:
    """The peak acceleration of a minimum-jerk move over ``distance`` in ``duration``."""
    return MIN_JERK_PEAK_ACCEL * distance / duration**2


def travel_at(t: np.ndarray, onset: float, speed: float, ramp: float) -> np.ndarray:
    """Motor travel (rad) at ``t``: still until ``onset``, then ``speed`` after a linear ramp-up."""
    tau = np.maximum(np.asarray(t, float) - onset, 0.0)
    return np.where(tau < ramp, speed * tau**2 / (2.0 * ramp), speed * (tau - 0.5 * ramp))


def time_of_travel(travel: float, onset: float, speed: float, ramp: float) -> float:
    """Inverse of :func:`travel_at`."""
    if travel <= 0.5 * speed * ramp:
        return onset + math.sqrt(2.0 * ramp * max(travel, 0.0) / speed)
    return onset + travel / speed + 0.5 * ramp


# --------------------------------------------------------------------------------------------
# Random draws
# --------------------------------------------------------------------------------------------


def uniform(rng: np.random.Generator, bounds: Sequence[float], scale: float = 1.0) -> float:
    """A uniform draw from ``bounds``, times ``scale``."""
    return float(rng.uniform(bounds[0], bounds[1])) * scale


def log_uniform(rng: np.random.Generator, bounds: Sequence[float]) -> float:
    """A log-uniform draw from ``bounds`` (both positive): a force setting, an operator's effort."""
    return float(np.exp(rng.uniform(math.log(bounds[0]), math.log(bounds[1]))))


# --------------------------------------------------------------------------------------------
# Stick-slip
# --------------------------------------------------------------------------------------------


@dataclass
class StickSlip:
    """The outcome of :func:`stick_slip`, one value per step of the demand."""

    slip_mm: np.ndarray  # how far the object slid
    tangential_n: np.ndarray  # load carried by friction (and damping) at the contacts
    load: np.ndarray  # normal load factor of the contacts: 1, falling as the object slides out
    drop_index: int | None  # the step at which the object dropped out


def stick_slip(demand_n: np.ndarray, capacity_n: float | np.ndarray, *, mass_kg: float, slide_length_mm: float,
               kinetic_ratio: float, damping_per_s: float, contact_loss: bool = True,
               dt_s: float = DENSE_DT_S) -> StickSlip:
    """The object in the hand under a demand (N), one step of ``dt_s`` per value.

    Static friction holds up to ``capacity_n`` (a number, or one per step), times ``√(1 - x/L)``
    with ``contact_loss`` (the contacts run off the pads as the object slides ``x`` of ``L`` =
    ``slide_length_mm``; the normal load falls with it). Once the demand exceeds it the object
    slides: kinetic friction (``kinetic_ratio`` of static) and viscous damping against the excess,
    until it stops again under static friction or has slid ``L`` and drops out (no load after).
    """
    n = len(demand_n)
    demand = np.asarray(demand_n, float).tolist()
    capacity = np.broadcast_to(np.asarray(capacity_n, float), (n,)).tolist()
    slip = np.zeros(n)
    load = np.ones(n)
    tangential = np.zeros(n)
    v = x = 0.0
    sliding = False
    drop_i = None
    for i in range(n):
        if drop_i is not None:
            slip[i], load[i] = x, 0.0
            continue
        static = capacity[i] * math.sqrt(max(0.0, 1.0 - x / slide_length_mm)) if contact_loss else capacity[i]
        if not sliding and demand[i] > static:
            sliding = True
        if sliding:
            friction = kinetic_ratio * static
            v = max(0.0, v + ((demand[i] - friction) / mass_kg - damping_per_s * v) * dt_s)
            x += v * dt_s * 1000.0
            tangential[i] = min(demand[i], friction + mass_kg * damping_per_s * v)
            if v == 0.0 and demand[i] <= static:
                sliding = False
            if x >= slide_length_mm:
                x, drop_i = slide_length_mm, i
        else:
            tangential[i] = demand[i]
        slip[i] = x
        if contact_loss:
            load[i] = math.sqrt(max(0.0, 1.0 - x / slide_length_mm)) if drop_i is None else 0.0
    return StickSlip(slip, tangential, load, drop_i)
