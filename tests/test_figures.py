"""Every figure function renders on small synthetic data (matplotlib Agg) into a PNG, and every
axes of it has a title (or the figure a suptitle) and labelled x and y axes (an axis shared with
a labelled one counts as labelled); plus the readability rules the figures promise: zero-gain
paths are not drawn, Fig. 6/10 use a logarithmic colour scale, the bump travel starts at zero."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import numpy as np
import pytest
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure

from firmware_model.full_car import load_full_car
from firmware_model.hinf import CONTROLLER_INPUT_NAMES, PERFORMANCE_NAMES
from firmware_model.vehicle import DEFAULT_VEHICLE_PATH, corner_design, load_vehicle
from savgs import full_car_plots, plots, synthesis_plots
from sim_bridge import full_car_plant as fc
from sim_bridge import plant

N_STEPS = 200
DT_S = 1e-3
N_FREQ = 30
N_PATHS = 3  # physical exogenous inputs of Fig. 13


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    """The figures saved while the test runs (the real savefig still renders them)."""
    saved: list[Figure] = []
    original = Figure.savefig

    def capture(self: Figure, *args, **kwargs):
        saved.append(self)
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", capture)
    return saved


def _labelled(ax, getter: str, shared: str) -> bool:
    siblings = getattr(ax, shared)().get_siblings(ax)
    return any(getattr(a, getter)().strip() for a in siblings)


def assert_readable(fig: Figure) -> None:
    suptitle = fig._suptitle.get_text().strip() if fig._suptitle is not None else ""
    data_axes = [ax for ax in fig.axes if not hasattr(ax, "_colorbar")]
    assert data_axes
    for ax in data_axes:
        title = "".join(ax.get_title(loc) for loc in ("left", "center", "right")).strip()
        assert title or suptitle, f"axes without title in a figure without suptitle: {ax}"
        assert _labelled(ax, "get_xlabel", "get_shared_x_axes"), f"x axis without label: {title}"
        assert _labelled(ax, "get_ylabel", "get_shared_y_axes"), f"y axis without label: {title}"


def _plant_out(seed: int, travel_rest_m: float = 0.010) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = rng.normal(size=(N_STEPS, plant.OUT_SIZE))
    out[:, plant.OUT_TRAVEL] += travel_rest_m
    out[:, plant.OUT_TYRE_FORCE] += 4000.0
    return out


@pytest.fixture(scope="module")
def corner():
    return corner_design(load_vehicle(DEFAULT_VEHICLE_PATH), "rear")


def test_bump_panels(tmp_path: Path, figures: list[Figure], corner) -> None:
    path = tmp_path / "bump.png"
    runs = {"passive": _plant_out(1), "savgs": _plant_out(2)}
    plots.bump_panels(path, DT_S, runs, corner, 120.0, "bump")
    assert path.stat().st_size > 0
    (fig,) = figures
    assert_readable(fig)
    travel_ax = next(ax for ax in fig.axes if "travel" in ax.get_ylabel())
    for line in travel_ax.get_lines():  # from each run's own start, not from the rest value
        assert line.get_ydata()[0] == 0.0
    power_ax = next(ax for ax in fig.axes if "actuator power" in ax.get_ylabel())
    np.testing.assert_allclose(power_ax.get_lines()[1].get_ydata(), runs["savgs"][:, plant.OUT_P_BATTERY])
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert labels == ["passive", "SAVGS"]


def test_road_samples_psd_and_sweep(tmp_path: Path, figures: list[Figure], corner) -> None:
    roads = {"Road A": {"passive": _plant_out(3), "savgs": _plant_out(4)},
             "Road C": {"passive": _plant_out(5), "savgs": _plant_out(6)}}
    plots.road_samples(tmp_path / "fig22.png", DT_S, roads, corner.theta_sl_min0_rad, (0.05, 0.15), "Fig. 22")
    f_hz = np.linspace(0.1, 50.0, 40)
    psds = {road: {sig: {"passive": (f_hz, f_hz ** -2), "savgs": (f_hz, 0.5 * f_hz ** -2)}
                   for sig in ("zs_acc", "tire_force_dyn")} for road in roads}
    plots.psd_panels(tmp_path / "fig23.png", psds, {"zs_acc": "(m/s²)²/Hz", "tire_force_dyn": "N²/Hz"},
                     (0.5, 30.0), "Fig. 23")
    offsets = np.arange(0.0, 50.0, 10.0)
    plots.sweep_plot(tmp_path / "fig24.png", offsets, {"a": offsets / 50.0, "b": 1.0 - offsets / 100.0}, 20.0,
                     "Fig. 24")
    assert len(figures) == 3
    for fig in figures:
        assert_readable(fig)
    assert "zs_acc" not in " ".join(ax.get_title() for ax in figures[1].axes)  # signals in words


def test_ratio_histograms_readable(tmp_path: Path, figures: list[Figure]) -> None:
    rng = np.random.default_rng(0)
    labels = {"zs_acc_rms": "z̈_s RMS", "zs_acc_peak": "z̈_s Peak", "tire_force_dyn_rms": "ΔF_tz RMS",
              "tire_force_dyn_peak": "ΔF_tz Peak"}
    samples = {g: {k: 0.6 + 0.1 * rng.standard_normal(20) for k in labels} for g in ("bump", "road_a")}
    plots.ratio_histograms(tmp_path / "robustness.png", samples, labels, "spread")
    assert len(figures) == 1 and len(figures[0].axes) == len(labels)
    assert_readable(figures[0])


def test_error_heat_maps_log_scale(tmp_path: Path, figures: list[Figure]) -> None:
    offsets = np.linspace(-80.0, 80.0, 5)
    freqs = np.geomspace(0.1, 50.0, 6)
    rng = np.random.default_rng(7)
    err = rng.uniform(0.0, 0.2, size=(5, 6, 2, 3))
    err[0, 0] = 0.0   # exactly right and far off: both clipped into the colour scale
    err[-1, -1] = 5.0
    plots.error_heat_maps(tmp_path / "fig6.png", offsets, freqs, err, ("a", "b", "c"), ("x", "y"), "Fig. 6", 0.1)
    (fig,) = figures
    assert_readable(fig)
    mesh = next(ax for ax in fig.axes if not hasattr(ax, "_colorbar")).collections[0]
    assert isinstance(mesh.norm, LogNorm) and mesh.norm.vmax / mesh.norm.vmin >= 100.0


def _svd_data() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(8)
    data = {"frequency_hz": np.geomspace(0.01, 1000.0, N_FREQ)}
    for name in synthesis_plots.SYSTEMS:
        sigma = np.sort(rng.uniform(0.01, 10.0, size=(N_FREQ, N_PATHS)), axis=1)[:, ::-1]
        vin = rng.uniform(size=(N_FREQ, N_PATHS, N_PATHS))
        vout = rng.uniform(size=(N_FREQ, len(PERFORMANCE_NAMES), N_PATHS))
        data |= {f"{name}.sigma": sigma, f"{name}.condition": sigma[:, 0] / sigma[:, -1],
                 f"{name}.input_directions": vin / vin.sum(axis=1, keepdims=True),
                 f"{name}.output_directions": vout / vout.sum(axis=1, keepdims=True)}
    return data


def _bode_data() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(9)
    shape = (N_FREQ, len(PERFORMANCE_NAMES), N_PATHS)
    open_loop = rng.uniform(1e-3, 10.0, size=shape)
    open_loop[:, 1, 0] = 0.0  # no open-loop path from the command to the sprung acceleration
    controller = rng.uniform(1e-3, 10.0, size=(N_FREQ, 1, len(CONTROLLER_INPUT_NAMES)))
    controller[:, 0, 0] = 0.0
    return {"frequency_hz": np.geomspace(0.01, 1000.0, N_FREQ), "controller_mag": controller,
            "open_loop_mag": open_loop, "closed_loop_mag": rng.uniform(1e-3, 10.0, size=shape)}


def test_synthesis_figures(tmp_path: Path, figures: list[Figure]) -> None:
    paths = synthesis_plots.write_plots(tmp_path, _svd_data(), _bode_data())
    assert all(p.stat().st_size > 0 for p in paths)
    assert len(figures) == 4
    for fig in figures:
        assert_readable(fig)
    fig17, fig18 = figures[2], figures[3]
    legend17 = fig17.axes[0].get_legend_handles_labels()[1]
    assert len(legend17) == len(CONTROLLER_INPUT_NAMES) - 1  # the zero-gain input is named, not drawn
    assert not any(name in " ".join(legend17) for name in CONTROLLER_INPUT_NAMES)  # words, not code names
    axes18 = np.array(fig18.axes).reshape(len(PERFORMANCE_NAMES), N_PATHS)
    absent = axes18[1, 0]
    assert len(absent.get_lines()) == 1 and "no path" in " ".join(t.get_text() for t in absent.texts)
    ylim = absent.get_ylim()
    assert ylim[0] > -200.0  # not squashed by a line at the floor (20 log10 1e-12 = -240 dB)
    assert len(axes18[0, 0].get_lines()) == 2


def test_full_car_bump_panels(tmp_path: Path, figures: list[Figure]) -> None:
    car = load_full_car()
    rng = np.random.default_rng(10)

    def run() -> SimpleNamespace:
        out_c = rng.normal(size=(N_STEPS, len(car.corners), plant.OUT_SIZE))
        out_c[:, :, plant.OUT_TH_SL] += car.corners[0].design.theta_sl_min0_rad + math.radians(120.0)
        return SimpleNamespace(out_b=rng.normal(size=(N_STEPS, fc.BODY_OUT_SIZE)) * 1e-3, out_c=out_c, dt_s=DT_S)

    result = SimpleNamespace(car=car, passive=run(), savgs=run(), inputs=SimpleNamespace(theta_e_offset_deg=120.0))
    full_car_plots.bump_panels(tmp_path / "fig25.png", result)
    (fig,) = figures
    assert_readable(fig)
    assert (tmp_path / "fig25.png").stat().st_size > 0
