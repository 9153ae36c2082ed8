"""§2.2.1: the linear damping coefficient that best represents the nonlinear damper.

The passive nonlinear quarter car is run over the random roads A–C; the PSDs of sprung
acceleration, dynamic suspension deflection and dynamic tyre deflection are compared on
200 log-spaced frequencies in 0.3–50 Hz with those of the eq. 7 linear model driven by the
same road-velocity PSD, and the damper coefficient c (at the damper, c_eq = c R_SD²)
minimising the equally weighted sum of squared errors is returned. Errors are taken on
log10 of the PSDs, so the three outputs (of very different magnitudes) weigh equally, as
the paper asks.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.optimize import minimize_scalar
from scipy.signal import decimate, welch

from firmware_model.linear_model import IO_DLS, IO_DLT, IO_ZS_DDOT, IV_ZR_DOT, frequency_response, quarter_car
from firmware_model.vehicle import CornerDesign
from savgs import mil
from sim_bridge import plant
from sim_bridge.actuator import ActuatorParams
from sim_bridge.scenarios import Scenario, scenario_inputs

FIT_BAND_HZ = (0.3, 50.0)      # §2.2.1
FIT_POINTS = 200               # §2.2.1
DECIMATION = 20                # 4 kHz plant -> 200 Hz, above twice the 50 Hz band top
WELCH_SEGMENT_S = 20.0         # 0.05 Hz resolution, fine enough at 0.3 Hz
SEARCH_RANGE_N_S_M = (1000.0, 40000.0)
PLANT_STEP_S = 2.5e-4


@dataclasses.dataclass(frozen=True)
class DamperFit:
    damping_n_s_m: float
    cost: float
    freqs_hz: np.ndarray


def _psd(x: np.ndarray, fs_hz: float, freqs_hz: np.ndarray) -> np.ndarray:
    f, p = welch(x, fs=fs_hz, nperseg=int(WELCH_SEGMENT_S * fs_hz))
    return np.interp(freqs_hz, f, p)


def fit_linear_damping(corner: CornerDesign, actuator: ActuatorParams, roads: list[Scenario],
                       duration_s: float) -> DamperFit:
    freqs = np.geomspace(*FIT_BAND_HZ, FIT_POINTS)
    fs = 1.0 / (PLANT_STEP_S * DECIMATION)
    measured = []
    for road in roads:
        inputs = scenario_inputs(road, PLANT_STEP_S, duration_s)
        out = mil.run_passive(corner, actuator, inputs).out
        road_vel_down = -inputs.height_rate_m_s[0:-1:2]  # paper frame: ż_r positive down
        signals = [out[:, plant.OUT_ZS_ACC], out[:, plant.OUT_TRAVEL], out[:, plant.OUT_TYRE_DEFL], road_vel_down]
        dec = [decimate(s - s.mean(), DECIMATION, ftype="fir") for s in signals]
        measured.append([_psd(d, fs, freqs) for d in dec])

    base = corner.linear_params()
    omega = 2 * np.pi * freqs

    def cost(c_n_s_m: float) -> float:
        lin = dataclasses.replace(base, c_eq_n_s_m=c_n_s_m * corner.r_sd ** 2)
        h = frequency_response(quarter_car(lin), omega)  # (n_freq, outputs, inputs)
        total = 0.0
        for s_acc, s_dls, s_dlt, s_in in measured:
            for idx, s_out in ((IO_ZS_DDOT, s_acc), (IO_DLS, s_dls), (IO_DLT, s_dlt)):
                model = np.abs(h[:, idx, IV_ZR_DOT]) ** 2 * s_in
                total += float(np.sum((np.log10(model) - np.log10(s_out)) ** 2))
        return total

    res = minimize_scalar(cost, bounds=SEARCH_RANGE_N_S_M, method="bounded", options={"xatol": 1.0})
    return DamperFit(float(res.x), float(res.fun), freqs)
