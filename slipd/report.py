"""Plain-text tables for the terminal."""

from __future__ import annotations

from collections.abc import Mapping

from slipd.metrics import METRIC_NAMES, METRIC_UNITS


def format_table(results: Mapping[str, Mapping[str, float]],
                 metrics: tuple[str, ...] = METRIC_NAMES) -> str:
    """One column per run (controller), one row per metric."""
    names = list(results)
    label_w = max(len(f"{m} [{METRIC_UNITS.get(m, '-')}]") for m in metrics)
    col_w = max(12, *(len(n) for n in names))
    lines = [" " * label_w + "".join(f"  {n:>{col_w}}" for n in names)]
    for m in metrics:
        label = f"{m} [{METRIC_UNITS.get(m, '-')}]"
        cells = "".join(f"  {results[n].get(m, float('nan')):>{col_w}.4g}" for n in names)
        lines.append(f"{label:<{label_w}}{cells}")
    return "\n".join(lines)
