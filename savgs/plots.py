"""Figures written to files (matplotlib, Agg): time series like Fig. 19/22."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from firmware_model.atomic import atomic_open
from sim_bridge import plant

SERIES = ((plant.OUT_ZS_ACC, "sprung acc. [m/s²]", 1.0), (plant.OUT_TYRE_FORCE, "tyre force [kN]", 1e-3),
          (plant.OUT_TRAVEL, "wheel travel [mm]", 1e3), (plant.OUT_P_DAMPER, "damper power [W]", 1.0))


def time_series(path: str | Path, dt_s: float, runs: dict[str, np.ndarray], title: str) -> None:
    """One panel per signal, one line per run (label -> per-step plant outputs)."""
    fig, axes = plt.subplots(len(SERIES), 1, figsize=(8, 9), sharex=True)
    for label, out in runs.items():
        t = np.arange(out.shape[0]) * dt_s
        for ax, (col, name, scale) in zip(axes, SERIES, strict=True):
            ax.plot(t, out[:, col] * scale, label=label, lw=0.9)
            ax.set_ylabel(name)
    axes[0].set_title(title)
    axes[0].legend()
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
