"""H-infinity synthesis of the SAVGS corner controller (paper §3, eq. 9–22, Fig. 13).

One job: from a linear corner (eq. 7) and the weights of eq. 20–22 build the generalised
plant of Fig. 13, check the standard solvability conditions, bisect gamma with SLICOT
``sb10fd`` (run in a child process with a timeout), accept a gamma only after an
independent check of the closed loop (stable and sup_ω σ̄ ≤ gamma on a dense, refined
grid), and return the final controller K with the in-loop block M of eq. 21 folded in.
It also produces the §3.6.2 SVD data (Fig. 14–16) and the Bode data of Fig. 17–18. (Some 700
lines: the weights, the plant builder, the bisection and the analysis all read the one
generalised plant of Fig. 13 and change together; the child-process plumbing of ``sb10fd`` is
``firmware_model.sb10fd``.)

Generalised plant (signals of eq. 12–17):

    exogenous w   = [w1 (z_lin^e), w2 (ż_r), w3 (F_zs),        scaled by W_w (eq. 20)
                     n1 (Δl̇_s noise), n2 (z̈_u noise), n3 (z̈_s noise), d (actuator)]
    control   u   = ż*_lin, the command to the actuator loop P_IL (eq. 15–17)
    performance z = W_z z̃ with z̃ = [z_lin^e − z_lin, z̈_s, Δl_t, z_lin, u] (eq. 13, 22)
    measured  y   = [Δl̇_s, z̈_u, z̈_s, M·(z_lin^e − z_lin)] (eq. 14, 21)

n1..n3 and d are the only additions to the paper: a documented, minimal regularisation
(DESIGN.md §4). Without them D21 (4 measurements, 3 disturbances) cannot have full row
rank and the actuator integrator z_lin is unreachable from w, so the Riccati problem is
singular. Their size is a fraction of the §4.1 sensor specifications and of the maximum
equivalent actuator speed; gamma does not depend on it (tests/test_hinf.py).

W_z5 acts on the command u (DESIGN.md §4: on the actuator output D12 would be zero).
W_z1 = g/s is realised through M: M = (s/ω_M + 1)/s has the state x_M = ∫(z_lin^e − z_lin),
so z1 = g·x_M and y4 = x_M + (z_lin^e − z_lin)/ω_M share the one free integrator, and the
integral action of W_z1 is reachable from u (paper §3.5).

State count (``tracking_weight_realisation``):

* "shared_integrator": z1 = g·x_M. The generalised plant has 5 (eq. 7) + 1 (P_IL)
  + 1 (M, shared with W_z1) + 3 (first-order W_z2, W_z3, W_z5) = 10 states, W_w and W_z4
  being static; sb10fd returns a 10-state K̂ for the input y4 = M e. The final K takes the
  raw error e = z_lin^e − z_lin (Fig. 13), so it carries its own M: K = K̂·diag(I₃, M),
  10 + 1 = 11 states.
* "lag_after_m" (config default): W_z1 = [g/(s/ω_M + 1)]·M, i.e. the penalty is a first-order lag fed by
  the M output (what a block-diagram tool builds from Fig. 13). Same single free integrator,
  same transfer functions, but an 11-state plant with one uncontrollable stable mode at
  −ω_M; K = 11 + 1 = 12 states, the count the paper reports.

Both give the same gamma and the same K(jω); in both, the modes of K at −ω_M = −2π rad/s
are exactly uncontrollable (M's zero cancels them), so the minimal controller has 10 states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from common.config import bounded
from firmware_model.linear_model import (
    IO_ZS_DDOT,
    IV_FZS,
    IV_ZLIN_DOT,
    IV_ZR_DOT,
    IX_DLS,
    IX_DLT,
    IX_ZLIN,
    IX_ZU_DOT,
    ComplexArray,
    FloatArray,
    LinearCornerParams,
    LoadForceEntry,
    StateSpace,
    dc_gain,
    frequency_response,
    quarter_car,
)
from firmware_model.sb10fd import Sb10fdTimeout, Sb10fdWorker

TWO_PI = 2.0 * math.pi

# ---------------------------------------------------------------------------------------
# Configuration (config/controller.yaml, section "hinf")
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FirstOrderWeight:
    """W(s) = gain·(s/(2π zero_hz) + 1)/(s/(2π pole_hz) + 1); an omitted zero/pole is absent."""

    gain: float = bounded(ge=0.0)
    zero_hz: float | None = bounded(gt=0.0, unit="Hz", default=None)
    pole_hz: float | None = bounded(gt=0.0, unit="Hz", default=None)

    def __post_init__(self) -> None:
        if self.zero_hz is not None and self.pole_hz is None:
            raise ValueError("a weight with a zero needs a pole (improper otherwise)")


@dataclass(frozen=True)
class InputWeights:
    """W_w1..W_w3 of eq. 20: maximum expected exogenous inputs."""

    zlin_command_m: float = bounded(gt=0.0, unit="m")
    road_velocity_m_s: float = bounded(gt=0.0, unit="m/s")
    load_force_n: float = bounded(gt=0.0, unit="N")


@dataclass(frozen=True)
class OutputWeights:
    """W_z1..W_z5 of eq. 22 (W_z1 = tracking_gain_per_s / s, realised through M)."""

    tracking_gain_per_s: float = bounded(gt=0.0, unit="1/(m s)")
    sprung_acceleration: FirstOrderWeight
    tyre_deflection: FirstOrderWeight
    actuator_displacement: FirstOrderWeight
    actuator_command: FirstOrderWeight


@dataclass(frozen=True)
class Regularisation:
    """Small sensor-noise and actuator-disturbance inputs that make the problem regular."""

    fraction: float = bounded(gt=0.0, le=1.0)
    zs_acc_spec_m_s2: float = bounded(gt=0.0, unit="m/s^2")
    zu_acc_spec_m_s2: float = bounded(gt=0.0, unit="m/s^2")
    lvdt_spec_m: float = bounded(gt=0.0, unit="m")
    lvdt_derivative_bandwidth_hz: float = bounded(gt=0.0, unit="Hz")
    max_equivalent_speed_m_s: float = bounded(gt=0.0, unit="m/s")
    # Size of the actuator input disturbance as a fraction of max_equivalent_speed_m_s;
    # None: the same fraction as the sensor-noise inputs.
    actuator_fraction: float | None = bounded(gt=0.0, le=1.0, default=None)


@dataclass(frozen=True)
class Bisection:
    """Gamma search, acceptance and final-synthesis settings (DESIGN.md §4)."""

    gamma_start: float = bounded(gt=0.0)
    gamma_max: float = bounded(gt=0.0)
    growth_factor: float = bounded(gt=1.0)
    rel_tol: float = bounded(gt=0.0, lt=1.0)
    max_trials: int = bounded(gt=0)
    synthesis_factor: float = bounded(ge=1.0)
    call_timeout_s: float = bounded(gt=0.0, unit="s")
    slycot_tol: float = bounded(gt=0.0, lt=1.0)


@dataclass(frozen=True)
class NormCheck:
    """Frequency grid of the independent H-inf norm check, and the stability margin."""

    omega_min_rad_s: float = bounded(gt=0.0, unit="rad/s")
    omega_max_rad_s: float = bounded(gt=0.0, unit="rad/s")
    grid_points: int = bounded(ge=10)
    refine_peaks: int = bounded(ge=1)
    refine_points: int = bounded(ge=3)
    refine_rounds: int = bounded(ge=1)
    stability_margin_rad_s: float = bounded(ge=0.0, unit="rad/s")


@dataclass(frozen=True)
class RankCheck:
    """Grid and tolerance of the solvability (rank) checks done before calling slycot."""

    omega_min_rad_s: float = bounded(gt=0.0, unit="rad/s")
    omega_max_rad_s: float = bounded(gt=0.0, unit="rad/s")
    grid_points: int = bounded(ge=10)
    rel_tol: float = bounded(gt=0.0, lt=1.0)


@dataclass(frozen=True)
class Analysis:
    """Frequency grid of the SVD and Bode data (Fig. 14–18) and the reported comfort check."""

    freq_min_hz: float = bounded(gt=0.0, unit="Hz")
    freq_max_hz: float = bounded(gt=0.0, unit="Hz")
    points: int = bounded(ge=10)
    attenuation_check_hz: float = bounded(gt=0.0, unit="Hz")


ExogenousInput = Literal["zlin_command", "road_velocity", "load_force"]
PRINTED_INPUT_ORDER: tuple[ExogenousInput, ExogenousInput, ExogenousInput] = (
    "zlin_command", "road_velocity", "load_force")  # eq. 12: w̃ = [z_lin^e, ż_r, F_zs]


@dataclass(frozen=True)
class Reading:
    """How the synthesis reads §3 where the printed text admits more than one reading.

    The defaults are the printed text: W_w1..W_w3 scale the inputs in the order of eq. 12,
    W_w3 is in N of the F_zs of eq. 7, F_zs acts on the sprung mass only (eq. 7's column),
    and the tyre damping of the synthesis model is the vehicle's. The readings study
    (``savgs readings``) switches each one to measure it."""

    input_weight_targets: tuple[ExogenousInput, ExogenousInput, ExogenousInput] = PRINTED_INPUT_ORDER
    load_force_scale: float = bounded(gt=0.0, default=1.0)
    load_force_entry: LoadForceEntry = "sprung_mass"
    tyre_damping_n_s_m: float | None = bounded(ge=0.0, unit="N s/m", default=None)

    def __post_init__(self) -> None:
        if sorted(self.input_weight_targets) != sorted(PRINTED_INPUT_ORDER):
            raise ValueError(f"input_weight_targets must name each of {list(PRINTED_INPUT_ORDER)} once, "
                             f"got {list(self.input_weight_targets)}")

    def input_scales(self, iw: InputWeights) -> dict[ExogenousInput, float]:
        """The physical size each exogenous input is scaled by (W_w of eq. 18, model units)."""
        printed = (iw.zlin_command_m, iw.road_velocity_m_s, iw.load_force_n)
        scales = dict(zip(self.input_weight_targets, printed, strict=True))
        scales["load_force"] *= self.load_force_scale
        return scales


@dataclass(frozen=True)
class HinfConfig:
    """Everything the synthesis needs besides the corner parameters."""

    input_weights: InputWeights
    output_weights: OutputWeights
    in_loop_zero_hz: float = bounded(gt=0.0, unit="Hz")
    actuator_bandwidth_hz: float = bounded(gt=0.0, unit="Hz")
    tracking_weight_realisation: Literal["shared_integrator", "lag_after_m"]
    regularisation: Regularisation
    bisection: Bisection
    norm_check: NormCheck
    rank_check: RankCheck
    analysis: Analysis
    reading: Reading = Reading()


# ---------------------------------------------------------------------------------------
# Errors
# ---------------------------------------------------------------------------------------


class RankConditionError(ValueError):
    """A standard H-inf solvability assumption fails; ``condition`` names which one."""

    def __init__(self, condition: str, detail: str) -> None:
        self.condition = condition
        super().__init__(f"H-inf plant violates {condition}: {detail}")


class SynthesisError(RuntimeError):
    """No gamma was accepted (all rejected, timed out or above gamma_max)."""


# ---------------------------------------------------------------------------------------
# Generalised plant (Fig. 13)
# ---------------------------------------------------------------------------------------

EXOGENOUS_NAMES = ("w_zlin_cmd", "w_zr_dot", "w_fzs", "n_dls_dot", "n_zu_ddot", "n_zs_ddot", "d_actuator")
N_PHYSICAL_EXOGENOUS = 3
PERFORMANCE_NAMES = ("z1_tracking", "z2_zs_ddot", "z3_dlt", "z4_zlin", "z5_command")
MEASUREMENT_NAMES = ("y1_dls_dot", "y2_zu_ddot", "y3_zs_ddot", "y4_tracking")
CONTROLLER_INPUT_NAMES = ("dls_dot_m_s", "zu_ddot_m_s2", "zs_ddot_m_s2", "tracking_error_m")
IW_CMD, IW_ROAD, IW_FORCE, IW_N_DLS, IW_N_ZU, IW_N_ZS, IW_ACT = range(len(EXOGENOUS_NAMES))
IY_TRACKING = MEASUREMENT_NAMES.index("y4_tracking")


@dataclass(frozen=True)
class GeneralisedPlant:
    """P of eq. 9: inputs [w, u], outputs [z, y]; ``system`` partitioned by the counts."""

    system: StateSpace
    n_exogenous: int
    n_control: int
    n_performance: int
    n_measurement: int
    state_names: tuple[str, ...]

    def blocks(self) -> dict[str, FloatArray]:
        """A, B1, B2, C1, C2, D11, D12, D21, D22."""
        s, nw, nz = self.system, self.n_exogenous, self.n_performance
        return {"A": s.a, "B1": s.b[:, :nw], "B2": s.b[:, nw:], "C1": s.c[:nz], "C2": s.c[nz:],
                "D11": s.d[:nz, :nw], "D12": s.d[:nz, nw:], "D21": s.d[nz:, :nw], "D22": s.d[nz:, nw:]}


class _Builder:
    """Assembles a state space row by row: every signal is a row over [x; inputs]."""

    def __init__(self, n_inputs: int) -> None:
        self.n_inputs = n_inputs
        self.state_names: list[str] = []
        self.derivatives: dict[int, FloatArray] = {}

    def new_state(self, name: str) -> int:
        self.state_names.append(name)
        return len(self.state_names) - 1

    def width(self) -> int:
        return len(self.state_names) + self.n_inputs

    def pad(self, row: FloatArray) -> FloatArray:
        """Rows are built while states are still being added: pad states, keep inputs last."""
        n_known = row.size - self.n_inputs
        out = np.zeros(self.width())
        out[:n_known] = row[:n_known]
        out[len(self.state_names):] = row[n_known:]
        return out

    def state(self, i: int) -> FloatArray:
        row = np.zeros(self.width())
        row[i] = 1.0
        return row

    def input(self, j: int) -> FloatArray:
        row = np.zeros(self.width())
        row[len(self.state_names) + j] = 1.0
        return row

    def weight(self, w: FirstOrderWeight, signal: FloatArray, name: str) -> FloatArray:
        """Output row of W(s)·signal; adds the filter state when W has a pole."""
        if w.pole_hz is None:
            return w.gain * self.pad(signal)
        omega_p = TWO_PI * w.pole_hz
        ratio = 0.0 if w.zero_hz is None else omega_p / (TWO_PI * w.zero_hz)
        i = self.new_state(name)
        self.derivatives[i] = omega_p * (self.pad(signal) - self.state(i))
        return w.gain * (ratio * self.pad(signal) + (1.0 - ratio) * self.state(i))

    def system(self, outputs: list[FloatArray]) -> StateSpace:
        n = len(self.state_names)
        rows = [self.pad(self.derivatives[i]) for i in range(n)]
        ab = np.array(rows).reshape(n, self.width())
        cd = np.array([self.pad(r) for r in outputs])
        return StateSpace(ab[:, :n], ab[:, n:], cd[:, :n], cd[:, n:])


def model_corner(corner: LinearCornerParams, reading: Reading) -> LinearCornerParams:
    """The corner the synthesis model uses: the vehicle's, with the reading's tyre damping."""
    if reading.tyre_damping_n_s_m is None:
        return corner
    return replace(corner, tyre_damping_n_s_m=reading.tyre_damping_n_s_m)


def _corner_signals(b: _Builder, corner: LinearCornerParams, road: FloatArray, force: FloatArray,
                    actuator_in: FloatArray, bandwidth_hz: float, reading: Reading) -> dict[str, FloatArray]:
    """Quarter car (eq. 7) driven through P_IL (eq. 17); returns the physical signal rows."""
    qc = quarter_car(model_corner(corner, reading), reading.load_force_entry)
    xs = [b.new_state(n) for n in ("zs_dot", "zu_dot", "dls", "dlt", "zlin")]
    il = b.new_state("zlin_dot (P_IL)")
    omega_il = TWO_PI * bandwidth_hz
    b.derivatives[il] = omega_il * (b.pad(actuator_in) - b.state(il))
    v = {IV_ZR_DOT: b.pad(road), IV_FZS: b.pad(force), IV_ZLIN_DOT: b.state(il)}

    def row(a_row: FloatArray, b_row: FloatArray) -> FloatArray:
        out = sum(a_row[j] * b.state(xs[j]) for j in range(len(xs)))
        return out + sum(b_row[k] * b.pad(v[k]) for k in v)

    for i, xi in enumerate(xs):
        b.derivatives[xi] = row(qc.a[i], qc.b[i])
    return {"zs_ddot": row(qc.c[IO_ZS_DDOT], qc.d[IO_ZS_DDOT]), "zu_ddot": b.derivatives[xs[IX_ZU_DOT]],
            "dls_dot": b.derivatives[xs[IX_DLS]], "dlt": b.state(xs[IX_DLT]), "zlin": b.state(xs[IX_ZLIN]),
            "zlin_dot": b.state(il)}


def regularisation_sizes(reg: Regularisation) -> dict[str, float]:
    """Std-dev-like sizes of the four regularising inputs: fraction × §4.1 spec for the sensor
    noises, actuator_fraction (default: fraction) × the maximum equivalent speed for the actuator."""
    lvdt_rate_m_s = reg.lvdt_spec_m * TWO_PI * reg.lvdt_derivative_bandwidth_hz
    actuator = reg.fraction if reg.actuator_fraction is None else reg.actuator_fraction
    return {"n_dls_dot": reg.fraction * lvdt_rate_m_s, "n_zu_ddot": reg.fraction * reg.zu_acc_spec_m_s2,
            "n_zs_ddot": reg.fraction * reg.zs_acc_spec_m_s2,
            "d_actuator": actuator * reg.max_equivalent_speed_m_s}


def generalised_plant(corner: LinearCornerParams, cfg: HinfConfig) -> GeneralisedPlant:
    """P of Fig. 13 with the weights of eq. 20–22, M of eq. 21 and P_IL of eq. 17."""
    nw = len(EXOGENOUS_NAMES)
    b = _Builder(n_inputs=nw + 1)
    iw, ow = cfg.input_weights, cfg.output_weights
    sizes = regularisation_sizes(cfg.regularisation)
    w = [b.input(j) for j in range(nw)]
    u = b.input(nw)
    scale = cfg.reading.input_scales(iw)
    sig = _corner_signals(b, corner, scale["road_velocity"] * w[IW_ROAD], scale["load_force"] * w[IW_FORCE],
                          u + sizes["d_actuator"] * w[IW_ACT], cfg.actuator_bandwidth_hz, cfg.reading)
    error = scale["zlin_command"] * b.pad(w[IW_CMD]) - b.pad(sig["zlin"])
    xm = b.new_state("M integrator (shared with W_z1)")
    b.derivatives[xm] = error
    omega_m = TWO_PI * cfg.in_loop_zero_hz
    m_out = b.state(xm) + b.pad(error) / omega_m
    if cfg.tracking_weight_realisation == "shared_integrator":
        z1 = ow.tracking_gain_per_s * b.state(xm)
    else:  # W_z1 = [g/(s/ω_M + 1)]·M: adds a stable mode that u cannot reach (paper's 12 states)
        lag = FirstOrderWeight(gain=ow.tracking_gain_per_s, pole_hz=cfg.in_loop_zero_hz)
        z1 = b.weight(lag, m_out, "W_z1 lag after M")
    z = [z1,
         b.weight(ow.sprung_acceleration, sig["zs_ddot"], "W_z2"),
         b.weight(ow.tyre_deflection, sig["dlt"], "W_z3"),
         b.weight(ow.actuator_displacement, sig["zlin"], "W_z4"),
         b.weight(ow.actuator_command, u, "W_z5")]
    y = [b.pad(sig["dls_dot"]) + sizes["n_dls_dot"] * b.pad(w[IW_N_DLS]),
         b.pad(sig["zu_ddot"]) + sizes["n_zu_ddot"] * b.pad(w[IW_N_ZU]),
         b.pad(sig["zs_ddot"]) + sizes["n_zs_ddot"] * b.pad(w[IW_N_ZS]),
         b.pad(m_out)]
    return GeneralisedPlant(b.system(z + y), nw, 1, len(z), len(y), tuple(b.state_names))


def physical_interconnection(corner: LinearCornerParams, cfg: HinfConfig) -> GeneralisedPlant:
    """The unscaled loop: inputs [z_lin^e, ż_r, F_zs, u], outputs [z̃ (eq. 13), y_K].

    y_K = [Δl̇_s, z̈_u, z̈_s, z_lin^e − z_lin] are the inputs of the final controller K
    (M inside K); no weights, no regularisation. Used for Fig. 18 and loop checks."""
    b = _Builder(n_inputs=N_PHYSICAL_EXOGENOUS + 1)
    w = [b.input(j) for j in range(N_PHYSICAL_EXOGENOUS)]
    u = b.input(N_PHYSICAL_EXOGENOUS)
    sig = _corner_signals(b, corner, w[IW_ROAD], w[IW_FORCE], u, cfg.actuator_bandwidth_hz, cfg.reading)
    error = b.pad(w[IW_CMD]) - b.pad(sig["zlin"])
    z = [error, sig["zs_ddot"], sig["dlt"], sig["zlin"], u]
    y = [sig["dls_dot"], sig["zu_ddot"], sig["zs_ddot"], error]
    return GeneralisedPlant(b.system(z + y), N_PHYSICAL_EXOGENOUS, 1, len(z), len(y), tuple(b.state_names))


# ---------------------------------------------------------------------------------------
# Solvability checks (done before slycot: never a hang, never a Fortran error)
# ---------------------------------------------------------------------------------------


def _rel_rank_margin(m: np.ndarray) -> float:
    """σ_min/σ_max over min(rows, cols) singular values (0 for a zero matrix)."""
    s = np.linalg.svd(m, compute_uv=False)
    if s.size == 0 or s[0] == 0.0:
        return 0.0
    return float(s[-1] / s[0])


def rank_condition_margins(plant: GeneralisedPlant, rc: RankCheck) -> dict[str, float]:
    """Relative rank margin (σ_min/σ_max) of each standard assumption; < rc.rel_tol fails."""
    p = plant.blocks()
    a, b1, b2, c1, c2 = p["A"], p["B1"], p["B2"], p["C1"], p["C2"]
    d12, d21 = p["D12"], p["D21"]
    n = a.shape[0]
    eye = np.eye(n)
    margins: dict[str, float] = {"D12 full column rank": _rel_rank_margin(d12) if d12.shape[0] >= d12.shape[1]
                                 else 0.0,
                                 "D21 full row rank": _rel_rank_margin(d21) if d21.shape[1] >= d21.shape[0]
                                 else 0.0}
    lam = np.linalg.eigvals(a)
    unstable = lam[lam.real >= 0.0]
    margins["(A,B2) stabilisable"] = min((_rel_rank_margin(np.hstack([a - lam_i * eye, b2])) for lam_i in unstable),
                                         default=1.0)
    margins["(C2,A) detectable"] = min((_rel_rank_margin(np.vstack([a - lam_i * eye, c2])) for lam_i in unstable),
                                       default=1.0)
    omega = np.concatenate([[0.0], np.geomspace(rc.omega_min_rad_s, rc.omega_max_rad_s, rc.grid_points)])
    a3 = min(_rel_rank_margin(np.block([[a - 1j * w * eye, b2], [c1, d12]])) for w in omega)
    a4 = min(_rel_rank_margin(np.block([[a - 1j * w * eye, b1], [c2, d21]])) for w in omega)
    margins["A3: [A-jwI B2; C1 D12] full column rank on the jw axis"] = a3
    margins["A4: [A-jwI B1; C2 D21] full row rank on the jw axis"] = a4
    return margins


def check_rank_conditions(plant: GeneralisedPlant, rc: RankCheck) -> None:
    """Raise RankConditionError naming the first failed assumption (D12, D21, ...)."""
    for name, margin in rank_condition_margins(plant, rc).items():
        if margin < rc.rel_tol:
            raise RankConditionError(name, f"relative rank margin {margin:.3g} < tolerance {rc.rel_tol:g}")


# ---------------------------------------------------------------------------------------
# Closed loop and the independent H-inf norm check
# ---------------------------------------------------------------------------------------


def lower_lft(plant: GeneralisedPlant, k: StateSpace) -> StateSpace:
    """F_l(P, K) of eq. 9 in state space (states [x_P; x_K])."""
    p = plant.blocks()
    a, b1, b2, c1, c2 = p["A"], p["B1"], p["B2"], p["C1"], p["C2"]
    d11, d12, d21, d22 = p["D11"], p["D12"], p["D21"], p["D22"]
    ak, bk, ck, dk = k.a, k.b, k.c, k.d
    r = np.linalg.inv(np.eye(d22.shape[0]) - d22 @ dk)  # y = R (C2 x + D22 Ck xk + D21 w)
    dk_r = dk @ r
    # u = Ck xk + Dk y  =>  u = (I + Dk R D22) Ck xk + Dk R C2 x + Dk R D21 w
    s = np.eye(dk.shape[0]) + dk_r @ d22
    a_cl = np.block([[a + b2 @ dk_r @ c2, b2 @ s @ ck], [bk @ r @ c2, ak + bk @ r @ d22 @ ck]])
    b_cl = np.vstack([b1 + b2 @ dk_r @ d21, bk @ r @ d21])
    c_cl = np.hstack([c1 + d12 @ dk_r @ c2, d12 @ s @ ck])
    d_cl = d11 + d12 @ dk_r @ d21
    return StateSpace(a_cl, b_cl, c_cl, d_cl)


def max_singular_values(sys: StateSpace, omega_rad_s: FloatArray) -> FloatArray:
    """σ̄(G(jω)) on a grid."""
    return np.linalg.svd(frequency_response(sys, omega_rad_s), compute_uv=False)[:, 0]


def hinf_norm(sys: StateSpace, nc: NormCheck) -> tuple[float, float]:
    """sup_ω σ̄ on a log grid (plus ω = 0 and ∞), refined around the largest local peaks.

    Returns (norm, ω of the peak in rad/s; inf for the feedthrough). ``sys`` must be stable."""
    omega = np.geomspace(nc.omega_min_rad_s, nc.omega_max_rad_s, nc.grid_points)
    sv = max_singular_values(sys, omega)
    best, best_w = float(np.linalg.norm(sys.d, 2)), math.inf
    dc = float(np.linalg.norm(dc_gain(sys), 2))
    if dc > best:
        best, best_w = dc, 0.0
    interior = np.flatnonzero((sv[1:-1] >= sv[:-2]) & (sv[1:-1] >= sv[2:])) + 1
    candidates = sorted(set(interior.tolist()) | {int(np.argmax(sv))}, key=lambda i: -sv[i])
    for i in candidates[: nc.refine_peaks]:
        lo, hi = omega[max(i - 1, 0)], omega[min(i + 1, omega.size - 1)]
        for _ in range(nc.refine_rounds):
            fine = np.geomspace(lo, hi, nc.refine_points)
            fsv = max_singular_values(sys, fine)
            j = int(np.argmax(fsv))
            if fsv[j] > best:
                best, best_w = float(fsv[j]), float(fine[j])
            lo, hi = fine[max(j - 1, 0)], fine[min(j + 1, fine.size - 1)]
    if sv.max() > best:  # only possible if refinement skipped the global grid max
        best, best_w = float(sv.max()), float(omega[int(np.argmax(sv))])
    return best, best_w


def is_stable(sys: StateSpace, margin_rad_s: float) -> bool:
    """All poles strictly left of −margin."""
    return bool(np.all(sys.poles().real < -margin_rad_s)) if sys.n_states else True


# ---------------------------------------------------------------------------------------
# Bisection and final synthesis
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class GammaTrial:
    """One sb10fd call and its independent check."""

    gamma: float
    accepted: bool
    reason: str
    checked_norm: float | None


@dataclass(frozen=True)
class HinfDesign:
    """Result of ``synthesise``: K̂ (plant input y4 = M e), K (raw e, M folded in) and the proof."""

    plant: GeneralisedPlant
    k_hat: StateSpace
    controller: StateSpace
    gamma_best: float
    gamma_synthesis: float
    checked_norm: float
    omega_peak_rad_s: float
    trials: tuple[GammaTrial, ...]


def _try_gamma(plant: GeneralisedPlant, gamma: float, worker: Sb10fdWorker, cfg: HinfConfig
               ) -> tuple[GammaTrial, StateSpace | None, float]:
    try:
        answer = worker.call(plant, gamma, cfg.bisection.slycot_tol)
    except Sb10fdTimeout as exc:
        return GammaTrial(gamma, False, f"timeout: {exc}", None), None, math.nan
    if answer[0] != "ok":
        return GammaTrial(gamma, False, f"sb10fd info {answer[1]}: {answer[2].splitlines()[0]}", None), None, math.nan
    ak, bk, ck, dk, _rcond = answer[1]
    k_hat = StateSpace(ak, bk, ck, dk)
    cl = lower_lft(plant, k_hat)
    if not is_stable(cl, cfg.norm_check.stability_margin_rad_s):
        worst = float(cl.poles().real.max())
        return GammaTrial(gamma, False, f"closed loop unstable (max Re pole {worst:.3g})", None), None, math.nan
    norm, omega_peak = hinf_norm(cl, cfg.norm_check)
    if norm > gamma:
        return GammaTrial(gamma, False, f"checked norm {norm:.6g} > gamma", norm), None, math.nan
    return GammaTrial(gamma, True, "ok", norm), k_hat, omega_peak


def bisect_gamma(plant: GeneralisedPlant, cfg: HinfConfig, worker: Sb10fdWorker
                 ) -> tuple[float, tuple[GammaTrial, ...]]:
    """Smallest accepted gamma to rel_tol: grow from gamma_start until accepted, shrink, bisect."""
    bs = cfg.bisection
    trials: list[GammaTrial] = []

    def accepted(g: float) -> bool:
        if len(trials) >= bs.max_trials:
            raise SynthesisError(f"no convergence within {bs.max_trials} sb10fd trials")
        trial = _try_gamma(plant, g, worker, cfg)[0]
        trials.append(trial)
        return trial.accepted

    hi = bs.gamma_start
    while not accepted(hi):
        hi *= bs.growth_factor
        if hi > bs.gamma_max:
            last = trials[-1].reason if trials else ""
            raise SynthesisError(f"no gamma ≤ {bs.gamma_max:g} accepted (last: {last})")
    lo = hi / bs.growth_factor
    while accepted(lo):
        hi, lo = lo, lo / bs.growth_factor
    while hi / lo - 1.0 > bs.rel_tol:
        mid = math.sqrt(hi * lo)
        if accepted(mid):
            hi = mid
        else:
            lo = mid
    return hi, tuple(trials)


def with_in_loop_block(k_hat: StateSpace, in_loop_zero_hz: float) -> StateSpace:
    """K = K̂·diag(I, M): the controller that takes the raw tracking error (Fig. 13)."""
    omega_m = TWO_PI * in_loop_zero_hz
    n, nin = k_hat.n_states, k_hat.n_inputs
    b_e = k_hat.b[:, IY_TRACKING:IY_TRACKING + 1]
    d_e = k_hat.d[:, IY_TRACKING:IY_TRACKING + 1]
    a = np.block([[k_hat.a, b_e], [np.zeros((1, n)), np.zeros((1, 1))]])
    m_in = np.zeros((1, nin))
    m_in[0, IY_TRACKING] = 1.0
    scale = np.ones(nin)
    scale[IY_TRACKING] = 1.0 / omega_m
    b = np.vstack([k_hat.b * scale, m_in])
    c = np.hstack([k_hat.c, d_e])
    d = k_hat.d * scale
    return StateSpace(a, b, c, d)


def synthesise(corner: LinearCornerParams, cfg: HinfConfig) -> HinfDesign:
    """Check, bisect, synthesise at synthesis_factor × best gamma and verify (DESIGN.md §4)."""
    plant = generalised_plant(corner, cfg)
    check_rank_conditions(plant, cfg.rank_check)
    with Sb10fdWorker(cfg.bisection.call_timeout_s) as worker:
        gamma_best, trials = bisect_gamma(plant, cfg, worker)
        gamma_syn = cfg.bisection.synthesis_factor * gamma_best
        final, k_hat, omega_peak = _try_gamma(plant, gamma_syn, worker, cfg)
    if k_hat is None or final.checked_norm is None:
        raise SynthesisError(f"final synthesis at gamma {gamma_syn:.6g} rejected: {final.reason}")
    return HinfDesign(plant, k_hat, with_in_loop_block(k_hat, cfg.in_loop_zero_hz), gamma_best, gamma_syn,
                      final.checked_norm, omega_peak, (*trials, final))


def controller_order_breakdown(plant: GeneralisedPlant, design: HinfDesign) -> dict[str, int]:
    """Where the controller's states come from (see the module docstring)."""
    return {"generalised_plant": plant.system.n_states, "k_hat": design.k_hat.n_states,
            "in_loop_block_M": design.controller.n_states - design.k_hat.n_states,
            "controller": design.controller.n_states}


# ---------------------------------------------------------------------------------------
# Analysis data: §3.6.2 SVD (Fig. 14–16) and Bode (Fig. 17–18)
# ---------------------------------------------------------------------------------------


def analysis_frequencies_hz(an: Analysis) -> FloatArray:
    return np.geomspace(an.freq_min_hz, an.freq_max_hz, an.points)


def _restrict_inputs(sys: StateSpace, n: int) -> StateSpace:
    return StateSpace(sys.a, sys.b[:, :n], sys.c, sys.d[:, :n])


def _open_loop(plant: GeneralisedPlant, n_inputs: int) -> StateSpace:
    """P11 (u = 0) restricted to the first ``n_inputs`` exogenous inputs."""
    s = plant.system
    return StateSpace(s.a, s.b[:, :n_inputs], s.c[: plant.n_performance], s.d[: plant.n_performance, :n_inputs])


def _svd(resp: ComplexArray) -> dict[str, FloatArray]:
    u, s, vh = np.linalg.svd(resp)
    r = s.shape[1]
    with np.errstate(divide="ignore"):
        cond = s[:, 0] / s[:, -1]
    return {"sigma": s, "condition": cond,
            "output_directions": np.abs(u[:, :, :r]) ** 2,          # (f, outputs, path): |U|² per column
            "input_directions": np.abs(np.conj(np.swapaxes(vh, 1, 2))) ** 2}  # (f, inputs, path)


def svd_data(design: HinfDesign, corner: LinearCornerParams, cfg: HinfConfig) -> dict[str, FloatArray]:
    """σ_i, κ and singular-direction compositions (eq. 19) for the three systems of Fig. 14–16."""
    f_hz = analysis_frequencies_hz(cfg.analysis)
    omega = TWO_PI * f_hz
    phys = physical_interconnection(corner, cfg)
    cl_w = _restrict_inputs(lower_lft(design.plant, design.k_hat), N_PHYSICAL_EXOGENOUS)
    systems = {"open_loop_unweighted": _open_loop(phys, N_PHYSICAL_EXOGENOUS),
               "open_loop_weighted": _open_loop(design.plant, N_PHYSICAL_EXOGENOUS),
               "closed_loop_weighted": cl_w}
    out: dict[str, FloatArray] = {"frequency_hz": f_hz}
    for name, system in systems.items():
        for key, arr in _svd(frequency_response(system, omega)).items():
            out[f"{name}.{key}"] = arr
    return out


def closed_loop_physical(design: HinfDesign, corner: LinearCornerParams, cfg: HinfConfig) -> StateSpace:
    """Unscaled closed loop [z_lin^e, ż_r, F_zs] → z̃ with the final K (M inside K)."""
    return lower_lft(physical_interconnection(corner, cfg), design.controller)


def bode_data(design: HinfDesign, corner: LinearCornerParams, cfg: HinfConfig) -> dict[str, FloatArray]:
    """|K(jω)| (Fig. 17) and open- vs closed-loop unscaled |z̃/w̃| (Fig. 18), as magnitudes."""
    f_hz = analysis_frequencies_hz(cfg.analysis)
    omega = TWO_PI * f_hz
    phys = physical_interconnection(corner, cfg)
    return {"frequency_hz": f_hz,
            "controller_mag": np.abs(frequency_response(design.controller, omega)),
            "open_loop_mag": np.abs(frequency_response(_open_loop(phys, N_PHYSICAL_EXOGENOUS), omega)),
            "closed_loop_mag": np.abs(frequency_response(closed_loop_physical(design, corner, cfg), omega))}


PHYS_CMD, PHYS_ROAD, PHYS_FORCE = range(N_PHYSICAL_EXOGENOUS)
PHYS_ERROR, PHYS_ZS_DDOT, PHYS_DLT, PHYS_ZLIN, PHYS_COMMAND = range(len(PERFORMANCE_NAMES))


def road_to_sprung_attenuation_db(design: HinfDesign, corner: LinearCornerParams, cfg: HinfConfig,
                                  frequency_hz: float) -> float:
    """20·log10 |ż_r → z̈_s| closed over open loop at one frequency (negative = attenuation)."""
    omega = np.array([TWO_PI * frequency_hz])
    phys = physical_interconnection(corner, cfg)
    ol = frequency_response(_open_loop(phys, N_PHYSICAL_EXOGENOUS), omega)[0, PHYS_ZS_DDOT, PHYS_ROAD]
    cl = frequency_response(closed_loop_physical(design, corner, cfg), omega)[0, PHYS_ZS_DDOT, PHYS_ROAD]
    return float(20.0 * np.log10(abs(cl) / abs(ol)))


def tracking_dc_gain(design: HinfDesign, corner: LinearCornerParams, cfg: HinfConfig) -> float:
    """Closed-loop DC gain z_lin^e → z_lin (1 for zero steady-state error, §3.6.2)."""
    return float(dc_gain(closed_loop_physical(design, corner, cfg))[PHYS_ZLIN, PHYS_CMD])
