"""The grasp assessment value of Guo et al. (hybrid deep architecture, eq. 2).

    q(t, s) = λ_t Σ_i ln(t_i + 1) + λ_s Σ_i ln(s_i + 1),
    λ_t = 1 / (k_t ln(t* + 1)),  λ_s = 1 / (k_s ln(s* + 1)),

summed over the n fingers, with t_i finger i's largest cell value (N/cm²) and s_i its strain at
the moment of assessment. With the default weights k_t = k_s = 2n, n (1/k_t + 1/k_s) = 1, so
q = 1 exactly when every finger sits at its thresholds (t_i = t*, s_i = s*). A grasp is stable
when q > :attr:`AssessmentParams.threshold` both when the closing ends and, still, at the end of
the lift-and-swing check (:meth:`AssessmentParams.stable_grasp`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

__all__ = ["AssessmentParams", "grasp_quality"]


@dataclass(frozen=True)
class AssessmentParams:
    """Parameters of q: thresholds, weights and the stability threshold.

    Attributes:
        t_star: Pressure threshold t*, N/cm².
        s_star: Strain threshold s*, in the strain gauge's unit.
        k_t: Pressure weight; ``None`` means 2n for n fingers.
        k_s: Strain weight; ``None`` means 2n for n fingers.
        threshold: q above which a grasp is stable.
    """

    t_star: float = 2.0
    s_star: float = 0.5
    k_t: float | None = None
    k_s: float | None = None
    threshold: float = 0.6

    def __post_init__(self) -> None:
        for name in ("t_star", "s_star", "k_t", "k_s"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"assessment parameter {name} must be a positive number, not {value!r}")
        if not math.isfinite(self.threshold):
            raise ValueError(f"assessment parameter threshold must be a finite number, not {self.threshold!r}")

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any]) -> AssessmentParams:
        """Returns the defaults with some parameters overridden (``ConvertOptions.assessment``).

        Raises:
            ValueError: An unknown parameter, or a value that is not a valid number.
        """
        known = [f.name for f in fields(cls)]
        values = {}
        for key, value in overrides.items():
            if key not in known:
                raise ValueError(f"unknown assessment parameter {key!r} (known: {', '.join(known)})")
            try:
                values[key] = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"assessment parameter {key} must be a number, not {value!r}") from None
        return cls(**values)

    def weights(self, fingers: int) -> tuple[float, float]:
        """Returns (k_t, k_s) for a hand of ``fingers`` fingers (2n where not given)."""
        return (self.k_t or 2.0 * fingers, self.k_s or 2.0 * fingers)

    def used(self, fingers: int) -> dict[str, float]:
        """The parameters as applied to a hand of ``fingers`` fingers (weights resolved)."""
        k_t, k_s = self.weights(fingers)
        return {"t_star": self.t_star, "s_star": self.s_star, "k_t": k_t, "k_s": k_s, "threshold": self.threshold}

    def stable(self, q: float) -> bool:
        """Tells whether q is above the threshold (q > threshold) at one moment."""
        return q > self.threshold

    def stable_grasp(self, q_closed: float | None, q_final: float) -> bool:
        """Tells whether a grasp is stable (Guo et al.): q above the threshold when the closing
        ended (``q_closed``) and *still* above it at the end, after the lift-and-swing check
        (``q_final``).

        Without a closing moment (``q_closed`` is ``None``, or NaN: the closing was not found in
        the signals, e.g. a recording that starts with the hand already closed) the first check
        cannot be made, and ``q_final`` alone decides: the check after the lift-and-swing is
        the one the label is about, and a grasp that holds the object at its end was made.
        """
        closed = q_closed is None or math.isnan(q_closed) or self.stable(q_closed)
        return closed and self.stable(q_final)


def grasp_quality(t_max: Sequence[float], strain: Sequence[float],
                  params: AssessmentParams = AssessmentParams()) -> float:
    """Returns q(t, s) for one moment: ``t_max[i]`` and ``strain[i]`` of finger i.

    Negative readings (an offset strain gauge, an unloaded cell below its zero) are clipped at 0
    before the logarithm: they count as no load, and ln(x + 1) stays defined.

    Raises:
        ValueError: No fingers, lengths that differ, or values that are not finite.
    """
    t = np.asarray(t_max, float)
    s = np.asarray(strain, float)
    if t.ndim != 1 or t.shape != s.shape or not t.size:
        raise ValueError(f"need one t_max and one strain per finger (got {t.size} and {s.size})")
    if not (np.isfinite(t).all() and np.isfinite(s).all()):
        raise ValueError("t_max and strain must be finite")
    k_t, k_s = params.weights(t.size)
    lambda_t = 1.0 / (k_t * math.log(params.t_star + 1.0))
    lambda_s = 1.0 / (k_s * math.log(params.s_star + 1.0))
    return float(lambda_t * np.log1p(np.clip(t, 0.0, None)).sum() + lambda_s * np.log1p(np.clip(s, 0.0, None)).sum())
