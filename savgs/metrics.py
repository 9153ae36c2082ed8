"""Comfort, road-holding and power figures of one run (paper Tables 1–2, DESIGN.md §8 keys)."""

from __future__ import annotations

import numpy as np

from sim_bridge import plant

METRIC_KEYS = ("zs_acc_rms", "zs_acc_peak", "tire_force_dyn_rms", "tire_force_dyn_peak", "susp_travel_peak",
               "power_avg_w", "power_peak_w")


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def run_metrics(out: np.ndarray, static_tyre_load_n: float) -> dict[str, float]:
    """Metrics from the plant's per-step outputs: sprung acceleration, dynamic tyre force
    (against the static load), wheel travel from the run's own start, battery power."""
    acc = out[:, plant.OUT_ZS_ACC]
    tyre_dyn = out[:, plant.OUT_TYRE_FORCE] - static_tyre_load_n
    travel = out[:, plant.OUT_TRAVEL] - out[0, plant.OUT_TRAVEL]
    power = out[:, plant.OUT_P_BATTERY]
    return {
        "zs_acc_rms": _rms(acc),
        "zs_acc_peak": float(np.max(np.abs(acc))),
        "tire_force_dyn_rms": _rms(tyre_dyn),
        "tire_force_dyn_peak": float(np.max(np.abs(tyre_dyn))),
        "susp_travel_peak": float(np.max(np.abs(travel))),
        "power_avg_w": float(np.mean(power)),
        "power_peak_w": float(np.max(power)),
    }


def ratios(active: dict[str, float], passive: dict[str, float]) -> dict[str, float | None]:
    """SAVGS / passive for every key (None where the passive value is zero, e.g. power)."""
    return {k: (active[k] / passive[k] if passive[k] != 0.0 else None) for k in METRIC_KEYS}
