"""The readings study of the paper's §3 (eq. 7, 12, 18, 20–22): each way the printed text can be
read, synthesised and measured on Table 1 at MIL, and checked against the §3.6.2 statements.

One job: from the shipped ``config/controller.yaml`` build one ``HinfConfig`` per reading
(``Reading`` fields, the W_z1/M realisation, the regularisation), synthesise it
(``savgs.fidelity``), run the bump and the load transfer with peak limits (Table 1), time the
SL's return to its command after the bump, and compute the §3.6.2 statements from the
project's own SVD and Bode data (``firmware_model.hinf.svd_data`` / ``bode_data``). A second
part, ``required_weights``, asks what the paper's Table 1 would need: it scales one weight at a
time away from the print and reports the Table 1 ratios it buys, and what it costs on roads
A–C (Table 2 ratios, average power) and in actuator demand (RMS and peak SL speed command).
Pure below ``run_readings`` / ``run_required``; the command (``savgs readings``) writes files.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from firmware_model.alpha import alpha_at_offset
from firmware_model.artifact import ControllerArtifact
from firmware_model.discretise import DiscretisationConfig
from firmware_model.hinf import (
    PHYS_CMD,
    PHYS_FORCE,
    PHYS_ROAD,
    PHYS_ZLIN,
    PHYS_ZS_DDOT,
    HinfConfig,
    bode_data,
    closed_loop_physical,
    svd_data,
)
from firmware_model.linear_model import IO_ZS_DDOT, IV_FZS, IV_ZLIN_DOT, dc_gain, frequency_response, quarter_car
from savgs import fidelity, mil
from savgs.paper import PAPER_POWER_W, PAPER_TABLE1, PAPER_TABLE2
from sim_bridge.scenarios import load_scenario

# --- §3.6.2 statements (the paper's words, as numbers) ----------------------------------------

TRACKING_DOMINANCE_HZ = 0.6        # "exogenous SL position command ... dominate only below 0.6 Hz"
DIRECTION_BAND_HZ = (0.7, 30.0)    # "In the 0.7–30 Hz range, the main input direction transitions ..."
ROAD_SHARE_AT_LOW = 0.75           # "... from 75 % vertical road velocity and 25 % external force"
FORCE_SHARE_AT_HIGH = 1.0          # "... to 100 % external force"
ZS_SHARE_AT_LOW = 0.75             # "main output direction from 75 % sprung mass acceleration ..."
ZS_SHARE_AT_HIGH = 1.0             # "... to 100 % sprung mass acceleration"
KAPPA_BAND_HZ = (0.1, 100.0)       # "reduce the condition number in the 0.1–100 Hz range ..."
KAPPA_REDUCTION_DECADES = (3.0, 5.0)   # "... by 3–5 orders of magnitude"
LOAD_CHECK_HZ = (1.0, 2.5)         # §3.6.2 / Fig. 18: load transfer reduced below ~3 Hz; 2.5 Hz = the event
ROAD_CHECK_HZ = (2.0, 5.0)         # road disturbances reduced below the wheel hop (~10 Hz)

# Agreement tolerances: how far our figure may sit from the paper's words and still "agree".
DOMINANCE_RTOL = 0.25              # crossover within ±25 % of 0.6 Hz
SHARE_ATOL = 0.15                  # a 75 % share read off Fig. 16 by eye: ±15 points
SIGNIFICANT_REDUCTION_DB = -3.0    # "significant reduction": at least 3 dB down
DC_GAIN_ATOL = 1e-3                # "no steady-state error"

# --- MIL figures ------------------------------------------------------------------------------

TABLE1_CASES = (("bump", "peak"), ("load_transfer", "peak"))   # the Table 1 cells the study targets
ROADS = ("road_a", "road_b", "road_c")
ROAD_LIMITS = "continuous"         # §4.2.2
RETURN_BAND_DEG = 1.0              # acceptance: back within 1 deg of the command ...
RETURN_LIMIT_S = 2.0               # ... within 2 s of the bump's end
EVENT_END_REL = 1e-3               # the event ends when road rate and force fall below 0.1 % of peak


@dataclass(frozen=True)
class Variant:
    """One reading: a name, the text it reads, and how it changes the shipped configuration."""

    name: str
    question: str
    reading: str
    apply: Callable[[HinfConfig], HinfConfig]


def _reading(**changes: object) -> Callable[[HinfConfig], HinfConfig]:
    return lambda cfg: dataclasses.replace(cfg, reading=dataclasses.replace(cfg.reading, **changes))


def _regularisation(fraction: float | None, actuator_fraction: float | None) -> Callable[[HinfConfig], HinfConfig]:
    """Noise inputs at ``fraction`` of the §4.1 specs and the actuator disturbance at
    ``actuator_fraction`` of the maximum equivalent speed (None: keep the shipped value)."""
    def apply(cfg: HinfConfig) -> HinfConfig:
        reg = cfg.regularisation
        return dataclasses.replace(cfg, regularisation=dataclasses.replace(
            reg, fraction=reg.fraction if fraction is None else fraction,
            actuator_fraction=reg.actuator_fraction if actuator_fraction is None else actuator_fraction))
    return apply


def _same(cfg: HinfConfig) -> HinfConfig:
    return cfg


def variants(shipped: HinfConfig) -> tuple[Variant, ...]:
    """The readings of issue 14 item 1, each against the shipped configuration."""
    other_tracking = "shared_integrator" if shipped.tracking_weight_realisation == "lag_after_m" else "lag_after_m"
    return (
        Variant("shipped", "-", "config/controller.yaml as shipped", _same),
        Variant("ww_swap_12", "which input W_w1..3 scale", "W_w1 = 0.02 on ż_r, W_w2 = 0.25 on z_lin^e (eq. 6 order)",
                _reading(input_weight_targets=("road_velocity", "zlin_command", "load_force"))),
        Variant("ww3_per_axle", "units of W_w3", "W_w3 = 1000 N per axle: 500 N on the corner's F_zs",
                _reading(load_force_scale=0.5)),
        Variant("ww3_event", "units of W_w3", "W_w3 in units of the event: 1000 × 2.132 N (the 2132 N pulse)",
                _reading(load_force_scale=2.132)),
        Variant("fzs_between_masses", "how F_zs enters eq. 7", "F_zs inside the suspension (−1/m_u on the wheel)",
                _reading(load_force_entry="between_masses")),
        Variant("wz1_" + other_tracking, "realisation of M and W_z1", f"W_z1/M realised as {other_tracking}",
                lambda cfg: dataclasses.replace(cfg, tracking_weight_realisation=other_tracking)),
        Variant("reg_0.001", "regularisation", "noise/actuator inputs at 0.1 % of spec", _regularisation(0.001, 0.001)),
        Variant("reg_0.01", "regularisation", "noise/actuator inputs at 1 % of spec", _regularisation(0.01, 0.01)),
        Variant("reg_0.1", "regularisation", "noise/actuator inputs at 10 % of spec", _regularisation(0.1, 0.1)),
        Variant("reg_sigma", "regularisation", "noise/actuator inputs at the §4.1 σ = spec/3",
                _regularisation(1.0 / 3.0, 1.0 / 3.0)),
        Variant("reg_1", "regularisation", "noise/actuator inputs at 100 % of spec", _regularisation(1.0, 1.0)),
        Variant("act_0.01", "regularisation", "actuator input at 1 % of max speed (Fig. 12 A_1)",
                _regularisation(None, 0.01)),
        Variant("act_0.06", "regularisation", "actuator input at 6 % of max speed (Fig. 12 A_2)",
                _regularisation(None, 0.06)),
        Variant("noise_0.01", "regularisation", "noise inputs at 1 % of spec", _regularisation(0.01, None)),
        Variant("tyre_damping_0", "tyre damping", "synthesis model without tyre damping (c_f = 0)",
                _reading(tyre_damping_n_s_m=0.0)),
    )


# --- §3.6.2 statements from the SVD / Bode data ---------------------------------------------------

def _at(f_hz: np.ndarray, values: np.ndarray, f0: float) -> float:
    return float(np.interp(math.log10(f0), np.log10(f_hz), values))


def statements(ctrl: fidelity.Controller) -> dict[str, dict[str, object]]:
    """Each §3.6.2 statement: our figure(s), the paper's, and whether they agree."""
    svd = svd_data(ctrl.design, ctrl.linear, ctrl.cfg)
    f = svd["frequency_hz"]
    ind = svd["open_loop_weighted.input_directions"][:, :, 0]     # (f, [cmd, road, force]) of path 1
    outd = svd["open_loop_weighted.output_directions"][:, :, 0]   # (f, [e, z̈_s, Δl_t, z_lin, u])
    cmd_dominates = ind[:, PHYS_CMD] > 0.5
    above = np.flatnonzero(~cmd_dominates)
    crossover = float(f[above[0]]) if above.size else float(f[-1])
    lo, hi = DIRECTION_BAND_HZ
    road_lo, force_lo = _at(f, ind[:, PHYS_ROAD], lo), _at(f, ind[:, PHYS_FORCE], lo)
    force_hi = _at(f, ind[:, PHYS_FORCE], hi)
    zs_lo, zs_hi = _at(f, outd[:, PHYS_ZS_DDOT], lo), _at(f, outd[:, PHYS_ZS_DDOT], hi)
    band = (f >= KAPPA_BAND_HZ[0]) & (f <= KAPPA_BAND_HZ[1])
    reduction = np.log10(svd["open_loop_unweighted.condition"][band] / svd["open_loop_weighted.condition"][band])
    bode = bode_data(ctrl.design, ctrl.linear, ctrl.cfg)
    fb = bode["frequency_hz"]

    def change_db(out_i: int, in_i: int, f0: float) -> float:
        ratio = bode["closed_loop_mag"][:, out_i, in_i] / bode["open_loop_mag"][:, out_i, in_i]
        return 20.0 * math.log10(_at(fb, ratio, f0))

    load_db = [change_db(PHYS_ZS_DDOT, PHYS_FORCE, f0) for f0 in LOAD_CHECK_HZ]
    road_db = [change_db(PHYS_ZS_DDOT, PHYS_ROAD, f0) for f0 in ROAD_CHECK_HZ]
    dc = float(dc_gain(closed_loop_physical(ctrl.design, ctrl.linear, ctrl.cfg))[PHYS_ZLIN, PHYS_CMD])
    return {
        "tracking_dominates_below_hz": {
            "ours": crossover, "paper": TRACKING_DOMINANCE_HZ,
            "agrees": abs(crossover / TRACKING_DOMINANCE_HZ - 1.0) <= DOMINANCE_RTOL},
        "input_direction_0.7hz_road_force": {
            "ours": [road_lo, force_lo], "paper": [ROAD_SHARE_AT_LOW, 1.0 - ROAD_SHARE_AT_LOW],
            "agrees": abs(road_lo - ROAD_SHARE_AT_LOW) <= SHARE_ATOL},
        "input_direction_30hz_force": {
            "ours": force_hi, "paper": FORCE_SHARE_AT_HIGH, "agrees": force_hi >= FORCE_SHARE_AT_HIGH - SHARE_ATOL},
        "output_direction_zs_0.7hz_30hz": {
            "ours": [zs_lo, zs_hi], "paper": [ZS_SHARE_AT_LOW, ZS_SHARE_AT_HIGH],
            "agrees": abs(zs_lo - ZS_SHARE_AT_LOW) <= SHARE_ATOL and zs_hi >= ZS_SHARE_AT_HIGH - SHARE_ATOL},
        "condition_number_reduction_decades": {
            "ours": [float(reduction.min()), float(reduction.max())], "paper": list(KAPPA_REDUCTION_DECADES),
            "agrees": bool(np.median(reduction) >= KAPPA_REDUCTION_DECADES[0] - 1.0
                           and np.median(reduction) <= KAPPA_REDUCTION_DECADES[1] + 1.0)},
        "load_to_zs_change_db_1hz_2.5hz": {
            "ours": load_db, "paper": "significant reduction below ~3 Hz",
            "agrees": all(v <= SIGNIFICANT_REDUCTION_DB for v in load_db)},
        "road_to_zs_change_db_2hz_5hz": {
            "ours": road_db, "paper": "significant reduction below ~10 Hz",
            "agrees": all(v <= SIGNIFICANT_REDUCTION_DB for v in road_db)},
        "tracking_dc_gain": {"ours": dc, "paper": 1.0, "agrees": abs(dc - 1.0) <= DC_GAIN_ATOL},
    }


# --- MIL figures --------------------------------------------------------------------------------

@dataclass
class PassiveCache:
    """Passive runs depend only on the scenario: run each once per study."""

    runs: dict[tuple[str, str], mil.PlantRun] = dataclasses.field(default_factory=dict)

    def event(self, rig: fidelity.Rig, artifact: ControllerArtifact, scenario: str, limits: str,
              duration_s: float | None = None) -> fidelity.EventRun:
        run = fidelity.run_event(rig, artifact, scenario, limits, duration_s,
                                 passive=self.runs.get((scenario, limits)))
        self.runs[(scenario, limits)] = run.passive
        return run


def _demand(run: fidelity.EventRun) -> dict[str, float]:
    cmd = run.savgs.commands_rad_s
    return {"sl_speed_cmd_rms_rad_s": float(np.sqrt(np.mean(cmd ** 2))),
            "sl_speed_cmd_peak_rad_s": float(np.max(np.abs(cmd))),
            "power_avg_w": run.savgs_metrics["power_avg_w"], "power_peak_w": run.savgs_metrics["power_peak_w"]}


def table1_figures(rig: fidelity.Rig, ctrl: fidelity.Controller, cache: PassiveCache) -> dict[str, object]:
    """z̈_s RMS ratio (and the other Table 1 rows) for the bump and load transfer, peak limits,
    plus the SL's return time after each event and the actuator demand."""
    out: dict[str, object] = {}
    for scenario, limits in TABLE1_CASES:
        run = cache.event(rig, ctrl.artifact, scenario, limits)
        ret = fidelity.return_time_s(run, rig.corner, RETURN_BAND_DEG, EVENT_END_REL)
        out[scenario] = {"ratio": run.ratio, "paper": PAPER_TABLE1[scenario][limits],
                         "sl_return_s": None if math.isinf(ret) else ret,
                         "sl_offset_end_deg": float(fidelity.sl_offset_deg(run, rig.corner)[-1]),
                         "limits_respected": run.limits_respected, "demand": _demand(run)}
    return out


def road_figures(rig: fidelity.Rig, ctrl: fidelity.Controller, cache: PassiveCache,
                 duration_s: float | None) -> dict[str, object]:
    """Table 2 ratios, power and actuator demand on roads A–C (continuous limits)."""
    out: dict[str, object] = {}
    for road in ROADS:
        run = cache.event(rig, ctrl.artifact, road, ROAD_LIMITS, duration_s)
        out[road] = {"ratio": run.ratio, "paper": PAPER_TABLE2[road], "paper_power_w": PAPER_POWER_W[road],
                     "demand": _demand(run), "limits_respected": run.limits_respected}
    return out


def design_figures(ctrl: fidelity.Controller) -> dict[str, object]:
    poles = closed_loop_physical(ctrl.design, ctrl.linear, ctrl.cfg).poles()
    return {"gamma_best": ctrl.design.gamma_best, "gamma": ctrl.design.gamma_synthesis,
            "order": ctrl.design.controller.n_states, "discrete_stable": ctrl.discrete.stable,
            "slowest_closed_loop_pole_rad_s": float(poles.real.max())}


def run_readings(rig: fidelity.Rig, shipped: HinfConfig, dcfg: DiscretisationConfig,
                 names: tuple[str, ...] | None = None) -> list[dict[str, object]]:
    """One row per reading: design figures, §3.6.2 statements and Table 1 MIL figures."""
    cache = PassiveCache()
    rows = []
    for v in variants(shipped):
        if names is not None and v.name not in names:
            continue
        ctrl = fidelity.build_controller(v.apply(shipped), dcfg, rig.corner, f"reading {v.name}")
        rows.append({"name": v.name, "question": v.question, "reading": v.reading, **design_figures(ctrl),
                     "statements": statements(ctrl), "table1": table1_figures(rig, ctrl, cache)})
    return rows


# --- What the paper's Table 1 would need --------------------------------------------------------

REQUIRED_FACTORS = (2.0, 4.0, 8.0)   # each weight scaled away from the print by these factors


def _scale_ww3(k: float) -> Callable[[HinfConfig], HinfConfig]:
    return _reading(load_force_scale=k)


def _scale_wz2(k: float) -> Callable[[HinfConfig], HinfConfig]:
    def apply(cfg: HinfConfig) -> HinfConfig:
        ow = cfg.output_weights
        wz2 = dataclasses.replace(ow.sprung_acceleration, gain=ow.sprung_acceleration.gain * k)
        return dataclasses.replace(cfg, output_weights=dataclasses.replace(ow, sprung_acceleration=wz2))
    return apply


REQUIRED_WEIGHTS: dict[str, tuple[str, Callable[[float], Callable[[HinfConfig], HinfConfig]]]] = {
    "W_w3": ("load-transfer input weight (eq. 20: 1000 N)", _scale_ww3),
    "W_z2": ("sprung-acceleration output weight (eq. 22: 1/0.9)", _scale_wz2),
}


def run_required(rig: fidelity.Rig, shipped: HinfConfig, dcfg: DiscretisationConfig,
                 factors: tuple[float, ...] = REQUIRED_FACTORS, road_duration_s: float | None = None
                 ) -> list[dict[str, object]]:
    """Each weight of REQUIRED_WEIGHTS scaled by each factor (1 = the shipped print): Table 1,
    roads A–C and actuator demand."""
    cache = PassiveCache()
    rows = []
    for weight, (what, scaler) in REQUIRED_WEIGHTS.items():
        for k in (1.0, *factors):
            if k == 1.0 and rows:
                continue  # the shipped controller is measured once
            ctrl = fidelity.build_controller(scaler(k)(shipped), dcfg, rig.corner, f"{weight} x{k:g}")
            rows.append({"weight": weight if k != 1.0 else "shipped", "what": what, "factor": k,
                         **design_figures(ctrl), "table1": table1_figures(rig, ctrl, cache),
                         "roads": road_figures(rig, ctrl, cache, road_duration_s)})
    return rows


# --- What the load transfer ratio asks of the actuator (harmonic, linear eq. 7) --------------------

def requirement_ratios(rows: list[dict]) -> tuple[float, ...]:
    """The load-transfer ratios worth asking about: the first row's (the shipped reading), the
    best any reading reached, and the paper's."""
    measured = [r["table1"]["load_transfer"]["ratio"]["zs_acc_rms"] for r in rows]
    return (*((measured[0], min(measured)) if measured else ()), PAPER_TABLE1["load_transfer"]["peak"]["zs_acc_rms"])


def load_transfer_requirement(rig: fidelity.Rig, ratios_wanted: tuple[float, ...]) -> dict[str, object]:
    """SL motion that would bring the load transfer's z̈_s down to each wanted ratio.

    Harmonic estimate on eq. 7 at the event's frequency: z̈_s = G_F F + G_v ż_lin, and the
    smallest ż_lin that leaves |z̈_s| = r |G_F F| (best phase) is (1 − r)|G_F F|/|G_v|. It is
    converted to SL speed and angle amplitude with α at the event's command angle (eq. 24) and
    set against the actuator's speed limit (firmware max_sl_speed_rad_s, Table A.4's 137 rpm) and the angle
    headroom from the command to the SL range limit."""
    scenario = load_scenario(rig.scenarios_path, "load_transfer")
    pulse = scenario.spec.load
    offset_deg = scenario.spec.theta_e_offset_deg
    omega = 2.0 * math.pi * pulse.frequency_hz
    h = frequency_response(quarter_car(rig.corner.linear_params()), np.array([omega]))[0]
    g_force, g_speed = abs(h[IO_ZS_DDOT, IV_FZS]), abs(h[IO_ZS_DDOT, IV_ZLIN_DOT])
    alpha = alpha_at_offset(rig.corner, 0.0, offset_deg)
    speed_cap = rig.firmware.max_sl_speed_rad_s
    lo_deg, hi_deg = rig.corner.params.sl_range_deg
    rows = []
    for r in ratios_wanted:
        zlin_dot = (1.0 - r) * g_force * pulse.amplitude_n / g_speed
        sl_speed = zlin_dot / alpha
        rows.append({"ratio": r, "zlin_dot_amplitude_m_s": zlin_dot, "sl_speed_amplitude_rad_s": sl_speed,
                     "sl_angle_amplitude_deg": math.degrees(sl_speed / omega),
                     "speed_vs_limit": sl_speed / speed_cap})
    return {"frequency_hz": pulse.frequency_hz, "amplitude_n": pulse.amplitude_n, "command_offset_deg": offset_deg,
            "alpha_m_per_rad": alpha, "speed_limit_rad_s": speed_cap,
            "angle_headroom_deg": [offset_deg - lo_deg, hi_deg - offset_deg], "rows": rows}


# --- Rendering ----------------------------------------------------------------------------------

def _seconds(value: float | None) -> str:
    return "never (in the run)" if value is None else f"{value:.2f}"


def _mark(ok: object) -> str:
    return "yes" if ok else "no"


def render_markdown(readings: list[dict], required: list[dict] | None, requirement: dict | None = None) -> str:
    """The readings table (and the required-weights table) as markdown (pure)."""
    p1 = PAPER_TABLE1
    lines = ["## Readings of §3 measured on Table 1 (MIL, peak limits, z̈_s RMS ratio)", "",
             f"Paper: bump {p1['bump']['peak']['zs_acc_rms']:.3f}, load transfer "
             f"{p1['load_transfer']['peak']['zs_acc_rms']:.3f}. SL return: seconds after the bump until "
             f"|θ_SL − θ_e| stays ≤ {RETURN_BAND_DEG:g} deg (acceptance ≤ {RETURN_LIMIT_S:g} s). §3.6.2 columns: "
             "does our SVD/Bode figure agree with the paper's sentence (figure in brackets).", "",
             "| reading | question | γ | slowest CL pole [rad/s] | bump | load transfer | SL return after bump [s] "
             "| cmd dominates < 0.6 Hz | 0.7 Hz input 75 % road | 30 Hz input 100 % force | output z̈_s 75→100 % "
             "| κ reduced 3–5 dec | F_zs→z̈_s 1 / 2.5 Hz [dB] | ż_r→z̈_s 2 / 5 Hz [dB] |",
             "|" + "---|" * 14]
    for r in readings:
        s, t = r["statements"], r["table1"]
        dom, inp = s["tracking_dominates_below_hz"], s["input_direction_0.7hz_road_force"]
        hi, outd = s["input_direction_30hz_force"], s["output_direction_zs_0.7hz_30hz"]
        kap, load, road = (s["condition_number_reduction_decades"], s["load_to_zs_change_db_1hz_2.5hz"],
                           s["road_to_zs_change_db_2hz_5hz"])
        lines.append(
            f"| {r['name']} | {r['question']} | {r['gamma_best']:.3f} | {r['slowest_closed_loop_pole_rad_s']:.4f} "
            f"| {t['bump']['ratio']['zs_acc_rms']:.3f} | {t['load_transfer']['ratio']['zs_acc_rms']:.3f} "
            f"| {_seconds(t['bump']['sl_return_s'])} "
            f"| {_mark(dom['agrees'])} ({dom['ours']:.2f} Hz) "
            f"| {_mark(inp['agrees'])} ({100 * inp['ours'][0]:.0f}/{100 * inp['ours'][1]:.0f} %) "
            f"| {_mark(hi['agrees'])} ({100 * hi['ours']:.0f} %) "
            f"| {_mark(outd['agrees'])} ({100 * outd['ours'][0]:.0f}→{100 * outd['ours'][1]:.0f} %) "
            f"| {_mark(kap['agrees'])} ({kap['ours'][0]:.1f}–{kap['ours'][1]:.1f}) "
            f"| {_mark(load['agrees'])} ({load['ours'][0]:+.1f} / {load['ours'][1]:+.1f}) "
            f"| {_mark(road['agrees'])} ({road['ours'][0]:+.1f} / {road['ours'][1]:+.1f}) |")
    lines += ["", "Readings:", ""] + [f"- `{r['name']}`: {r['reading']}" for r in readings]
    if required:
        lines += ["", "## What Table 1 would need: one weight scaled away from the print", "",
                  "Table 1 with peak limits; roads A–C with continuous limits (z̈_s RMS ratio, average power); "
                  "actuator demand = RMS / peak SL speed command on road C and in the bump.", "",
                  "| weight | factor | γ | bump | load transfer | road A | road B | road C | P_avg A/B/C [W] "
                  "| ΔF_tz RMS A/B/C | cmd RMS road C [rad/s] | cmd peak bump [rad/s] |", "|" + "---|" * 12]
        for r in required:
            t, rd = r["table1"], r["roads"]
            lines.append(
                f"| {r['weight']} | {r['factor']:g} | {r['gamma_best']:.3f} | {t['bump']['ratio']['zs_acc_rms']:.3f} "
                f"| {t['load_transfer']['ratio']['zs_acc_rms']:.3f} "
                + "".join(f"| {rd[k]['ratio']['zs_acc_rms']:.3f} " for k in ROADS)
                + "| " + "/".join(f"{rd[k]['demand']['power_avg_w']:.0f}" for k in ROADS) + " "
                + "| " + "/".join(f"{rd[k]['ratio']['tire_force_dyn_rms']:.3f}" for k in ROADS) + " "
                + f"| {rd['road_c']['demand']['sl_speed_cmd_rms_rad_s']:.2f} "
                f"| {t['bump']['demand']['sl_speed_cmd_peak_rad_s']:.2f} |")
        paper2 = PAPER_TABLE2
        lines += ["", "Paper: roads A/B/C z̈_s RMS " + "/".join(f"{paper2[k]['zs_acc_rms']:.3f}" for k in ROADS)
                  + ", power " + "/".join(f"{PAPER_POWER_W[k]:.0f}" for k in ROADS) + " W."]
    if requirement:
        q = requirement
        lines += ["", f"## What a load-transfer ratio asks of the SL (harmonic, eq. 7, {q['frequency_hz']:g} Hz, "
                      f"{q['amplitude_n']:.0f} N)", "",
                  f"α at the {q['command_offset_deg']:g} deg command {1e3 * q['alpha_m_per_rad']:.2f} mm/rad; speed "
                  f"limit {q['speed_limit_rad_s']:.2f} rad/s; range headroom {q['angle_headroom_deg'][0]:g} deg down, "
                  f"{q['angle_headroom_deg'][1]:g} deg up.", "",
                  "| z̈_s ratio | ż_lin amplitude [m/s] | SL speed amplitude [rad/s] | × speed limit "
                  "| SL angle amplitude [deg] |", "|---|---|---|---|---|"]
        lines += [f"| {r['ratio']:.3f} | {r['zlin_dot_amplitude_m_s']:.3f} | {r['sl_speed_amplitude_rad_s']:.1f} "
                  f"| {r['speed_vs_limit']:.2f} | {r['sl_angle_amplitude_deg']:.0f} |" for r in q["rows"]]
    return "\n".join(lines) + "\n"
