"""Nonlinear SAVGS full car: four corners on a heave/pitch/roll body, fixed-step RK4 (§4.3).

Model (z DOWN, x forward, y left; pitch θ positive nose up, roll φ positive left side up):
the sprung body (mass m, inertias I_θ, I_φ about its CM, actuators included) has the
coordinates q_b = [z, θ, φ]; corner i's chassis frame sits at the body point above its wheel,
``z_i = J_i · q_b`` with the constant Jacobian ``J_i = [1, −x_i, −y_i]`` (small body angles:
the frame translates vertically, the linkage plane does not tilt with the body). In that frame
each corner is exactly the quarter car of ``sim_bridge.plant`` (double-wishbone kinematics of
its axle, preloaded spring, piecewise damper, tyre that leaves the ground, SL drive with its
inner loops and limits of ``sim_bridge.actuator``): the same numba helpers
(``plant.corner_forces``, ``plant.sl_drive``, ``plant.corner_outputs``) compute it.

Equations of motion by Lagrange, with T = ½ m ż² + ½ I_θ θ̇² + ½ I_φ φ̇² + Σ_i ½ m_u,i |v_u,i|²
+ ½ J_SL θ̇_SL,i² and v_u,i = (J_i q̇_b + W_z' θ̇_LW,i, W_y' θ̇_LW,i):

    M_b q̈_b + Σ_i m_u,i J_iᵀ (J_i q̈_b + W_z' θ̈_LW,i) = [m g, 0, 0] + Σ_i J_iᵀ (m_u,i g − F_t,i − m_u,i W_z'' θ̇²_LW,i)
    m_u,i W_z' J_i q̈_b + m_u,i |W'|² θ̈_LW,i = the quarter car's θ_LW equation

The θ_LW rows are eliminated (each is one scalar), leaving a 3×3 symmetric system for q̈_b.
No anti-roll bars (config/full_car.yaml). Works of tyres and drives and the damper and
gearbox losses are integrated as states by the same RK4, so ``energy_residual`` proves the
model (DESIGN §3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from firmware_model import geometry as geo
from firmware_model.full_car import FullCarDesign
from sim_bridge import actuator as act
from sim_bridge import plant

N_CORNERS = 4

# Body states.
(B_Z, B_VZ, B_TH, B_WTH, B_PHI, B_WPHI) = range(6)
BODY_STATES = 6
# Per-corner states, at offset BODY_STATES + i * CORNER_STATES.
(C_TH_LW, C_W_LW, C_TH_SL, C_W_SL, C_TH_REF, C_INTEG, C_W_TYRE, C_W_DRIVE, C_D_DAMPER, C_D_GEAR,
 C_E_BATTERY) = range(11)
CORNER_STATES = 11
STATE_SIZE = BODY_STATES + N_CORNERS * CORNER_STATES

# Body parameter vector.
(BV_M, BV_I_PITCH, BV_I_ROLL, BV_G) = range(4)
BODY_VECTOR_SIZE = 4

# Body outputs per step: heave (z down), pitch, roll and their accelerations.
(BO_Z, BO_TH, BO_PHI, BO_ACC_Z, BO_ACC_TH, BO_ACC_PHI) = range(6)
BODY_OUT_SIZE = 6

# Per-corner scratch kept between the two passes of the right-hand side.
(S_W1Z, S_W2Z, S_W, S_Q2, S_D, S_MU) = range(6)
SCRATCH_SIZE = 6


def corner_offset(i: int) -> int:
    return BODY_STATES + i * CORNER_STATES


@numba.njit(cache=False)
def _rhs(x, height_m, height_rate_m_s, omega_cmd, bv, jac, pv, lk, dv, dx, out_c, out_b, scratch, outputs):
    # outputs: fill out_c / out_b (only the step's first stage needs them; RK4's inner stages skip it)
    g = bv[BV_G]
    qz, qt, qp = x[B_Z], x[B_TH], x[B_PHI]
    vz, vt, vp = x[B_VZ], x[B_WTH], x[B_WPHI]
    # Reduced 3x3 body mass matrix (symmetric) and generalised forces.
    a00 = bv[BV_M]
    a11 = bv[BV_I_PITCH]
    a22 = bv[BV_I_ROLL]
    a01 = 0.0
    a02 = 0.0
    a12 = 0.0
    r0 = bv[BV_M] * g
    r1 = 0.0
    r2 = 0.0
    for i in range(N_CORNERS):
        o = BODY_STATES + i * CORNER_STATES
        p = pv[i]
        j0, j1, j2 = jac[i, 0], jac[i, 1], jac[i, 2]
        z_f = j0 * qz + j1 * qt + j2 * qp
        v_f = j0 * vz + j1 * vt + j2 * vp
        th, w = x[o + C_TH_LW], x[o + C_W_LW]
        th_sl, w_sl = x[o + C_TH_SL], x[o + C_W_SL]
        locked = p[plant.PV_LOCKED] > 0.5
        if locked:
            w_sl = 0.0
        (wy, wz, w1y, w1z, w2y, w2z, l_lw, l_sl, v_comp, f_damper, f_sd, zu_vel, defl,
         f_tyre) = plant.corner_forces(th, w, th_sl, w_sl, z_f, v_f, height_m[i], height_rate_m_s[i], p, lk[i])
        m_u = p[plant.PV_MU]
        m22 = m_u * (w1y * w1y + w1z * w1z)
        h2 = m_u * (w1y * w2y + w1z * w2z) * w * w
        q2 = m_u * g * w1z - f_tyre * w1z + f_sd * l_lw - h2
        # Frame force on the body rows (J_iᵀ times it) and the eliminated θ_LW row.
        f_frame = m_u * g - f_tyre - m_u * w2z * w * w
        b = m_u * w1z
        keep = m_u - b * b / m22          # m_u J Jᵀ − B Bᵀ / D, B = b J
        fr = f_frame - b * q2 / m22
        a00 += keep * j0 * j0
        a01 += keep * j0 * j1
        a02 += keep * j0 * j2
        a11 += keep * j1 * j1
        a12 += keep * j1 * j2
        a22 += keep * j2 * j2
        r0 += fr * j0
        r1 += fr * j1
        r2 += fr * j2
        s = scratch[i]
        s[S_W1Z], s[S_W2Z], s[S_W], s[S_Q2], s[S_D], s[S_MU] = w1z, w2z, w, q2, m22, m_u
        torque = 0.0
        integ_rate = 0.0
        ref_rate = 0.0
        acc_sl = 0.0
        limited = False
        d = dv[i]
        if not locked:
            torque, integ_rate, ref_rate, acc_sl, limited = plant.sl_drive(d, x[o + C_TH_REF], x[o + C_INTEG],
                                                                           th_sl, w_sl, omega_cmd[i], f_sd, l_sl)
        dx[o + C_TH_LW] = w
        dx[o + C_TH_SL] = w_sl
        dx[o + C_W_SL] = acc_sl
        dx[o + C_TH_REF] = ref_rate
        dx[o + C_INTEG] = integ_rate
        dx[o + C_W_TYRE] = -f_tyre * zu_vel
        dx[o + C_W_DRIVE] = torque * w_sl
        dx[o + C_D_DAMPER] = f_damper * v_comp
        dx[o + C_D_GEAR] = d[act.DV_VISCOUS] * w_sl * w_sl
        p_bat = act.battery_power_w(d, torque, w_sl) if not locked else 0.0
        dx[o + C_E_BATTERY] = p_bat
        if outputs:
            plant.corner_outputs(out_c[i], 0.0, 0.0, w, w1z, w2z, wz, th_sl, w_sl, f_tyre, torque, p_bat, f_damper,
                                 v_comp, limited, f_sd, x[o + C_TH_REF], defl, p, lk[i])
    # Symmetric 3x3 solve by the adjugate.
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    acc_z = (c00 * r0 + c01 * r1 + c02 * r2) / det
    acc_t = (c01 * r0 + c11 * r1 + c12 * r2) / det
    acc_p = (c02 * r0 + c12 * r1 + c22 * r2) / det
    dx[B_Z] = vz
    dx[B_VZ] = acc_z
    dx[B_TH] = vt
    dx[B_WTH] = acc_t
    dx[B_PHI] = vp
    dx[B_WPHI] = acc_p
    for i in range(N_CORNERS):
        o = BODY_STATES + i * CORNER_STATES
        s = scratch[i]
        acc_f = jac[i, 0] * acc_z + jac[i, 1] * acc_t + jac[i, 2] * acc_p
        acc_th = (s[S_Q2] - s[S_MU] * s[S_W1Z] * acc_f) / s[S_D]
        dx[o + C_W_LW] = acc_th
        if outputs:
            oc = out_c[i]
            oc[plant.OUT_ZS_ACC] = acc_f
            oc[plant.OUT_ZU_ACC] = acc_f + s[S_W1Z] * acc_th + s[S_W2Z] * s[S_W] * s[S_W]
    if not outputs:
        return
    out_b[BO_Z] = qz
    out_b[BO_TH] = qt
    out_b[BO_PHI] = qp
    out_b[BO_ACC_Z] = acc_z
    out_b[BO_ACC_TH] = acc_t
    out_b[BO_ACC_PHI] = acc_p


@numba.njit(cache=False)
def rk4_run(x, k0, n_steps, dt_s, height_m, height_rate_m_s, omega_cmd, bv, jac, pv, lk, dv, out_c, out_b):
    """Advance ``x`` in place by ``n_steps`` RK4 steps from step index ``k0``.

    ``height_m[j, i]`` / ``height_rate_m_s[j, i]``: road under corner i (up +) at half step j
    (2k is t_k, 2k+1 is t_k + dt/2); ``omega_cmd[i]``: SL speed command of corner i, held over
    the call. ``out_c[k0 + n, i]`` / ``out_b[k0 + n]``: outputs at the start of step n."""
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    tmp = np.empty(n)
    sc_c = np.empty((N_CORNERS, plant.OUT_SIZE))
    sc_b = np.empty(BODY_OUT_SIZE)
    scratch = np.empty((N_CORNERS, SCRATCH_SIZE))
    for i in range(n_steps):
        j = 2 * (k0 + i)
        _rhs(x, height_m[j], height_rate_m_s[j], omega_cmd, bv, jac, pv, lk, dv, k1, out_c[k0 + i], out_b[k0 + i],
             scratch, True)
        for m in range(n):
            tmp[m] = x[m] + 0.5 * dt_s * k1[m]
        _rhs(tmp, height_m[j + 1], height_rate_m_s[j + 1], omega_cmd, bv, jac, pv, lk, dv, k2, sc_c, sc_b, scratch,
             False)
        for m in range(n):
            tmp[m] = x[m] + 0.5 * dt_s * k2[m]
        _rhs(tmp, height_m[j + 1], height_rate_m_s[j + 1], omega_cmd, bv, jac, pv, lk, dv, k3, sc_c, sc_b, scratch,
             False)
        for m in range(n):
            tmp[m] = x[m] + dt_s * k3[m]
        _rhs(tmp, height_m[j + 2], height_rate_m_s[j + 2], omega_cmd, bv, jac, pv, lk, dv, k4, sc_c, sc_b, scratch,
             False)
        for m in range(n):
            x[m] += dt_s / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])


@numba.njit(cache=False)
def outputs_now(x, height_m, height_rate_m_s, bv, jac, pv, lk, dv, out_c, out_b):
    """The per-step outputs at state ``x`` (what the corner sensors see at this instant)."""
    dx = np.empty(x.shape[0])
    scratch = np.empty((N_CORNERS, SCRATCH_SIZE))
    _rhs(x, height_m, height_rate_m_s, np.zeros(N_CORNERS), bv, jac, pv, lk, dv, dx, out_c, out_b, scratch, True)


@numba.njit(cache=False)
def stored_energy_j(x, bv, jac, pv, lk, dv):
    """Kinetic + gravitational + spring energy of the whole car (tyre work is a flow)."""
    g = bv[BV_G]
    kinetic = 0.5 * (bv[BV_M] * x[B_VZ] ** 2 + bv[BV_I_PITCH] * x[B_WTH] ** 2 + bv[BV_I_ROLL] * x[B_WPHI] ** 2)
    gravity = -bv[BV_M] * g * x[B_Z]
    spring = 0.0
    for i in range(N_CORNERS):
        o = BODY_STATES + i * CORNER_STATES
        p = pv[i]
        th, w = x[o + C_TH_LW], x[o + C_W_LW]
        (_, wz, w1y, w1z, _, _), sd = plant.kinematics(lk[i], th, x[o + C_TH_SL])
        length = sd[0]
        w_sl = 0.0 if p[plant.PV_LOCKED] > 0.5 else x[o + C_W_SL]
        z_f = jac[i, 0] * x[B_Z] + jac[i, 1] * x[B_TH] + jac[i, 2] * x[B_PHI]
        v_f = jac[i, 0] * x[B_VZ] + jac[i, 1] * x[B_WTH] + jac[i, 2] * x[B_WPHI]
        m_u = p[plant.PV_MU]
        vu_z = v_f + w1z * w
        vu_y = w1y * w
        kinetic += 0.5 * m_u * (vu_z * vu_z + vu_y * vu_y) + 0.5 * dv[i, act.DV_INERTIA] * w_sl ** 2
        gravity -= m_u * g * (z_f + wz - lk[i, geo.LK_W_Z0])
        spring += plant.sd_spring_energy_j(p, length)
    return kinetic + gravity + spring


@dataclass(frozen=True, eq=False)
class FullCarSetup:
    """Everything the compiled full car needs for one limit set and passive/active case."""

    car: FullCarDesign
    bv: np.ndarray      # BODY_VECTOR_SIZE
    jac: np.ndarray     # (4, 3): corner frame height = jac[i] · [z, θ, φ]
    pv: np.ndarray      # (4, plant.PLANT_VECTOR_SIZE)
    lk: np.ndarray      # (4, geo.LINKAGE_SIZE)
    dv: np.ndarray      # (4, act.DRIVE_VECTOR_SIZE)

    @property
    def locked(self) -> bool:
        return bool(self.pv[0, plant.PV_LOCKED] > 0.5)


def full_car_setup(car: FullCarDesign, actuator: act.ActuatorParams, limit_set: str, *, locked: bool
                   ) -> FullCarSetup:
    """Flat arrays of the compiled model: each corner's quarter-car vectors (its axle's data),
    the body mass and inertias, and the corner Jacobians."""
    corners = [plant.plant_setup(c.design, actuator, limit_set, locked=locked) for c in car.corners]
    bv = np.zeros(BODY_VECTOR_SIZE)
    bv[BV_M], bv[BV_I_PITCH], bv[BV_I_ROLL] = car.sprung_mass_kg, car.pitch_inertia_kg_m2, car.roll_inertia_kg_m2
    bv[BV_G] = car.gravity_m_s2
    jac = np.array([[1.0, -c.x_m, -c.y_m] for c in car.corners])
    return FullCarSetup(car=car, bv=bv, jac=jac, pv=np.array([s.pv for s in corners]),
                        lk=np.array([s.lk for s in corners]), dv=np.array([s.dv for s in corners]))


def equilibrium_state(setup: FullCarSetup, theta_sl_rad: np.ndarray) -> np.ndarray:
    """Static equilibrium on a flat road with corner i's SL held at ``theta_sl_rad[i]``.

    Each corner carries its quarter car's sprung load (the axle loads of Table A.4 balance the
    body about its CM), so each sits at its quarter-car equilibrium and the body takes the
    pose that puts the four frames there. Raises if no rigid body pose fits (a warped set of
    corner heights: left and right of an axle must agree)."""
    x = np.zeros(STATE_SIZE)
    frames = np.zeros(N_CORNERS)
    for i in range(N_CORNERS):
        th_lw, z_f, integ = plant.corner_equilibrium(setup.pv[i], setup.lk[i], float(theta_sl_rad[i]))
        o = corner_offset(i)
        x[o + C_TH_LW], x[o + C_TH_SL], x[o + C_TH_REF], x[o + C_INTEG] = th_lw, theta_sl_rad[i], theta_sl_rad[i], integ
        frames[i] = z_f
    pose, *_ = np.linalg.lstsq(setup.jac, frames, rcond=None)
    if np.max(np.abs(setup.jac @ pose - frames)) > POSE_ATOL_M:
        raise ValueError("corner equilibria do not fit one rigid body pose (left and right of an axle differ)")
    x[B_Z], x[B_TH], x[B_PHI] = pose
    return x


POSE_ATOL_M = 1e-9  # rigid-body fit of the four corner frame heights at equilibrium


def energy_residual(setup: FullCarSetup, x0: np.ndarray, x1: np.ndarray) -> tuple[float, float]:
    """(ΔE_stored − net work in, energy flow) between two states of one run; the flow is the
    dissipated energy plus the magnitudes of the works (tyres, drives)."""
    de = (stored_energy_j(x1, setup.bv, setup.jac, setup.pv, setup.lk, setup.dv)
          - stored_energy_j(x0, setup.bv, setup.jac, setup.pv, setup.lk, setup.dv))
    d = x1 - x0
    work = 0.0
    flow = 0.0
    for i in range(N_CORNERS):
        o = corner_offset(i)
        tyre, drive = d[o + C_W_TYRE], d[o + C_W_DRIVE]
        lost = d[o + C_D_DAMPER] + d[o + C_D_GEAR]
        work += tyre + drive - lost
        flow += lost + abs(tyre) + abs(drive)
    return de - work, flow


def energy_residual_rel(setup: FullCarSetup, x0: np.ndarray, x1: np.ndarray) -> float:
    residual, flow = energy_residual(setup, x0, x1)
    return abs(residual) / flow if flow > 0.0 else abs(residual)
