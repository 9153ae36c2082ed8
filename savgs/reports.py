"""The paper's §4.2 result set at MIL: Tables 1–2, Figs. 19/22/23 data, and the Fig. 24 sweep.

One job: run the §4 scenarios at MIL (``savgs.runners.run`` for the tables, ``savgs.mil`` for
the exogenous-command sweep) and turn the runs into the paper's tables (as markdown, with the
paper's values beside ours), PSDs and sweep curves. Computation is pure below the two ``run_*``
entry points, which take a ``savgs.runners.RunRequest``; the commands (``savgs tables``,
``savgs sweep``) do the file output.

Paper values (Arana, Evangelou, Dini): Table 1 (§4.2.1, bump and load transfer, peak limits
and in brackets continuous limits), Table 2 (§4.2.2, roads A–C, continuous limits), the
average road powers 89/130/141 W (§4.2.2 text after Table 2) and the Fig. 24 optimum
Δθ_e ≈ 52.5 deg with ratios 0.698 / 1.002 and 73 W (§4.2.2, last paragraph).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.signal import welch

from common.atomic import atomic_open
from dbc.contract import control_rate_hz, load_contract
from firmware_model.artifact import ControllerArtifact
from firmware_model.step import FirmwareController, FirmwareParams, load_firmware_params
from firmware_model.vehicle import CornerDesign
from savgs import mil, progress, runners
from savgs.controller_source import obtain_controller
from savgs.errors import UserError
from savgs.metrics import ratios, run_metrics
from savgs.paper import PAPER_POWER_W, PAPER_SWEEP, PAPER_TABLE1, PAPER_TABLE2
from savgs.runners import RunRequest, RunResult
from sim_bridge import plant
from sim_bridge.actuator import ActuatorParams
from sim_bridge.scenarios import ScenarioInputs
from sim_bridge.sensors import SensorsConfig, load_sensors, make_sensors

FloatArray = NDArray[np.float64]

# --- The paper's numbers (data, cited) ------------------------------------------------------

TABLE_ROWS = (  # (parameter, measure, metric key) in the order of Tables 1 and 2
    ("z̈_s", "RMS", "zs_acc_rms"),
    ("z̈_s", "Peak", "zs_acc_peak"),
    ("ΔF_tz", "RMS", "tire_force_dyn_rms"),
    ("ΔF_tz", "Peak", "tire_force_dyn_peak"),
    ("Δl_s", "Peak", "susp_travel_peak"),
)
TABLE1_SCENARIOS = ("bump", "load_transfer")
TABLE1_LIMITS = ("peak", "continuous")  # paper: peak without brackets, continuous in brackets
TABLE2_SCENARIOS = ("road_a", "road_b", "road_c")
TABLE2_LIMITS = "continuous"            # §4.2.2: continuous limits, 500 W
SCENARIO_TITLES = {"bump": "Road bump", "load_transfer": "Load transfer", "road_a": "Road A",
                   "road_b": "Road B", "road_c": "Road C"}

# --- Figure data choices ---------------------------------------------------------------------

FIG22_WINDOW_LENGTH_S = 5.0  # Fig. 22: "5 s long samples"
FIG22_WINDOW_START_S = 20.0  # well past the 0.72 s road fade-in and the start transient
FIG23_ROADS = ("road_a", "road_c")  # Fig. 23 shows roads A and C
# Welch segment: 10 s gives 0.1 Hz resolution (resolves the ~1.6 Hz body mode) and, with the
# default 50 % overlap, 11 averaged segments over a 60 s road.
WELCH_SEGMENT_S = 10.0
PSD_PLOT_RANGE_HZ = (0.3, 50.0)  # the §2.2.1 band of interest
BODY_PEAK_BAND_HZ = (0.5, 4.0)   # §4.2.2: "the main peak ... at ~2 Hz"
PSD_UNITS = {"zs_acc": "(m/s²)²/Hz", "tire_force_dyn": "N²/Hz"}  # the Fig. 23 signals

# --- Sweep choices ---------------------------------------------------------------------------

DEFAULT_SWEEP_SCENARIO = "road_a"   # Fig. 24 is road A
DEFAULT_SWEEP_OFFSETS = "30:150:7.5"
OFFSET_GRID_RTOL = 1e-9             # float slack when the stop of start:stop:step is on the grid
OFFSET_MATCH_DEG = 1e-6             # an offset this close to 90 deg is the power reference run


# --- Tables ----------------------------------------------------------------------------------

def table_runs() -> tuple[tuple[str, str], ...]:
    """(scenario, limits) of every run Tables 1–2 need."""
    return (tuple((s, lim) for s in TABLE1_SCENARIOS for lim in TABLE1_LIMITS)
            + tuple((s, TABLE2_LIMITS) for s in TABLE2_SCENARIOS))


def run_tables(base: RunRequest) -> dict[tuple[str, str], RunResult]:
    """Every Table 1–2 run at MIL, with ``base``'s corner, configs, artifact and seed.
    ``base.duration_s`` applies to the random roads only: the events (bump, load transfer)
    keep their configured window, which defines their RMS."""
    results = {}
    with progress.bar("tables: MIL runs", total=len(table_runs()), unit="run") as shown:
        for scenario, limits in table_runs():
            shown.set_postfix_str(f"{scenario}, {limits} limits")
            duration = base.duration_s if scenario in TABLE2_SCENARIOS else None
            req = dataclasses.replace(base, scenario=scenario, level="mil", limits=limits, duration_s=duration,
                                      passive_only=False)
            results[(scenario, limits)] = runners.run(req)
            shown.update()
    return results


def _pick(ratio: dict) -> dict[str, float]:
    return {key: ratio[key] for _, _, key in TABLE_ROWS}


def psd(signal: FloatArray, dt_s: float) -> tuple[FloatArray, FloatArray]:
    """One-sided Welch PSD (Fig. 23), segment WELCH_SEGMENT_S or the whole record if shorter."""
    nperseg = min(signal.size, round(WELCH_SEGMENT_S / dt_s))
    f_hz, p = welch(signal, fs=1.0 / dt_s, nperseg=nperseg)
    return f_hz, p


def psd_signals(out: FloatArray, static_tyre_load_n: float) -> dict[str, FloatArray]:
    """The two Fig. 23 signals: sprung acceleration and dynamic tyre force."""
    return {"zs_acc": out[:, plant.OUT_ZS_ACC], "tire_force_dyn": out[:, plant.OUT_TYRE_FORCE] - static_tyre_load_n}



def road_psds(results: dict[tuple[str, str], RunResult]
              ) -> dict[str, dict[str, dict[str, tuple[FloatArray, FloatArray]]]]:
    """psds[road][signal][run] for the Fig. 23 roads."""
    table: dict = {}
    for road in FIG23_ROADS:
        result = results[(road, TABLE2_LIMITS)]
        load = result.runs["passive"].setup.corner.static_tyre_load_n
        table[road] = {sig: {} for sig in PSD_UNITS}
        for label, run in result.runs.items():
            for sig, values in psd_signals(run.out, load).items():
                table[road][sig][label] = psd(values, run.dt_s)
    return table


def body_peak_change_db(psds: dict) -> dict[str, dict[str, float]]:
    """Change of the PSD maximum in the body-mode band, SAVGS against passive, dB (§4.2.2)."""
    change: dict = {}
    for road, signals in psds.items():
        change[road] = {}
        for sig, runs in signals.items():
            peaks = {}
            for label, (f_hz, p) in runs.items():
                sel = (f_hz >= BODY_PEAK_BAND_HZ[0]) & (f_hz <= BODY_PEAK_BAND_HZ[1])
                peaks[label] = float(np.max(p[sel])) if np.any(sel) else math.nan
            change[road][sig] = 10.0 * math.log10(peaks["savgs"] / peaks["passive"])
    return change


def tables_report(results: dict[tuple[str, str], RunResult]) -> dict:
    """The JSON object of ``savgs tables`` (pure)."""
    table1 = {s: {lim: _pick(results[(s, lim)].ratio) for lim in TABLE1_LIMITS} for s in TABLE1_SCENARIOS}
    table2 = {s: _pick(results[(s, TABLE2_LIMITS)].ratio) for s in TABLE2_SCENARIOS}
    power = {s: {"savgs": results[(s, TABLE2_LIMITS)].savgs["power_avg_w"], "paper": PAPER_POWER_W[s]}
             for s in TABLE2_SCENARIOS}
    road_durations = {results[(s, TABLE2_LIMITS)].duration_s for s in TABLE2_SCENARIOS}
    runs = [r.to_json() for r in results.values()]
    return {
        "level": "mil",
        "road_duration_s": max(road_durations),
        "table1": table1,
        "table2": table2,
        "power_avg_w": power,
        "paper_table1": PAPER_TABLE1,
        "paper_table2": PAPER_TABLE2,
        "psd_body_peak_change_db": body_peak_change_db(road_psds(results)),
        "limits_respected": all(r["limits_respected"] for r in runs),
        "runs": runs,
    }


def _cell(peak: float, continuous: float) -> str:
    return f"{peak:.3f} ({continuous:.3f})"


def render_markdown(report: dict) -> str:
    """Tables 1–2 with the paper's values side by side, power row, absolute values (pure)."""
    lines = ["## Table 1 — SAVGS / passive, bump and load transfer (MIL)", "",
             "Peak actuator limits, continuous limits in brackets, as the paper's Table 1 (§4.2.1).", ""]
    head = "| Parameter | Measure |" + "".join(f" {SCENARIO_TITLES[s]} (ours) | {SCENARIO_TITLES[s]} (paper) |"
                                                for s in TABLE1_SCENARIOS)
    lines += [head, "|" + "---|" * (2 + 2 * len(TABLE1_SCENARIOS))]
    for param, measure, key in TABLE_ROWS:
        row = f"| {param} | {measure} |"
        for s in TABLE1_SCENARIOS:
            ours, paper = report["table1"][s], PAPER_TABLE1[s]
            row += (f" {_cell(ours['peak'][key], ours['continuous'][key])} |"
                    f" {_cell(paper['peak'][key], paper['continuous'][key])} |")
        lines.append(row)
    lines += ["", f"## Table 2 — SAVGS / passive, random roads (MIL, continuous limits, "
                  f"{report['road_duration_s']:.0f} s at 100 km/h)", ""]
    head = "| Parameter | Measure |" + "".join(f" {SCENARIO_TITLES[s]} (ours) | {SCENARIO_TITLES[s]} (paper) |"
                                                for s in TABLE2_SCENARIOS)
    lines += [head, "|" + "---|" * (2 + 2 * len(TABLE2_SCENARIOS))]
    for param, measure, key in TABLE_ROWS:
        row = f"| {param} | {measure} |"
        for s in TABLE2_SCENARIOS:
            row += f" {report['table2'][s][key]:.3f} | {PAPER_TABLE2[s][key]:.3f} |"
        lines.append(row)
    row = "| P_avg | W |"
    for s in TABLE2_SCENARIOS:
        row += f" {report['power_avg_w'][s]['savgs']:.0f} W | {PAPER_POWER_W[s]:.0f} W |"
    lines += [row, ""]
    lines += ["## Absolute values (passive → SAVGS)", "",
              "| Scenario | Limits | z̈_s RMS [m/s²] | z̈_s peak [m/s²] | ΔF_tz RMS [N] | Δl_s peak [mm] "
              "| P_avg [W] | limits respected |", "|---|---|---|---|---|---|---|---|"]
    for r in report["runs"]:
        p, a = r["passive"], r["savgs"]
        lines.append(f"| {SCENARIO_TITLES[r['scenario']]} | {r['limits']} | {p['zs_acc_rms']:.3f} → "
                     f"{a['zs_acc_rms']:.3f} | {p['zs_acc_peak']:.2f} → {a['zs_acc_peak']:.2f} | "
                     f"{p['tire_force_dyn_rms']:.0f} → {a['tire_force_dyn_rms']:.0f} | "
                     f"{p['susp_travel_peak'] * 1e3:.1f} → {a['susp_travel_peak'] * 1e3:.1f} | "
                     f"{a['power_avg_w']:.0f} | {'yes' if r['limits_respected'] else 'NO'} |")
    lines += ["", "## Fig. 23 — body-mode PSD peak change (SAVGS vs passive, 0.5–4 Hz)", ""]
    for road, sigs in report["psd_body_peak_change_db"].items():
        lines.append(f"- {SCENARIO_TITLES[road]}: sprung acc. {sigs['zs_acc']:+.1f} dB, "
                     f"tyre force {sigs['tire_force_dyn']:+.1f} dB")
    return "\n".join(lines) + "\n"


def fig22_window_s(duration_s: float) -> tuple[float, float]:
    """The Fig. 22 window: 5 s from FIG22_WINDOW_START_S, or the last 5 s of a shorter run."""
    end = min(duration_s, FIG22_WINDOW_START_S + FIG22_WINDOW_LENGTH_S)
    return max(0.0, end - FIG22_WINDOW_LENGTH_S), end


def write_json(path: str | Path, obj: dict) -> None:
    """Stream ``obj`` as JSON through an atomic file: an error mid-write leaves no partial file."""
    with atomic_open(path, "w") as fh:
        json.dump(obj, fh, indent=2)
        fh.write("\n")


# --- Fig. 24 sweep ---------------------------------------------------------------------------

def parse_offsets(text: str) -> FloatArray:
    """``start:stop:step`` (stop included when on the grid) or a comma list, in deg."""
    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if not step > 0 or stop < start:
                raise UserError(f"--offsets {text}: need step > 0 and stop >= start")
            n = math.floor((stop - start) / step * (1 + OFFSET_GRID_RTOL)) + 1
            return start + step * np.arange(n)
        return np.array(sorted({float(v) for v in text.split(",")}))
    except ValueError:
        raise UserError(f"--offsets {text}: expected start:stop:step or a comma list of degrees") from None


@dataclass(frozen=True)
class Rig:
    """What one scenario's MIL runs need, loaded once (the loaders of ``savgs.runners``)."""

    corner: CornerDesign
    actuator: ActuatorParams
    inputs: ScenarioInputs
    artifact: ControllerArtifact
    firmware: FirmwareParams
    sensors: SensorsConfig
    seed: int | None


def build_rig(req: RunRequest) -> Rig:
    """The setup and controller of ``req``'s scenario, loaded once for every offset."""
    setup = runners.load_setup(req)
    artifact = obtain_controller(req.controller, config_path=req.configs.controller, vehicle_path=req.configs.vehicle,
                                 corner_name=req.corner)
    return Rig(setup.corner, setup.actuator, setup.inputs, artifact, load_firmware_params(req.configs.firmware),
               load_sensors(req.configs.sensors, control_rate_hz(*load_contract())), req.seed)


def savgs_at_offset(rig: Rig, offset_deg: float) -> mil.ClosedLoopRun:
    """One SAVGS run with the constant exogenous command Δθ_e = ``offset_deg`` (fresh controller
    state and the same sensor-noise seeds for every offset)."""
    inputs = dataclasses.replace(rig.inputs, theta_e_offset_deg=float(offset_deg))
    controller = FirmwareController(rig.artifact, rig.corner, rig.firmware)
    return mil.run_savgs(rig.corner, rig.actuator, inputs, controller, make_sensors(rig.sensors, rig.seed))


def parabolic_minimum(x: FloatArray, y: FloatArray) -> float:
    """Vertex of the parabola through the grid minimum and its neighbours (the grid point at an edge)."""
    k = int(np.argmin(y))
    if k == 0 or k == x.size - 1:
        return float(x[k])
    x3, y3 = x[k - 1:k + 2], y[k - 1:k + 2]
    a, b, _ = np.polyfit(x3, y3, 2)
    return float(-b / (2 * a)) if a > 0 else float(x[k])


def sweep_report(scenario: str, offsets_deg: FloatArray, passive: dict[str, float],
                 active: list[dict[str, float]], reference: dict[str, float], reference_offset_deg: float,
                 limits_ok: list[bool], duration_s: float) -> dict:
    """Fig. 24 curves and optima from per-offset metrics (pure)."""
    acc = np.array([ratios(m, passive)["zs_acc_rms"] for m in active])
    tyre = np.array([ratios(m, passive)["tire_force_dyn_rms"] for m in active])
    power = np.array([m["power_avg_w"] for m in active])
    power_norm = power / reference["power_avg_w"] if reference["power_avg_w"] > 0 else np.full(power.size, math.nan)
    k = int(np.argmin(acc))
    return {
        "scenario": scenario,
        "duration_s": duration_s,
        "offsets_deg": offsets_deg.tolist(),
        "zs_acc_rms_ratio": acc.tolist(),
        "tire_force_dyn_rms_ratio": tyre.tolist(),
        "power_avg_w": power.tolist(),
        "power_avg_norm": power_norm.tolist(),
        "reference_offset_deg": reference_offset_deg,
        "reference_power_avg_w": reference["power_avg_w"],
        "optimum_offset_deg": float(offsets_deg[k]),
        "optimum_offset_interp_deg": parabolic_minimum(offsets_deg, acc),
        "optimum_by_metric_deg": {"zs_acc_rms": float(offsets_deg[k]),
                                  "tire_force_dyn_rms": float(offsets_deg[int(np.argmin(tyre))]),
                                  "power_avg": float(offsets_deg[int(np.argmin(power))])},
        "at_optimum": {"zs_acc_rms_ratio": float(acc[k]), "tire_force_dyn_rms_ratio": float(tyre[k]),
                       "power_avg_w": float(power[k])},
        "limits_respected": bool(all(limits_ok)),
        "paper": PAPER_SWEEP,
    }


def run_sweep(req: RunRequest, offsets_deg: FloatArray) -> tuple[dict, dict[float, mil.ClosedLoopRun]]:
    """Passive once, SAVGS at every offset (plus the 90 deg power reference if not swept)."""
    rig = build_rig(req)
    lo, hi = rig.corner.params.sl_range_deg
    if offsets_deg.size == 0 or offsets_deg.min() < lo or offsets_deg.max() > hi:
        raise UserError(f"--offsets must lie in the SL range [{lo:g}, {hi:g}] deg of corner {rig.corner.name}")
    reference_offset = rig.corner.params.nominal_offset_deg  # Fig. 24: power normalised by the 90 deg case
    passive_run = mil.run_passive(rig.corner, rig.actuator, rig.inputs)
    load = rig.corner.static_tyre_load_n
    passive = run_metrics(passive_run.out, load)
    runs = {}
    with progress.bar(f"sweep: {req.scenario} at each Δθ_e", total=offsets_deg.size, unit="run") as shown:
        for off in offsets_deg:
            shown.set_postfix_str(f"{off:.1f} deg")
            runs[float(off)] = savgs_at_offset(rig, float(off))
            shown.update()
    swept = [off for off in runs if abs(off - reference_offset) <= OFFSET_MATCH_DEG]
    reference_run = runs[swept[0]] if swept else savgs_at_offset(rig, reference_offset)
    active = [run_metrics(runs[float(off)].out, load) for off in offsets_deg]
    max_cmd = FirmwareController(rig.artifact, rig.corner, rig.firmware).max_speed_rad_s
    limits_ok = [mil.limits_respected(r.out, r.setup.dv, r.commands_rad_s, max_cmd) for r in runs.values()]
    report = sweep_report(req.scenario, offsets_deg, passive, active, run_metrics(reference_run.out, load),
                          reference_offset, limits_ok, passive_run.duration_s)
    wall = passive_run.wall_s + sum(r.wall_s for r in runs.values())
    report["realtime_factor"] = passive_run.duration_s * (1 + len(runs)) / wall
    return report, runs
