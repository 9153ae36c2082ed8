"""Exact planar kinematics of the SAVGS double wishbone with the single link (paper Fig. 1, 2).

Frame: the paper's chassis frame (§2.1): y' lateral towards the wheel, z DOWN; angles about
x' measured from y' (``atan2(z, y)``).  The lower-wishbone angle ``theta_lw`` is the
generalised coordinate of the wheel; the SD runs from point E on the lower wishbone to
point F at the tip of the SL, which pivots about G on the chassis.

Everything here is a pure function of floats and a flat ``linkage`` array so that the
simulator can compile the very same code with numba; derivatives are analytic (implicit
differentiation of the four-bar loop closure) and checked against finite differences in
the tests.  Implements l_SD(z_H, θ_SL), R_SD (eq. 3), dR_SD/dz_H, ∂l_SD/∂θ_SL,
θ_SL^(min), α (eq. 5) and k_eq, c_eq (eq. 8).
"""

from __future__ import annotations

import math

import numpy as np

# Layout of the linkage array (lengths in m, angles in rad).
# LK_E_ALONG / LK_E_ACROSS: E - A in the lower wishbone's own frame (E_RADIUS, E_ANGLE as a vector,
# so that E follows from cos and sin of theta_lw without a second pair of its own).
(LK_A_Y, LK_A_Z, LK_C_Y, LK_C_Z, LK_LW_LEN, LK_UPRIGHT_LEN, LK_UW_LEN, LK_E_RADIUS, LK_E_ANGLE,
 LK_W_ALONG, LK_W_ACROSS, LK_G_Y, LK_G_Z, LK_SL_LEN, LK_BRANCH, LK_W_Z0, LK_THETA_LW0, LK_E_ALONG,
 LK_E_ACROSS) = range(19)
LINKAGE_SIZE = 19

NEWTON_TOL_M = 1e-13
NEWTON_MAX_ITER = 30


def make_linkage(a: tuple[float, float], b: tuple[float, float], c: tuple[float, float],
                 d: tuple[float, float], w: tuple[float, float], e: tuple[float, float],
                 g: tuple[float, float], sl_length_m: float) -> np.ndarray:
    """Linkage array from the nominal hardpoints (A, B lower wishbone; C, D upper; W wheel
    centre on the upright BD; E SD lower eye on the lower wishbone; G SL pivot)."""
    ay, az = a
    by, bz = b
    cy, cz = c
    dy, dz = d
    wy, wz = w
    ey, ez = e
    gy, gz = g
    lw_len = math.hypot(by - ay, bz - az)
    upright_len = math.hypot(dy - by, dz - bz)
    uw_len = math.hypot(dy - cy, dz - cz)
    theta_lw0 = math.atan2(bz - az, by - ay)
    e_radius = math.hypot(ey - ay, ez - az)
    e_angle = math.atan2(ez - az, ey - ay) - theta_lw0
    uy, uz = (dy - by) / upright_len, (dz - bz) / upright_len
    w_along = (wy - by) * uy + (wz - bz) * uz
    w_across = -(wy - by) * uz + (wz - bz) * uy  # component along n = (-u_z, u_y)
    # Which of the two circle intersections D is: the side of line C->B it lies on.
    qy, qz = by - cy, bz - cz
    branch = 1.0 if (qy * (dz - cz) - qz * (dy - cy)) > 0.0 else -1.0
    lk = np.array([ay, az, cy, cz, lw_len, upright_len, uw_len, e_radius, e_angle, w_along, w_across,
                   gy, gz, sl_length_m, branch, wz, theta_lw0, e_radius * math.cos(e_angle),
                   e_radius * math.sin(e_angle)])
    return lk


def wheel_state(lk: np.ndarray, theta_lw: float) -> tuple[float, float, float, float, float, float]:
    """Wheel centre (y, z) and its first and second derivatives with respect to theta_lw."""
    return wheel_state_cs(lk, math.cos(theta_lw), math.sin(theta_lw))


def wheel_state_cs(lk: np.ndarray, cl: float, sl: float) -> tuple[float, float, float, float, float, float]:
    """``wheel_state`` from cos and sin of theta_lw (the plant takes them once for both states)."""
    a = lk[LK_LW_LEN]
    c = lk[LK_UW_LEN]
    b = lk[LK_UPRIGHT_LEN]
    by, bz = lk[LK_A_Y] + a * cl, lk[LK_A_Z] + a * sl
    dby, dbz = -a * sl, a * cl          # B'
    ddby, ddbz = -a * cl, -a * sl       # B''
    # D: intersection of circle(C, c) and circle(B, b).
    qy, qz = by - lk[LK_C_Y], bz - lk[LK_C_Z]
    dist = math.sqrt(qy * qy + qz * qz)   # not hypot: lengths of order 0.1 m, and the plant's hot path
    x = (c * c - b * b + dist * dist) / (2.0 * dist)
    h = math.sqrt(max(c * c - x * x, 0.0))
    uy, uz = qy / dist, qz / dist
    sgn = lk[LK_BRANCH]
    # r = D - C = c e(th2): the upper wishbone's direction without atan2, cos and sin of th2
    ry, rz = x * uy - sgn * h * uz, x * uz + sgn * h * uy
    dy, dz = lk[LK_C_Y] + ry, lk[LK_C_Z] + rz
    e2y, e2z = -rz, ry                  # c e'(th2)
    vy, vz = dy - by, dz - bz           # d = D - B, |d| = b
    den = vy * e2y + vz * e2z
    th2d = (vy * dby + vz * dbz) / den
    vdy, vdz = e2y * th2d - dby, e2z * th2d - dbz
    e2ddy, e2ddz = -ry, -rz             # c e''(th2)
    th2dd = -((vdy * vdy + vdz * vdz) + vy * (e2ddy * th2d * th2d - ddby)
              + vz * (e2ddz * th2d * th2d - ddbz)) / den
    vddy = e2ddy * th2d * th2d + e2y * th2dd - ddby
    vddz = e2ddz * th2d * th2d + e2z * th2dd - ddbz
    p, q = lk[LK_W_ALONG] / b, lk[LK_W_ACROSS] / b
    # W = B + p d + q J d, with J the +90 deg rotation (y, z) -> (-z, y).
    wy = by + p * vy - q * vz
    wz = bz + p * vz + q * vy
    w1y = dby + p * vdy - q * vdz
    w1z = dbz + p * vdz + q * vdy
    w2y = ddby + p * vddy - q * vddz
    w2z = ddbz + p * vddz + q * vddy
    return wy, wz, w1y, w1z, w2y, w2z


def sd_state(lk: np.ndarray, theta_lw: float, theta_sl: float
             ) -> tuple[float, float, float, float, float, float]:
    """SD length and its partial derivatives: l, ∂l/∂θ_LW, ∂l/∂θ_SL, ∂²l/∂θ_LW²,
    ∂²l/∂θ_LW∂θ_SL, ∂²l/∂θ_SL²."""
    return sd_state_cs(lk, math.cos(theta_lw), math.sin(theta_lw), theta_sl)


def sd_state_cs(lk: np.ndarray, cl: float, sl: float, theta_sl: float
                ) -> tuple[float, float, float, float, float, float]:
    """``sd_state`` from cos and sin of theta_lw."""
    ery = cl * lk[LK_E_ALONG] - sl * lk[LK_E_ACROSS]   # E - A, rotated by theta_lw
    erz = sl * lk[LK_E_ALONG] + cl * lk[LK_E_ACROSS]
    ey, ez = lk[LK_A_Y] + ery, lk[LK_A_Z] + erz
    e1y, e1z = -erz, ery
    e2y, e2z = -ery, -erz
    r = lk[LK_SL_LEN]
    cs, ss = math.cos(theta_sl), math.sin(theta_sl)
    fy, fz = lk[LK_G_Y] + r * cs, lk[LK_G_Z] + r * ss
    f1y, f1z = -r * ss, r * cs
    sy, sz = fy - ey, fz - ez
    length = math.sqrt(sy * sy + sz * sz)
    l_lw = -(sy * e1y + sz * e1z) / length
    l_sl = (sy * f1y + sz * f1z) / length
    l_lw_lw = ((e1y * e1y + e1z * e1z) - (sy * e2y + sz * e2z) - l_lw * l_lw) / length
    l_lw_sl = (-(e1y * f1y + e1z * f1z) - l_lw * l_sl) / length
    l_sl_sl = (r * r - r * (sy * cs + sz * ss) - l_sl * l_sl) / length
    return length, l_lw, l_sl, l_lw_lw, l_lw_sl, l_sl_sl


def wheel_travel_m(lk: np.ndarray, theta_lw: float) -> float:
    """z_H: vertical wheel-centre displacement from nominal, positive down (rebound)."""
    return wheel_state(lk, theta_lw)[1] - lk[LK_W_Z0]


def theta_lw_from_travel(lk: np.ndarray, travel_m: float) -> float:
    """Invert z_H(θ_LW) by Newton's method from the nominal angle."""
    th = lk[LK_THETA_LW0]
    for _ in range(NEWTON_MAX_ITER):
        _, wz, _, w1z, _, _ = wheel_state(lk, th)
        err = wz - lk[LK_W_Z0] - travel_m
        th -= err / w1z
        if abs(err) < NEWTON_TOL_M:
            break
    return th


def theta_sl_min(lk: np.ndarray, theta_lw: float) -> float:
    """θ_SL^(min): the SL angle of maximum SD extension (SL aligned with E->G)."""
    ang = theta_lw + lk[LK_E_ANGLE]
    re = lk[LK_E_RADIUS]
    ey, ez = lk[LK_A_Y] + re * math.cos(ang), lk[LK_A_Z] + re * math.sin(ang)
    return math.atan2(lk[LK_G_Z] - ez, lk[LK_G_Y] - ey)


def installation(lk: np.ndarray, theta_lw: float, theta_sl: float) -> tuple[float, float, float]:
    """R_SD = ∂l/∂z_H (eq. 3), dR_SD/dz_H and α = −(1/R_SD) ∂l/∂θ_SL (eq. 5)."""
    _, _, _, w1z, _, w2z = wheel_state(lk, theta_lw)
    return installation_at_wheel(lk, theta_lw, theta_sl, w1z, w2z)


def installation_at_wheel(lk: np.ndarray, theta_lw: float, theta_sl: float, w1z: float, w2z: float
                          ) -> tuple[float, float, float]:
    """``installation`` with the wheel centre's dz/dθ_LW and d²z/dθ_LW² (``wheel_state``) already
    known: a table over θ_SL at one wheel position computes them once."""
    _, l_lw, l_sl, l_lw_lw, _, _ = sd_state(lk, theta_lw, theta_sl)
    r_sd = l_lw / w1z
    dr_dzh = (l_lw_lw * w1z - l_lw * w2z) / (w1z * w1z * w1z)
    alpha = -l_sl / r_sd
    return r_sd, dr_dzh, alpha


def alpha_m_per_rad(lk: np.ndarray, travel_m: float, theta_sl: float) -> float:
    """α of eq. 5 at wheel travel z_H and absolute SL angle θ_SL."""
    return installation(lk, theta_lw_from_travel(lk, travel_m), theta_sl)[2]


def equivalent_sd(spring_n_m: float, damper_n_s_m: float, force_sd_n: float, r_sd: float,
                  dr_dzh_per_m: float) -> tuple[float, float]:
    """Eq. 8: k_eq = k R² − F_SD dR/dz_H (z_H down, F_SD compression positive), c_eq = c R²."""
    return spring_n_m * r_sd * r_sd - force_sd_n * dr_dzh_per_m, damper_n_s_m * r_sd * r_sd
