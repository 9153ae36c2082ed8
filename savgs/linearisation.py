"""Numerical linearisation of the nonlinear plant and the Fig. 6 / Fig. 10 gain-error maps (§2.2.4, §2.3).

One job: linearise ``sim_bridge.plant`` by central finite differences of its right-hand side
at the equilibria with the SL held at θ_SL = θ^(ne) + Δθ (θ^(ne) = θ_min + 90 deg), and
compare, over frequency, the gains of two candidate controller models against these
*updated* linearisations:

* Fig. 6 — the *conventional* model: the same numerical linearisation taken once, at
  Δθ = 0 (the paper's "nominal linearized model");
* Fig. 10 — the *energy-based* model of eq. 7 with the nominal parameters
  (``corner.linear_params()``) and its input ż_lin = α(Δθ)·θ̇_SL, α from the exact kinematics
  (eq. 5) at the trim of that SL angle (the α⁻¹ block of Fig. 7, evaluated exactly).

The actuator is neglected as in the paper's §2.1 option (b): the unlocked plant with the SL
speed x[X_W_SL] taken as the input θ̇_SL and the SL's own acceleration row ignored; θ_SL is a
state. The damper is replaced by the paper's linear fit (§2.2.1: 9940 N s/m at the damper,
``linear_damping_n_s_m``) because the paper's linear models use it; the piecewise map has a
24240 N s/m slope at rest, which is not what any linear model of the paper represents.

Linear model (paper conventions, z DOWN): states [z_s, ż_s, θ_LW, θ̇_LW, θ_SL, h_r] with
h_r the road height (UP, as the plant takes it); inputs v = [ż_r, F_zs, θ̇_SL] (ż_r and F_zs
along z, i.e. down); outputs o = [z̈_s, Δl_s, Δl_t] with Δl_s the wheel travel (extension +)
and Δl_t = z_r − z_u the dynamic tyre deflection (extension +), as eq. 6.

Error metric of Figs. 6/10: | |G_model(jω)| − |G_updated(jω)| | / |G_updated(jω)|.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from firmware_model import geometry as geo
from firmware_model.linear_model import IV_ZLIN_DOT, StateSpace, frequency_response, quarter_car
from firmware_model.vehicle import CornerDesign
from sim_bridge import plant
from sim_bridge.actuator import ActuatorParams

FloatArray = NDArray[np.float64]

NOMINAL_OFFSET_DEG = 90.0   # §2.2.3: θ^(ne) = θ_min + 90 deg, the nominal equilibrium of Figs. 6/10
SWEEP_HALF_SPAN_DEG = 80.0  # Figs. 6/10 span Δθ = −80 … +80 deg
SWEEP_STEP_DEG = 5.0        # fine enough to locate the ±30 / ±70 deg boundaries to a few deg
FREQ_MIN_HZ = 0.1           # Figs. 4–6/10 frequency axis: 0.1–50 Hz
FREQ_MAX_HZ = 50.0
FREQ_POINTS = 200           # §2.2.1 uses 200 log-spaced frequencies too
# Limit set used only to build the drive vector (the drive rows are never evaluated here).
LIMIT_SET_UNUSED = "peak"

# Linear-model layout (see module docstring).
LIN_STATES = ("zs_m", "zs_dot_m_s", "theta_lw_rad", "theta_lw_dot_rad_s", "theta_sl_rad", "road_height_up_m")
LIN_INPUTS = ("zr_dot_m_s", "fzs_n", "theta_sl_dot_rad_s")
LIN_OUTPUTS = ("zs_ddot_m_s2", "dls_m", "dlt_m")
IN_ROAD, IN_FORCE, IN_SL = range(len(LIN_INPUTS))
# Central-difference steps: small against the ranges of interest (mm, mrad, N) and large
# against float64 round-off of the O(1e4 N) forces inside the RHS (truncation ~h², round-off
# ~1e-16/h: both ~1e-9 relative at these steps).
FD_STEP_STATE = (1e-6, 1e-6, 1e-6, 1e-6, 1e-6, 1e-6)  # m, m/s, rad, rad/s, rad, m
FD_STEP_INPUT = (1e-6, 1e-3, 1e-6)                    # m/s, N, rad/s


def sweep_offsets_deg() -> FloatArray:
    """Δθ grid of Figs. 6/10: −80 … +80 deg."""
    n = round(2 * SWEEP_HALF_SPAN_DEG / SWEEP_STEP_DEG) + 1
    return np.linspace(-SWEEP_HALF_SPAN_DEG, SWEEP_HALF_SPAN_DEG, n)


def frequency_grid_hz() -> FloatArray:
    return np.logspace(math.log10(FREQ_MIN_HZ), math.log10(FREQ_MAX_HZ), FREQ_POINTS)


def linear_damper_setup(corner: CornerDesign, actuator: ActuatorParams) -> plant.PlantSetup:
    """Unlocked plant (SL free to rotate) with the damper replaced by the §2.2.1 linear fit."""
    setup = plant.plant_setup(corner, actuator, LIMIT_SET_UNUSED, locked=False)
    pv = setup.pv.copy()
    for slot in (plant.PV_C1, plant.PV_C2, plant.PV_C3, plant.PV_C4):
        pv[slot] = corner.linear_damping_n_s_m
    return dataclasses.replace(setup, pv=pv)


@dataclass(frozen=True)
class Trim:
    """One equilibrium of the plant and the linear model about it."""

    offset_deg: float       # Δθ from θ^(ne)
    theta_sl_rad: float     # absolute SL angle
    x_eq: FloatArray        # full plant state at equilibrium
    alpha_m_per_rad: float  # eq. 5 at this trim (exact kinematics, actual wheel position)
    model: StateSpace       # numerical linearisation, inputs LIN_INPUTS, outputs LIN_OUTPUTS


def _reduced_rhs(setup: plant.PlantSetup, x_eq: FloatArray, s: FloatArray, v: FloatArray
                 ) -> tuple[FloatArray, FloatArray]:
    """ṡ and o of the reduced model at reduced state ``s`` and paper inputs ``v``."""
    x = x_eq.copy()
    x[plant.X_ZS], x[plant.X_VS], x[plant.X_TH_LW], x[plant.X_W_LW], x[plant.X_TH_SL] = s[:5]
    x[plant.X_W_SL] = v[IN_SL]
    height_rate_up = -v[IN_ROAD]  # ż_r is along z (down); the plant's road rate is up
    dx = np.zeros(plant.STATE_SIZE)
    out = np.zeros(plant.OUT_SIZE)
    plant._rhs(x, float(s[5]), float(height_rate_up), float(v[IN_FORCE]), 0.0, setup.pv, setup.lk, setup.dv,
               dx, out)
    s_dot = np.array([dx[plant.X_ZS], dx[plant.X_VS], dx[plant.X_TH_LW], dx[plant.X_W_LW], v[IN_SL],
                      height_rate_up])
    o = np.array([out[plant.OUT_ZS_ACC], out[plant.OUT_TRAVEL], -out[plant.OUT_TYRE_DEFL]])
    return s_dot, o


def linearise_at(setup: plant.PlantSetup, theta_sl_rad: float) -> tuple[FloatArray, StateSpace]:
    """Equilibrium with the SL held at ``theta_sl_rad`` and the central-difference [A B; C D] there."""
    x_eq = plant.equilibrium_state(setup, theta_sl_rad)
    s0 = np.array([x_eq[plant.X_ZS], x_eq[plant.X_VS], x_eq[plant.X_TH_LW], x_eq[plant.X_W_LW],
                   x_eq[plant.X_TH_SL], 0.0])
    v0 = np.zeros(len(LIN_INPUTS))
    n, m, p = s0.size, v0.size, len(LIN_OUTPUTS)
    a, b, c, d = np.zeros((n, n)), np.zeros((n, m)), np.zeros((p, n)), np.zeros((p, m))
    for i, h in enumerate(FD_STEP_STATE):
        e = np.zeros(n)
        e[i] = h
        fp, op = _reduced_rhs(setup, x_eq, s0 + e, v0)
        fm, om = _reduced_rhs(setup, x_eq, s0 - e, v0)
        a[:, i], c[:, i] = (fp - fm) / (2 * h), (op - om) / (2 * h)
    for j, h in enumerate(FD_STEP_INPUT):
        e = np.zeros(m)
        e[j] = h
        fp, op = _reduced_rhs(setup, x_eq, s0, v0 + e)
        fm, om = _reduced_rhs(setup, x_eq, s0, v0 - e)
        b[:, j], d[:, j] = (fp - fm) / (2 * h), (op - om) / (2 * h)
    return x_eq, StateSpace(a, b, c, d)


def trim_at_offset(setup: plant.PlantSetup, corner: CornerDesign, offset_deg: float) -> Trim:
    """The updated linearisation at θ_SL = θ^(ne) + Δθ (θ^(ne) from the nominal wheel position)."""
    theta = corner.theta_sl_from_offset(NOMINAL_OFFSET_DEG + offset_deg)
    x_eq, model = linearise_at(setup, theta)
    alpha = geo.installation(setup.lk, float(x_eq[plant.X_TH_LW]), theta)[2]
    return Trim(float(offset_deg), theta, x_eq, float(alpha), model)


def energy_model(corner: CornerDesign, alpha_m_per_rad: float) -> StateSpace:
    """Eq. 7 at the nominal parameters with its ż_lin input fed by α·θ̇_SL (inputs LIN_INPUTS)."""
    base = quarter_car(corner.linear_params())
    b, d = base.b.copy(), base.d.copy()
    b[:, IV_ZLIN_DOT] *= alpha_m_per_rad
    d[:, IV_ZLIN_DOT] *= alpha_m_per_rad
    return StateSpace(base.a, b, base.c, d)


def relative_gain_error(model: StateSpace, reference: StateSpace, omega_rad_s: FloatArray) -> FloatArray:
    """| |G_model| − |G_ref| | / |G_ref| per frequency, output and input (Figs. 6/10 metric)."""
    g_model = np.abs(frequency_response(model, omega_rad_s))
    g_ref = np.abs(frequency_response(reference, omega_rad_s))
    return np.abs(g_model - g_ref) / g_ref


@dataclass(frozen=True)
class ErrorMaps:
    """Figs. 6/10 data: error[Δθ, f, output, input] of each model against the updated linearisations."""

    offsets_deg: FloatArray
    freqs_hz: FloatArray
    alpha_m_per_rad: FloatArray
    conventional: FloatArray  # Fig. 6: linearisation at Δθ = 0
    energy: FloatArray        # Fig. 10: eq. 7 with ż_lin = α(Δθ) θ̇_SL


def error_maps(corner: CornerDesign, actuator: ActuatorParams, offsets_deg: FloatArray | None = None,
               freqs_hz: FloatArray | None = None) -> ErrorMaps:
    """Linearise at every Δθ and compare both candidate models (pure computation)."""
    offsets = sweep_offsets_deg() if offsets_deg is None else np.asarray(offsets_deg, dtype=float)
    freqs = frequency_grid_hz() if freqs_hz is None else np.asarray(freqs_hz, dtype=float)
    omega = 2 * math.pi * freqs
    setup = linear_damper_setup(corner, actuator)
    nominal = trim_at_offset(setup, corner, 0.0).model
    shape = (offsets.size, freqs.size, len(LIN_OUTPUTS), len(LIN_INPUTS))
    conventional, energy = np.zeros(shape), np.zeros(shape)
    alphas = np.zeros(offsets.size)
    for k, off in enumerate(offsets):
        trim = trim_at_offset(setup, corner, float(off))
        alphas[k] = trim.alpha_m_per_rad
        conventional[k] = relative_gain_error(nominal, trim.model, omega)
        energy[k] = relative_gain_error(energy_model(corner, trim.alpha_m_per_rad), trim.model, omega)
    return ErrorMaps(offsets, freqs, alphas, conventional, energy)


def worst_over_frequency(err: FloatArray, input_index: int) -> FloatArray:
    """Worst error over frequency and outputs of one input path, per Δθ."""
    return np.max(err[:, :, :, input_index], axis=(1, 2))


def accurate_range_deg(offsets_deg: FloatArray, worst: FloatArray, bound: float) -> tuple[float, float]:
    """The contiguous Δθ interval around 0 where ``worst`` stays ≤ ``bound`` (its end grid points)."""
    centre = int(np.argmin(np.abs(offsets_deg)))
    if worst[centre] > bound:
        return (math.nan, math.nan)
    lo = hi = centre
    while lo > 0 and worst[lo - 1] <= bound:
        lo -= 1
    while hi < offsets_deg.size - 1 and worst[hi + 1] <= bound:
        hi += 1
    return float(offsets_deg[lo]), float(offsets_deg[hi])


def summary(maps: ErrorMaps, bound: float) -> dict:
    """Per-model worst errors per path and the Δθ range within ``bound`` on the SL-speed path (JSON-ready)."""
    result: dict = {"bound_rel": bound, "offsets_deg": maps.offsets_deg.tolist(),
                    "alpha_m_per_rad": maps.alpha_m_per_rad.tolist(),
                    "freq_range_hz": [float(maps.freqs_hz[0]), float(maps.freqs_hz[-1])]}
    for name, err in (("conventional", maps.conventional), ("energy", maps.energy)):
        sl = worst_over_frequency(err, IN_SL)
        lo, hi = accurate_range_deg(maps.offsets_deg, sl, bound)
        result[name] = {
            "sl_speed_worst_rel": sl.tolist(),
            "sl_speed_range_within_bound_deg": [lo, hi],
            "road_worst_rel": float(np.max(err[:, :, :, IN_ROAD])),
            "force_worst_rel": float(np.max(err[:, :, :, IN_FORCE])),
        }
    return result
