"""Nonlinear SAVGS quarter car with its actuator, integrated with fixed-step RK4 (§2.1, §4).

Model (paper frame, z DOWN): sprung mass heave z_s; wheel travel through the massless
double wishbone with generalised coordinate θ_LW (unsprung mass as a point at the wheel
centre, lateral scrub included in its kinetic energy); SD between the lower wishbone and the
SL tip with a preloaded linear spring and the piecewise damper; a vertical tyre
spring-damper that leaves the ground; the SL angle θ_SL as a state with the reflected rotor
inertia, driven by the drive model of ``actuator``. Equations of motion by Lagrange:

    M(θ_LW) [z̈_s, θ̈_LW]ᵀ + h(θ_LW, θ̇_LW) = Q,   J θ̈_SL = T_drive − b θ̇_SL + F_SD ∂l/∂θ_SL (eq. 2)

Passive case: the SL locked at its nominal angle. Work done by tyre, external force and
drive, and the damper and gearbox losses are integrated as extra states by the same RK4, so
``energy_residual`` checks the model (DESIGN §3: a right model closes to ~1e-10).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.optimize import brentq

from firmware_model import geometry as geo
from firmware_model.vehicle import CornerDesign
from sim_bridge import actuator as act

_wheel_state_cs = numba.njit(cache=False)(geo.wheel_state_cs)
_sd_state_cs = numba.njit(cache=False)(geo.sd_state_cs)


@numba.njit(cache=False)
def kinematics(lk, th, th_sl):
    """``geometry.wheel_state`` and ``geometry.sd_state`` at one θ_LW, its cos and sin taken once
    (the hot path of every right-hand side)."""
    cl, sl = math.cos(th), math.sin(th)
    return _wheel_state_cs(lk, cl, sl), _sd_state_cs(lk, cl, sl, th_sl)

# State layout.
(X_ZS, X_VS, X_TH_LW, X_W_LW, X_TH_SL, X_W_SL, X_TH_REF, X_INTEG,
 X_W_TYRE, X_W_EXT, X_W_DRIVE, X_D_DAMPER, X_D_GEAR, X_E_BATTERY) = range(14)
STATE_SIZE = 14

# Plant parameter vector layout.
(PV_MS, PV_MU, PV_G, PV_K_SPRING, PV_PRELOAD, PV_L0, PV_K_TYRE, PV_C_TYRE, PV_TYRE_DEFL0,
 PV_C1, PV_V1, PV_C2, PV_C3, PV_V3, PV_C4, PV_LOCKED) = range(16)
PLANT_VECTOR_SIZE = 16

# Per-step outputs (at the start of each step).
(OUT_ZS_ACC, OUT_ZU_ACC, OUT_TRAVEL, OUT_TH_SL, OUT_W_SL, OUT_TYRE_FORCE, OUT_TORQUE,
 OUT_P_BATTERY, OUT_P_DAMPER, OUT_LIMITED, OUT_F_SD, OUT_TH_REF, OUT_TYRE_DEFL) = range(13)
OUT_SIZE = 13


@numba.njit(cache=False)
def _damper_force(pv: np.ndarray, v_comp: float) -> float:
    """Piecewise-linear damper force (compression +) at compression speed v_comp."""
    if v_comp >= 0.0:
        if v_comp <= pv[PV_V1]:
            return pv[PV_C1] * v_comp
        return pv[PV_C1] * pv[PV_V1] + pv[PV_C2] * (v_comp - pv[PV_V1])
    v = -v_comp
    if v <= pv[PV_V3]:
        return -pv[PV_C3] * v
    return -(pv[PV_C3] * pv[PV_V3] + pv[PV_C4] * (v - pv[PV_V3]))


@numba.njit(cache=False)
def corner_forces(th, w, th_sl, w_sl, z_frame_m, v_frame_m_s, height_m, height_rate_m_s, pv, lk):
    """One corner's kinematics and forces, shared by the quarter and the full car.

    ``z_frame_m`` / ``v_frame_m_s``: vertical position (z down, zero at the nominal trim) and
    velocity of the corner's chassis frame (the sprung mass of the quarter car, the body point
    above the wheel of the full car). Returns the wheel-centre state of ``geometry.wheel_state``,
    ∂l/∂θ_LW, ∂l/∂θ_SL, the SD compression speed, damper and SD forces (compression +), the
    wheel-centre vertical velocity, the tyre deflection and the tyre force (up on the wheel, ≥ 0:
    the tyre leaves the ground)."""
    (wy, wz, w1y, w1z, w2y, w2z), (length, l_lw, l_sl, _, _, _) = kinematics(lk, th, th_sl)
    v_comp = -(l_lw * w + l_sl * w_sl)
    f_damper = _damper_force(pv, v_comp)
    f_sd = pv[PV_PRELOAD] + pv[PV_K_SPRING] * (pv[PV_L0] - length) + f_damper
    # Tyre: compression grows with the wheel going down and the road going up.
    zu_vel = v_frame_m_s + w1z * w
    defl = pv[PV_TYRE_DEFL0] + z_frame_m + wz - lk[geo.LK_W_Z0] + height_m
    defl_rate = zu_vel + height_rate_m_s
    f_tyre = 0.0
    if defl > 0.0:
        f_tyre = max(0.0, pv[PV_K_TYRE] * defl + pv[PV_C_TYRE] * defl_rate)
    return wy, wz, w1y, w1z, w2y, w2z, l_lw, l_sl, v_comp, f_damper, f_sd, zu_vel, defl, f_tyre


@numba.njit(cache=False)
def sl_drive(dv, theta_ref, integ, th_sl, w_sl, omega_cmd, f_sd, l_sl):
    """The SL drive of one corner (``actuator``): output torque, integrator and reference
    rates, SL angular acceleration J θ̈_SL = T − b θ̇_SL + F_SD ∂l/∂θ_SL (eq. 2), limited flag."""
    torque, integ_rate, limited = act.drive_torque(dv, theta_ref, integ, th_sl, w_sl)
    ref_rate = act.reference_rate(dv, omega_cmd, theta_ref, th_sl)
    acc_sl = (torque - dv[act.DV_VISCOUS] * w_sl + f_sd * l_sl) / dv[act.DV_INERTIA]
    return torque, integ_rate, ref_rate, acc_sl, limited


@numba.njit(cache=False)
def corner_outputs(out, acc_frame, acc_th, w, w1z, w2z, wz, th_sl, w_sl, f_tyre, torque, p_bat, f_damper,
                   v_comp, limited, f_sd, theta_ref, defl, pv, lk):
    """Fill one corner's ``OUT_*`` row (the frame acceleration is the sprung acceleration the
    corner's accelerometer sees)."""
    out[OUT_ZS_ACC] = acc_frame
    out[OUT_ZU_ACC] = acc_frame + w1z * acc_th + w2z * w * w
    out[OUT_TRAVEL] = wz - lk[geo.LK_W_Z0]
    out[OUT_TH_SL] = th_sl
    out[OUT_W_SL] = w_sl
    out[OUT_TYRE_FORCE] = f_tyre
    out[OUT_TORQUE] = torque
    out[OUT_P_BATTERY] = p_bat
    out[OUT_P_DAMPER] = f_damper * v_comp
    out[OUT_LIMITED] = 1.0 if limited else 0.0
    out[OUT_F_SD] = f_sd
    out[OUT_TH_REF] = theta_ref
    out[OUT_TYRE_DEFL] = defl - pv[PV_TYRE_DEFL0]


@numba.njit(cache=False)
def _rhs(x, height_m, height_rate_m_s, force_down_n, omega_cmd, pv, lk, dv, dx, out):
    m_s, m_u, g = pv[PV_MS], pv[PV_MU], pv[PV_G]
    th, w = x[X_TH_LW], x[X_W_LW]
    th_sl, w_sl = x[X_TH_SL], x[X_W_SL]
    locked = pv[PV_LOCKED] > 0.5
    if locked:
        w_sl = 0.0
    (wy, wz, w1y, w1z, w2y, w2z, l_lw, l_sl, v_comp, f_damper, f_sd, zu_vel, defl,
     f_tyre) = corner_forces(th, w, th_sl, w_sl, x[X_ZS], x[X_VS], height_m, height_rate_m_s, pv, lk)
    m11 = m_s + m_u
    m12 = m_u * w1z
    m22 = m_u * (w1y * w1y + w1z * w1z)
    h2 = m_u * (w1y * w2y + w1z * w2z) * w * w
    q1 = m11 * g - f_tyre + force_down_n - m_u * w2z * w * w
    q2 = m_u * g * w1z - f_tyre * w1z + f_sd * l_lw - h2
    det = m11 * m22 - m12 * m12
    acc_s = (m22 * q1 - m12 * q2) / det
    acc_th = (m11 * q2 - m12 * q1) / det
    torque = 0.0
    integ_rate = 0.0
    ref_rate = 0.0
    acc_sl = 0.0
    limited = False
    if not locked:
        torque, integ_rate, ref_rate, acc_sl, limited = sl_drive(dv, x[X_TH_REF], x[X_INTEG], th_sl, w_sl,
                                                                 omega_cmd, f_sd, l_sl)
    dx[X_ZS] = x[X_VS]
    dx[X_VS] = acc_s
    dx[X_TH_LW] = w
    dx[X_W_LW] = acc_th
    dx[X_TH_SL] = w_sl
    dx[X_W_SL] = acc_sl
    dx[X_TH_REF] = ref_rate
    dx[X_INTEG] = integ_rate
    dx[X_W_TYRE] = -f_tyre * zu_vel
    dx[X_W_EXT] = force_down_n * x[X_VS]
    dx[X_W_DRIVE] = torque * w_sl
    dx[X_D_DAMPER] = f_damper * v_comp
    dx[X_D_GEAR] = dv[act.DV_VISCOUS] * w_sl * w_sl
    p_bat = act.battery_power_w(dv, torque, w_sl) if not locked else 0.0
    dx[X_E_BATTERY] = p_bat
    corner_outputs(out, acc_s, acc_th, w, w1z, w2z, wz, th_sl, w_sl, f_tyre, torque, p_bat, f_damper, v_comp,
                   limited, f_sd, x[X_TH_REF], defl, pv, lk)


@numba.njit(cache=False)
def rk4_run(x, k0, n_steps, dt_s, height_m, height_rate_m_s, force_down_n, omega_cmd, pv, lk, dv, out):
    """Advance ``x`` in place by ``n_steps`` RK4 steps from step index ``k0``.

    Inputs are sampled at half steps (index 2k is t_k, 2k+1 is t_k + dt/2); the SL speed
    command is held over the call (zero-order hold, as the drive sees a CAN command).
    ``out[k0 + i]`` receives the outputs at the start of step i."""
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    scratch = np.empty(OUT_SIZE)
    for i in range(n_steps):
        j = 2 * (k0 + i)
        _rhs(x, height_m[j], height_rate_m_s[j], force_down_n[j], omega_cmd, pv, lk, dv, k1, out[k0 + i])
        for m in range(n):
            tmp[m] = x[m] + 0.5 * dt_s * k1[m]
        _rhs(tmp, height_m[j + 1], height_rate_m_s[j + 1], force_down_n[j + 1], omega_cmd, pv, lk, dv, k2,
             scratch)
        for m in range(n):
            tmp[m] = x[m] + 0.5 * dt_s * k2[m]
        _rhs(tmp, height_m[j + 1], height_rate_m_s[j + 1], force_down_n[j + 1], omega_cmd, pv, lk, dv, k3,
             scratch)
        for m in range(n):
            tmp[m] = x[m] + dt_s * k3[m]
        _rhs(tmp, height_m[j + 2], height_rate_m_s[j + 2], force_down_n[j + 2], omega_cmd, pv, lk, dv, k4,
             scratch)
        for m in range(n):
            x[m] += dt_s / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])


@numba.njit(cache=False)
def outputs_now(x, height_m, height_rate_m_s, force_down_n, pv, lk, dv, out):
    """The per-step outputs at state ``x`` (what a sensor sees at this instant)."""
    dx = np.empty(x.shape[0])
    _rhs(x, height_m, height_rate_m_s, force_down_n, 0.0, pv, lk, dv, dx, out)


@numba.njit(cache=False)
def stored_energy_j(x, pv, lk, dv):
    """Kinetic + gravitational + spring energy (tyre work is counted as a flow)."""
    m_s, m_u, g = pv[PV_MS], pv[PV_MU], pv[PV_G]
    th, w = x[X_TH_LW], x[X_W_LW]
    (wy, wz, w1y, w1z, _, _), sd = kinematics(lk, th, x[X_TH_SL])
    length = sd[0]
    w_sl = 0.0 if pv[PV_LOCKED] > 0.5 else x[X_W_SL]
    vu_z = x[X_VS] + w1z * w
    vu_y = w1y * w
    kinetic = 0.5 * m_s * x[X_VS] ** 2 + 0.5 * m_u * (vu_z * vu_z + vu_y * vu_y) + 0.5 * dv[act.DV_INERTIA] * w_sl ** 2
    z_u = x[X_ZS] + wz - lk[geo.LK_W_Z0]
    gravity = -(m_s * x[X_ZS] + m_u * z_u) * g
    return kinetic + gravity + sd_spring_energy_j(pv, length)


@numba.njit(cache=False)
def sd_spring_energy_j(pv, length_m):
    """Potential of the preloaded linear SD spring at length ``length_m`` (zero at l_0)."""
    stretch = length_m - pv[PV_L0]
    return -pv[PV_PRELOAD] * stretch + 0.5 * pv[PV_K_SPRING] * stretch * stretch


@dataclass(frozen=True)
class PlantSetup:
    """Everything the compiled plant needs for one corner, limit set and passive/active case."""

    corner: CornerDesign
    pv: np.ndarray
    lk: np.ndarray
    dv: np.ndarray

    @property
    def locked(self) -> bool:
        return bool(self.pv[PV_LOCKED] > 0.5)


def plant_setup(corner: CornerDesign, actuator: act.ActuatorParams, limit_set: str, *, locked: bool
                ) -> PlantSetup:
    p = corner.params
    d = p.damper
    pv = np.zeros(PLANT_VECTOR_SIZE)
    pv[PV_MS], pv[PV_MU], pv[PV_G] = corner.sprung_mass_kg, corner.unsprung_mass_kg, corner.gravity_m_s2
    pv[PV_K_SPRING], pv[PV_PRELOAD], pv[PV_L0] = p.spring_stiffness_n_m, corner.sd_preload_n, corner.sd_length0_m
    pv[PV_K_TYRE], pv[PV_C_TYRE] = p.tyre_stiffness_n_m, p.tyre_damping_n_s_m
    pv[PV_TYRE_DEFL0] = corner.static_tyre_load_n / p.tyre_stiffness_n_m
    pv[PV_C1], pv[PV_V1], pv[PV_C2] = d.compression_low_n_s_m, d.compression_knee_m_s, d.compression_high_n_s_m
    pv[PV_C3], pv[PV_V3], pv[PV_C4] = d.rebound_low_n_s_m, d.rebound_knee_m_s, d.rebound_high_n_s_m
    pv[PV_LOCKED] = 1.0 if locked else 0.0
    lo, hi = p.sl_range_deg
    theta_range = (corner.theta_sl_from_offset(lo), corner.theta_sl_from_offset(hi))
    dv = act.drive_vector(actuator, limit_set, theta_range)
    return PlantSetup(corner=corner, pv=pv, lk=corner.linkage, dv=dv)


def corner_equilibrium(pv: np.ndarray, lk: np.ndarray, theta_sl_rad: float) -> tuple[float, float, float]:
    """One corner at rest on a flat road with the SL held at ``theta_sl_rad`` and the SD
    carrying the corner's sprung load ``pv[PV_MS] g`` through R_SD: (θ_LW, frame height z
    with the tyre at its static deflection, drive integrator holding eq. 2's torque)."""
    m_s, g = pv[PV_MS], pv[PV_G]

    def wheel_balance(th: float) -> float:
        _, _, _, w1z, _, _ = geo.wheel_state(lk, th)
        length, l_lw, _, _, _, _ = geo.sd_state(lk, th, theta_sl_rad)
        f_sd = pv[PV_PRELOAD] + pv[PV_K_SPRING] * (pv[PV_L0] - length)
        return f_sd * l_lw - m_s * g * w1z

    th0 = float(lk[geo.LK_THETA_LW0])
    span = 0.5
    th_lw = brentq(wheel_balance, th0 - span, th0 + span, xtol=1e-14)
    _, wz, _, _, _, _ = geo.wheel_state(lk, th_lw)
    length, _, l_sl, _, _, _ = geo.sd_state(lk, th_lw, theta_sl_rad)
    f_sd = pv[PV_PRELOAD] + pv[PV_K_SPRING] * (pv[PV_L0] - length)
    return th_lw, -(wz - lk[geo.LK_W_Z0]), -f_sd * l_sl


def equilibrium_state(setup: PlantSetup, theta_sl_rad: float) -> np.ndarray:
    """Static equilibrium on a flat road with the SL held at ``theta_sl_rad``: the tyre carries
    (m_s + m_u) g, the SD balances m_s g through R_SD, and the drive integrator holds eq. 2's
    torque."""
    th_lw, z_s, integ = corner_equilibrium(setup.pv, setup.lk, theta_sl_rad)
    x = np.zeros(STATE_SIZE)
    x[X_ZS] = z_s  # tyre at its static deflection
    x[X_TH_LW] = th_lw
    x[X_TH_SL] = theta_sl_rad
    x[X_TH_REF] = theta_sl_rad
    x[X_INTEG] = integ
    return x


def energy_residual(setup: PlantSetup, x0: np.ndarray, x1: np.ndarray) -> tuple[float, float]:
    """(ΔE_stored − net work in, energy flow) between two states of one run.

    The flow is the dissipated energy plus the magnitudes of the works, so the ratio is the
    relative residual the issue bounds."""
    de = (stored_energy_j(x1, setup.pv, setup.lk, setup.dv)
          - stored_energy_j(x0, setup.pv, setup.lk, setup.dv))
    d = x1 - x0
    work = d[X_W_TYRE] + d[X_W_EXT] + d[X_W_DRIVE] - d[X_D_DAMPER] - d[X_D_GEAR]
    flow = d[X_D_DAMPER] + d[X_D_GEAR] + abs(d[X_W_TYRE]) + abs(d[X_W_EXT]) + abs(d[X_W_DRIVE])
    return de - work, flow
