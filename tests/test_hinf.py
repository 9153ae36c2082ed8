"""H-inf synthesis (paper §3, eq. 9–22; DESIGN.md §4): verified gamma, order, loop figures, failures."""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import control
import numpy as np
import pytest
import slycot

from firmware_model import hinf, sb10fd
from firmware_model.linear_model import StateSpace, frequency_response
from tests.conftest import NOMINAL

CONFIG = Path(__file__).resolve().parent.parent / "config" / "controller.yaml"
CHECK_OMEGA_RAD_S = 2 * math.pi * np.array([0.05, 0.5, 1.5, 5.0, 12.0, 60.0, 300.0])




def _with_fraction(cfg: hinf.HinfConfig, fraction: float) -> hinf.HinfConfig:
    """Every regularising input (sensor noises and actuator disturbance) at ``fraction``."""
    return dataclasses.replace(cfg, regularisation=dataclasses.replace(cfg.regularisation, fraction=fraction,
                                                                       actuator_fraction=fraction))


def test_actuator_disturbance_has_its_own_size(cfg: hinf.HinfConfig) -> None:
    reg = cfg.regularisation
    shared = hinf.regularisation_sizes(dataclasses.replace(reg, actuator_fraction=None))
    split = hinf.regularisation_sizes(dataclasses.replace(reg, actuator_fraction=0.05))
    assert shared["d_actuator"] == pytest.approx(reg.fraction * reg.max_equivalent_speed_m_s)
    assert split["d_actuator"] == pytest.approx(0.05 * reg.max_equivalent_speed_m_s)
    assert {k: v for k, v in split.items() if k != "d_actuator"} == {k: v for k, v in shared.items()
                                                                      if k != "d_actuator"}


def test_gamma_is_verified_and_in_the_expected_band(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    # DESIGN.md §4 expects 3.6–3.8 for 50–57 kg and 100–200 N s/m tyre damping (measured: 3.618).
    assert 3.6 <= design.gamma_best <= 3.8
    assert design.gamma_synthesis == pytest.approx(cfg.bisection.synthesis_factor * design.gamma_best)
    assert design.checked_norm <= design.gamma_synthesis
    # bisection honesty: the best gamma was accepted and a gamma just below it was refused
    accepted = [t for t in design.trials if t.accepted]
    refused = [t for t in design.trials if not t.accepted]
    assert min(t.gamma for t in accepted) == design.gamma_best
    below = max(t.gamma for t in refused if t.gamma < design.gamma_best)
    assert design.gamma_best / below - 1 <= cfg.bisection.rel_tol
    assert all(t.checked_norm is not None and t.checked_norm <= t.gamma for t in accepted)


def test_checked_norm_agrees_with_slicot_ab13dd(design: hinf.HinfDesign) -> None:
    """Independent L-inf norm (Bruinsma–Steinbuch, SLICOT AB13DD) of the weighted closed loop."""
    cl = hinf.lower_lft(design.plant, design.k_hat)
    n, m, p = cl.n_states, cl.n_inputs, cl.n_outputs
    norm, _omega = slycot.ab13dd("C", "I", "N", "D", n, m, p, cl.a, np.eye(n), cl.b, cl.c, cl.d)
    assert design.checked_norm == pytest.approx(float(norm), rel=1e-6)
    assert hinf.is_stable(cl, 0.0)


def test_controller_order_and_its_derivation(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    """Config default (W_z1 = g/(s/ω_M+1)·M): 11-state plant + M = 12, as the paper reports.
    The shared-integrator realisation gives 11; same gamma, same K(jω); minimal order 10 in both."""
    assert cfg.tracking_weight_realisation == "lag_after_m"
    assert hinf.controller_order_breakdown(design.plant, design) == {
        "generalised_plant": 11, "k_hat": 11, "in_loop_block_M": 1, "controller": 12}
    shared = hinf.synthesise(NOMINAL, dataclasses.replace(cfg, tracking_weight_realisation="shared_integrator"))
    assert shared.controller.n_states == 11
    assert shared.gamma_best == pytest.approx(design.gamma_best, rel=1e-9)
    k12 = frequency_response(design.controller, CHECK_OMEGA_RAD_S)
    k11 = frequency_response(shared.controller, CHECK_OMEGA_RAD_S)
    assert np.max(np.abs(k12 - k11) / np.abs(k12).max(axis=(1, 2), keepdims=True)) < 1e-6
    for k in (design.controller, shared.controller):
        assert control.minreal(control.ss(k.a, k.b, k.c, k.d), tol=1e-6, verbose=False).nstates == 10


def test_final_controller_contains_m(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    """Weighted closed loop with K̂ equals W_z · (unscaled loop with K = K̂ diag(I, M)) · W_w."""
    cl_w = hinf.lower_lft(design.plant, design.k_hat)
    cl_p = hinf.closed_loop_physical(design, NOMINAL, cfg)
    w = CHECK_OMEGA_RAD_S
    s = 1j * w
    ow, iw = cfg.output_weights, cfg.input_weights

    def first_order(wt: hinf.FirstOrderWeight) -> np.ndarray:
        num = s / (2 * math.pi * wt.zero_hz) + 1 if wt.zero_hz else np.ones_like(s)
        den = s / (2 * math.pi * wt.pole_hz) + 1 if wt.pole_hz else np.ones_like(s)
        return wt.gain * num / den

    wz = np.stack([ow.tracking_gain_per_s / s, first_order(ow.sprung_acceleration),
                   first_order(ow.tyre_deflection), first_order(ow.actuator_displacement),
                   first_order(ow.actuator_command)], axis=1)
    ww = np.array([iw.zlin_command_m, iw.road_velocity_m_s, iw.load_force_n])
    expected = wz[:, :, None] * frequency_response(cl_p, w) * ww[None, None, :]
    got = frequency_response(cl_w, w)[:, :, : hinf.N_PHYSICAL_EXOGENOUS]
    assert np.allclose(got, expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())
    # and the M integrator lives in K: K has a pole at s = 0, K̂ has none
    assert np.min(np.abs(design.controller.poles())) < 1e-9
    assert np.min(np.abs(design.k_hat.poles())) > 1e-4


def test_comfort_and_tracking(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    """§3.6.2 / DESIGN.md §4: road→sprung acceleration ≥ 6 dB down at 2 Hz; zero steady-state error."""
    assert hinf.road_to_sprung_attenuation_db(design, NOMINAL, cfg, 2.0) <= -6.0
    assert hinf.tracking_dc_gain(design, NOMINAL, cfg) == pytest.approx(1.0, abs=0.01)
    assert hinf.is_stable(hinf.closed_loop_physical(design, NOMINAL, cfg), 0.0)


def test_gamma_insensitive_to_regularisation_over_1000x(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    fractions = (1e-4, 1e-3, 1e-2, 1e-1)
    assert fractions[-1] / fractions[0] >= 1000
    gammas = [hinf.synthesise(NOMINAL, _with_fraction(cfg, f)).gamma_best for f in fractions]
    # measured: 3.675, 3.618, 3.618, 3.647 (nominal fraction 0.01 → 3.618)
    assert max(gammas) / min(gammas) - 1 < 0.025
    assert all(g / design.gamma_best - 1 < 0.025 for g in gammas)


def test_rank_conditions_pass_for_the_nominal_plant(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    margins = hinf.rank_condition_margins(design.plant, cfg.rank_check)
    assert len(margins) == 6
    assert min(margins.values()) > 1e3 * cfg.rank_check.rel_tol


def _no_slycot(*_a: object, **_k: object) -> None:
    raise AssertionError("slycot must not be called for a plant that fails the rank checks")


def test_zero_w_z5_names_d12_without_calling_slycot(cfg: hinf.HinfConfig, monkeypatch: pytest.MonkeyPatch) -> None:
    ow = cfg.output_weights
    bad = dataclasses.replace(cfg, output_weights=dataclasses.replace(
        ow, actuator_command=dataclasses.replace(ow.actuator_command, gain=0.0)))
    monkeypatch.setattr(sb10fd.Sb10fdWorker, "call", _no_slycot)
    with pytest.raises(hinf.RankConditionError, match="D12 full column rank") as info:
        hinf.synthesise(NOMINAL, bad)
    assert info.value.condition == "D12 full column rank"
    assert isinstance(info.value, ValueError)


def test_unregularised_plant_names_d21(cfg: hinf.HinfConfig, monkeypatch: pytest.MonkeyPatch) -> None:
    """The paper's 4 measurements and 3 disturbances: D21 cannot have full row rank."""
    monkeypatch.setattr(sb10fd.Sb10fdWorker, "call", _no_slycot)
    with pytest.raises(hinf.RankConditionError, match="D21 full row rank"):
        hinf.synthesise(NOMINAL, _with_fraction(cfg, 1e-15))


def test_missing_actuator_disturbance_names_the_jw_axis_condition(design: hinf.HinfDesign,
                                                                  cfg: hinf.HinfConfig) -> None:
    """Without d, the actuator integrator z_lin is unreachable from w: A4 fails at ω = 0."""
    s = design.plant.system
    b = s.b.copy()
    b[:, hinf.EXOGENOUS_NAMES.index("d_actuator")] = 0.0
    plant = dataclasses.replace(design.plant, system=StateSpace(s.a, b, s.c, s.d))
    with pytest.raises(hinf.RankConditionError, match="A4"):
        hinf.check_rank_conditions(plant, cfg.rank_check)


def test_a_hung_sb10fd_child_is_killed_at_the_deadline(design: hinf.HinfDesign) -> None:
    timeout_s = 0.5
    worker = sb10fd.Sb10fdWorker(timeout_s, child_code="import time; time.sleep(600)")
    start = time.monotonic()
    with worker, pytest.raises(sb10fd.Sb10fdTimeout):
        worker.call(design.plant, 10.0, 1e-8)
    assert time.monotonic() - start < 60.0  # bounded by the deadline, not by the child
    assert worker._proc is None  # killed, a fresh child would be started on the next call


def test_sb10fd_failure_is_reported_as_data(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    with sb10fd.Sb10fdWorker(cfg.bisection.call_timeout_s) as worker:
        trial, k_hat, _ = hinf._try_gamma(design.plant, 0.5 * design.gamma_best, worker, cfg)
    assert not trial.accepted and k_hat is None
    assert trial.reason.startswith(("sb10fd info", "closed loop unstable", "checked norm"))


def test_svd_data(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    data = hinf.svd_data(design, NOMINAL, cfg)
    nf = cfg.analysis.points
    for name in ("open_loop_unweighted", "open_loop_weighted", "closed_loop_weighted"):
        sig = data[f"{name}.sigma"]
        assert sig.shape == (nf, 3)
        assert np.all(np.diff(sig, axis=1) <= 0)
        assert np.allclose(data[f"{name}.input_directions"].sum(axis=1), 1.0)
        assert np.allclose(data[f"{name}.output_directions"].sum(axis=1), 1.0)
        assert data[f"{name}.output_directions"].shape == (nf, 5, 3)
    # weights reduce the condition number by orders of magnitude in 0.1–100 Hz (§3.6.2, Fig. 14)
    band = (data["frequency_hz"] > 0.1) & (data["frequency_hz"] < 100)
    ratio = data["open_loop_unweighted.condition"][band] / data["open_loop_weighted.condition"][band]
    assert np.min(ratio) > 100
    # closed loop: σ̄ bounded by the checked norm everywhere on the analysis grid
    assert data["closed_loop_weighted.sigma"][:, 0].max() <= design.checked_norm * (1 + 1e-9)


def test_bode_data(design: hinf.HinfDesign, cfg: hinf.HinfConfig) -> None:
    data = hinf.bode_data(design, NOMINAL, cfg)
    nf = cfg.analysis.points
    assert data["controller_mag"].shape == (nf, 1, 4)
    assert data["open_loop_mag"].shape == data["closed_loop_mag"].shape == (nf, 5, 3)
    # the tracking channel of K has integral action (M): −20 dB/decade at very low frequency
    # (measured: it only dominates below ~0.01 Hz, K̂ has a zero at −0.0054 rad/s)
    k_err = np.abs(frequency_response(design.controller, 2 * math.pi * np.array([1e-4, 1e-3]))[:, 0, 3])
    assert k_err[0] / k_err[1] == pytest.approx(10.0, rel=0.05)
    # Fig. 17: the tracking-error gain dominates K at low frequency (paper §3.6.2)
    low = data["controller_mag"][0, 0]
    assert np.argmax(low) == 3
