"""Synthetic raw sessions: the embedded default data, physically plausible, with ground truth."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from tactile_data.registry import Lazy, Registry

__all__ = ["SYNTHESISERS"]

# Each synthesiser is imported when first used (they load numpy, OpenCV and rosbags).
SYNTHESISERS: Registry[Callable[..., dict[str, Any]]] = Registry({
    "exo": Lazy("tactile_data.synth.exo", "synth_exo_session"),
    "barrett": Lazy("tactile_data.synth.barrett", "synth_barrett_session"),
    "robotiq": Lazy("tactile_data.synth.robotiq", "synth_robotiq_session"),
})
