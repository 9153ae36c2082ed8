"""SAVGS / passive ratios of the run metrics (paper Tables 1–2, DESIGN.md §8 keys).

The metrics themselves are computed where the ground truth lives
(``sim_bridge.groundtruth.run_metrics``), once for MIL, SIL and HIL."""

from __future__ import annotations

from sim_bridge.groundtruth import METRIC_KEYS, run_metrics

__all__ = ["METRIC_KEYS", "ratios", "run_metrics"]


def ratios(active: dict[str, float], passive: dict[str, float]) -> dict[str, float | None]:
    """SAVGS / passive for every key (None where the passive value is zero, e.g. power)."""
    return {k: (active[k] / passive[k] if passive[k] != 0.0 else None) for k in METRIC_KEYS}
