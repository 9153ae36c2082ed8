"""Figures written to PNG files (matplotlib, Agg, atomically): the time series of Fig. 19/22 (and
``savgs demo``'s bump.png, the same panels as Fig. 19), the Fig. 6/10 gain-error heat maps, the
Fig. 23 PSD panels and the Fig. 24 sweep curves.

Every figure has a title, every axis its quantity and unit (s, m/s², kN, mm, deg, W). Vertical
quantities follow the paper's frame (§2.1): z positive DOWN, so a positive sprung acceleration
points down and a positive wheel travel is rebound; the tyre force is the dynamic part (against
the static load), the power is the actuator's battery power, as in the metric tables."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm
from matplotlib.ticker import FormatStrFormatter

from common.atomic import atomic_open
from firmware_model.vehicle import CornerDesign
from sim_bridge import plant

# --- The report figures (Figs. 6/10, 19, 22, 23, 24). ---------------------------------------

ERROR_MAP_MAX_PERCENT = 100.0  # colour scale of Figs. 6/10: errors above 100 % saturate (one scale for both)
ERROR_MAP_MIN_PERCENT = 0.1    # logarithmic colour scale from here: the 0-10 % range gets two decades of colour
RUN_LABELS = {"passive": "passive", "savgs": "SAVGS"}  # run keys of RunResult.runs in words
PSD_SIGNAL_LABELS = {"zs_acc": "sprung acceleration", "tire_force_dyn": "dynamic tyre force"}  # Fig. 23 signals
RAD_TO_DEG = 180.0 / np.pi
HEAT_MAP_RIGHT = 0.9                          # figure fraction left of the colour bar
HEAT_MAP_COLORBAR_AXES = (0.92, 0.12, 0.015, 0.76)  # colour bar [left, bottom, width, height], figure fraction


def _save(fig: plt.Figure, path: str | Path) -> None:
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)


def error_heat_maps(path: str | Path, offsets_deg: np.ndarray, freqs_hz: np.ndarray, err_rel: np.ndarray,
                    input_names: tuple[str, ...], output_names: tuple[str, ...], title: str,
                    bound_rel: float) -> None:
    """Figs. 6/10: one Δθ × frequency heat map of the relative gain error per input (row) and
    output (column), percent on a logarithmic colour scale (``ERROR_MAP_MIN_PERCENT`` to
    ``ERROR_MAP_MAX_PERCENT``, clipped), with the acceptance bound drawn as a white contour."""
    n_in, n_out = len(input_names), len(output_names)
    fig, axes = plt.subplots(n_in, n_out, figsize=(4.0 * n_out, 3.0 * n_in), sharex=True, sharey=True,
                             squeeze=False)
    percent = np.clip(err_rel * 100.0, ERROR_MAP_MIN_PERCENT, ERROR_MAP_MAX_PERCENT)
    norm = LogNorm(vmin=ERROR_MAP_MIN_PERCENT, vmax=ERROR_MAP_MAX_PERCENT)
    mesh = None
    for i in range(n_in):
        for o in range(n_out):
            ax = axes[i, o]
            mesh = ax.pcolormesh(freqs_hz, offsets_deg, percent[:, :, o, i], norm=norm, cmap="viridis",
                                 shading="auto")
            ax.contour(freqs_hz, offsets_deg, percent[:, :, o, i], levels=[bound_rel * 100.0], colors="w",
                       linewidths=0.8)
            ax.set_xscale("log")
            ax.set_title(f"{input_names[i]} → {output_names[o]}", fontsize=9)
            if i == n_in - 1:
                ax.set_xlabel("frequency [Hz]")
            if o == 0:
                ax.set_ylabel("Δθ_SL [deg]")
    fig.suptitle(f"{title}\nrelative gain error, log colour scale; white line: {bound_rel * 100:.0f} % bound")
    fig.tight_layout(rect=(0.0, 0.0, HEAT_MAP_RIGHT, 1.0))
    fig.colorbar(mesh, cax=fig.add_axes(HEAT_MAP_COLORBAR_AXES), label="relative gain error [%] (log scale)",
                 format=FormatStrFormatter("%g"))
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)


def _run_label(key: str) -> str:
    return RUN_LABELS.get(key, key)


def bump_panels(path: str | Path, dt_s: float, runs: dict[str, np.ndarray], corner: CornerDesign,
                exo_offset_deg: float, title: str) -> None:
    """Fig. 19 (and ``savgs demo``'s bump.png): per run (key -> per-step plant outputs), from t = 0:
    sprung acceleration (+ down), dynamic tyre force (minus the corner's static load), wheel
    travel from the run's own start (+ down = rebound; the metric's reference), damper power
    (dissipated) and actuator battery power (the metric tables' power), and for SAVGS runs the SL
    angle with its drive reference, as Δθ from θ_SL^(min), beside the exogenous command."""
    theta_min_rad = corner.theta_sl_min0_rad
    series = ((plant.OUT_ZS_ACC, "sprung acc. $\\ddot z_s$ [m/s²]\n(+ down)", 1.0, None),
              (plant.OUT_TYRE_FORCE, "dyn. tyre force\nF_t − static [kN]", 1e-3, corner.static_tyre_load_n),
              (plant.OUT_TRAVEL, "wheel travel from start\n[mm] (+ down: rebound)", 1e3, "start"),
              (plant.OUT_P_DAMPER, "damper power\n(dissipated) [W]", 1.0, None),
              (plant.OUT_P_BATTERY, "actuator power\n(battery) [W]", 1.0, None))
    fig, axes = plt.subplots(len(series) + 1, 1, figsize=(8, 12), sharex=True)
    for key, out in runs.items():
        label = _run_label(key)
        t = np.arange(out.shape[0]) * dt_s
        for ax, (col, name, scale, ref) in zip(axes, series, strict=False):
            start = out[0, col] if ref == "start" else (ref or 0.0)
            ax.plot(t, (out[:, col] - start) * scale, label=label, lw=0.9)
            ax.set_ylabel(name, fontsize=8)
        if key != "passive":
            axes[-1].plot(t, (out[:, plant.OUT_TH_SL] - theta_min_rad) * RAD_TO_DEG, label=f"{label} θ_SL", lw=0.9)
            axes[-1].plot(t, (out[:, plant.OUT_TH_REF] - theta_min_rad) * RAD_TO_DEG, "--",
                          label=f"{label} reference", lw=0.9)
    axes[-1].axhline(exo_offset_deg, color="k", lw=0.6, ls=":", label="exogenous command")
    axes[-1].set_ylabel("SL angle Δθ_SL\nfrom θ_min [deg]", fontsize=8)
    axes[-1].legend(fontsize=7)
    for ax in axes:
        ax.grid(True, lw=0.3)
    axes[0].legend()
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(title)
    _save(fig, path)


def road_samples(path: str | Path, dt_s: float, roads: dict[str, dict[str, np.ndarray]], theta_min_rad: float,
                 window_s: tuple[float, float], title: str) -> None:
    """Fig. 22: per road (row), the SL angle and its reference (Δθ from θ_SL^(min)), and the
    sprung acceleration (+ down; passive vs SAVGS), over a time window."""
    fig, axes = plt.subplots(len(roads), 2, figsize=(11, 3.2 * len(roads)), squeeze=False)
    for row, (road, runs) in enumerate(roads.items()):
        ax_sl, ax_acc = axes[row]
        for key, out in runs.items():
            k0, k1 = (min(out.shape[0], round(w / dt_s)) for w in window_s)
            t = np.arange(k0, k1) * dt_s
            ax_acc.plot(t, out[k0:k1, plant.OUT_ZS_ACC], label=_run_label(key), lw=0.8)
            if key != "passive":
                ax_sl.plot(t, (out[k0:k1, plant.OUT_TH_SL] - theta_min_rad) * RAD_TO_DEG, label="θ_SL", lw=0.8)
                ax_sl.plot(t, (out[k0:k1, plant.OUT_TH_REF] - theta_min_rad) * RAD_TO_DEG, "--",
                           label="reference", lw=0.8)
        ax_sl.set_title(f"{road}: SL angle (SAVGS)", fontsize=9)
        ax_acc.set_title(f"{road}: sprung acceleration", fontsize=9)
        ax_sl.set_ylabel("Δθ_SL from θ_min [deg]")
        ax_acc.set_ylabel("sprung acc. $\\ddot z_s$ [m/s²] (+ down)")
        ax_sl.legend(fontsize=7)
        ax_acc.legend(fontsize=7)
    for ax in axes.flat:
        ax.set_xlabel("time [s]")
    fig.suptitle(title)
    _save(fig, path)


def psd_panels(path: str | Path, psds: dict[str, dict[str, dict[str, tuple[np.ndarray, np.ndarray]]]],
               units: dict[str, str], freq_range_hz: tuple[float, float], title: str) -> None:
    """Fig. 23: PSDs per road (row) and signal (column), one line per run.

    ``psds[road][signal][run] = (f_hz, psd)``; ``units[signal]`` labels the axis."""
    roads = list(psds)
    signals = list(psds[roads[0]])
    fig, axes = plt.subplots(len(roads), len(signals), figsize=(5.5 * len(signals), 3.4 * len(roads)),
                             squeeze=False)
    for r, road in enumerate(roads):
        for s, signal in enumerate(signals):
            ax = axes[r, s]
            for label, (f_hz, psd) in psds[road][signal].items():
                sel = (f_hz >= freq_range_hz[0]) & (f_hz <= freq_range_hz[1])
                ax.loglog(f_hz[sel], psd[sel], label=_run_label(label), lw=0.9)
            ax.set_title(f"{road}: {PSD_SIGNAL_LABELS.get(signal, signal)}", fontsize=9)
            ax.set_ylabel(f"PSD [{units[signal]}]")
            ax.grid(True, which="both", lw=0.3)
            ax.legend(fontsize=7)
    for ax in axes.flat:
        ax.set_xlabel("frequency [Hz]")
    fig.suptitle(title)
    _save(fig, path)


def sweep_plot(path: str | Path, offsets_deg: np.ndarray, curves: dict[str, np.ndarray], optimum_deg: float,
               title: str) -> None:
    """Fig. 24: normalised metrics against the constant exogenous command, optimum marked."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for (label, values), style in zip(curves.items(), ("-o", "--s", ":^"), strict=False):
        ax.plot(offsets_deg, values, style, label=label, ms=3)
    ax.axvline(optimum_deg, color="k", lw=0.6, ls="-.", label=f"optimum {optimum_deg:.1f} deg")
    ax.set_xlabel("exogenous command Δθ_e [deg]")
    ax.set_ylabel("normalised value [-]")
    ax.set_title(title)
    ax.grid(True, lw=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def ratio_histograms(path: str | Path, samples: dict[str, dict[str, np.ndarray]], labels: dict[str, str],
                     title: str) -> None:
    """Distributions of SAVGS / passive ratios (Tables 1-2) under a parameter spread: one panel per
    metric (``labels``: metric key -> words), one histogram per run group, 1.0 (= passive) marked."""
    keys = list(labels)
    cols = min(3, len(keys))
    rows = -(-len(keys) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.2 * rows), squeeze=False)
    for ax, key in zip(axes.flat, keys, strict=False):
        for group, metrics in samples.items():
            values = np.asarray(metrics[key], dtype=float)
            values = values[np.isfinite(values)]
            if values.size:
                ax.hist(values, bins=min(30, max(5, values.size // 3)), alpha=0.55, label=group)
        ax.axvline(1.0, color="k", lw=0.6, ls="--")
        ax.set_title(labels[key], fontsize=9)
        ax.set_xlabel("SAVGS / passive [-]")
        ax.set_ylabel("runs")
        ax.grid(True, lw=0.3)
    for ax in list(axes.flat)[len(keys):]:
        fig.delaxes(ax)
    axes.flat[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, path)
