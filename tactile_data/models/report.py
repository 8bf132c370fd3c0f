"""What an evaluation writes: ``metrics.json``, ``report.md`` and PNG plots (matplotlib's Agg
backend, no display). Every file is written through a temporary and renamed, so a kill leaves
the previous report or none, never half of one."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from tactile_data.atomic import atomic_path

__all__ = ["Report", "markdown_table"]


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown table; floats in [0, 1] shown as percentages with one decimal."""

    def cell(value: Any) -> str:
        if isinstance(value, float):
            return f"{100 * value:.1f} %" if 0 <= value <= 1 else f"{value:.4g}"
        return str(value)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


class Report:
    """A report under construction: Markdown sections, figures and the metrics.

    Args:
        title: The report's first heading.
        metrics: The JSON written as ``metrics.json``.
    """

    def __init__(self, title: str, metrics: dict[str, Any]) -> None:
        self.parts = [f"# {title}"]
        self.metrics = metrics
        self.figures: dict[str, Callable[[Any], None]] = {}

    def section(self, heading: str, *text: str) -> None:
        self.parts += [f"## {heading}", *text]

    def figure(self, name: str, caption: str, draw: Callable[[Any], None]) -> None:
        """A PNG ``name`` drawn by ``draw(figure)`` on a matplotlib figure, linked in the report."""
        self.figures[name] = draw
        self.parts.append(f"![{caption}]({name})")

    def write(self, out: str | Path) -> list[Path]:
        """Writes metrics.json, report.md and the PNGs in ``out``; returns their paths."""
        import matplotlib

        matplotlib.use("Agg")
        from matplotlib import pyplot as plt

        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for name, draw in self.figures.items():
            figure = plt.figure(figsize=(6.4, 4.2), dpi=100)
            try:
                draw(figure)
                figure.tight_layout()
                with atomic_path(out / name) as tmp:
                    figure.savefig(tmp, format="png")
            finally:
                plt.close(figure)
            written.append(out / name)
        for name, text in (("metrics.json", to_json(self.metrics)),
                           ("report.md", "\n\n".join(self.parts) + "\n")):
            with atomic_path(out / name) as tmp:
                tmp.write_text(text, encoding="utf-8")
            written.append(out / name)
        return written


def _finite(value: Any) -> Any:
    """``value`` with every float that is not finite (a diverged loss, an undefined F1) as ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def to_json(value: Any) -> str:
    """Strict JSON (no ``NaN`` or ``Infinity``, which most parsers refuse: they become ``null``),
    indented, keys sorted, one final newline."""
    return json.dumps(_finite(value), indent=1, sort_keys=True, allow_nan=False) + "\n"
