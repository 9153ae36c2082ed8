"""The H-inf controller of one corner, from its YAML to a verified discrete artifact (paper §3).

One job: synthesise the §3.5 H-inf controller (``firmware_model.hinf.synthesise``, eqs. 16-24),
discretise it with Tustin at the control rate (§3.6, ``firmware_model.discretise``) and pack the
result, its provenance hash and the verification figures (γ, road-to-sprung attenuation in dB,
tracking DC gain, pole radii, Tustin error) into a ``ControllerArtifact``. Nothing is written:
``savgs synth`` and ``savgs.controller_source`` write the artifact where they need it.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from common.config import ConfigError, load_yaml
from common.paths import portable_path
from dbc.contract import control_rate_hz, load_contract
from firmware_model.artifact import ControllerArtifact, controller_config_hash
from firmware_model.discretise import DiscretisationConfig, discretise_controller, load_discretisation
from firmware_model.hinf import (
    CONTROLLER_INPUT_NAMES,
    HinfConfig,
    RankConditionError,
    SynthesisError,
    physical_interconnection,
    road_to_sprung_attenuation_db,
    synthesise,
    tracking_dc_gain,
)
from firmware_model.vehicle import corner_design, load_vehicle


@dataclasses.dataclass(frozen=True)
class SynthesisResult:
    """The artifact plus what made it (for the §3.6.2 SVD and Fig. 17/18 Bode data)."""

    artifact: ControllerArtifact
    design: Any                 # firmware_model.hinf design (continuous controller, γ, trials)
    cfg: HinfConfig
    dcfg: DiscretisationConfig
    corner: Any                 # the corner's linear parameters (eq. 7 model)
    disc: Any                   # firmware_model.discretise result (system, pole radii, Tustin error)
    figures: dict[str, Any]     # verification figures stored in the artifact


def synthesise_artifact(config_path: str | Path, vehicle_path: str | Path, corner_name: str,
                        rate_hz: float | None = None) -> SynthesisResult:
    """Synthesise, verify and discretise the controller of ``corner_name`` at ``rate_hz`` (default:
    the shipped wire contract's control rate); nothing written. A rank-condition or synthesis
    failure is a ``ConfigError`` naming the controller YAML."""
    config_path, vehicle_path = Path(config_path), Path(vehicle_path)
    cfg = load_yaml(HinfConfig, config_path, "hinf")
    dcfg = load_discretisation(config_path, control_rate_hz(*load_contract()) if rate_hz is None else rate_hz)
    corner = corner_design(load_vehicle(vehicle_path), corner_name).linear_params()
    try:
        design = synthesise(corner, cfg)
    except (RankConditionError, SynthesisError) as exc:
        raise ConfigError(str(config_path), "hinf", str(exc)) from None
    disc = discretise_controller(design.controller, physical_interconnection(corner, cfg), dcfg)
    figures = {
        "attenuation_db": road_to_sprung_attenuation_db(design, corner, cfg, cfg.analysis.attenuation_check_hz),
        "attenuation_check_hz": cfg.analysis.attenuation_check_hz,
        "tracking_dc_gain": tracking_dc_gain(design, corner, cfg),
        "omega_peak_rad_s": design.omega_peak_rad_s,
        "controller_pole_radius": disc.controller_pole_radius,
        "closed_loop_pole_radius": disc.closed_loop_pole_radius,
        "tustin_error": disc.tustin_error, "tustin_check_hz": dcfg.check_frequency_hz,
        "sb10fd_trials": len(design.trials),
    }
    artifact = ControllerArtifact(
        discrete=disc.system, continuous=design.controller, rate_hz=dcfg.rate_hz,
        gamma_best=design.gamma_best, gamma=design.gamma_synthesis, gamma_checked_norm=design.checked_norm,
        discrete_stable=disc.stable, config_sha256=controller_config_hash(config_path, vehicle_path, corner_name),
        config_files=(portable_path(config_path), portable_path(vehicle_path)),
        input_names=CONTROLLER_INPUT_NAMES, output_names=("zlin_dot_cmd_m_s",),
        weights=dataclasses.asdict(cfg), corner=dataclasses.asdict(corner), figures=figures)
    return SynthesisResult(artifact, design, cfg, dcfg, corner, disc, figures)
