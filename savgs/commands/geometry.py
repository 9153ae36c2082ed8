"""``savgs geometry``: the corner's kinematic design figures (eq. 3, 5, 8; Fig. 9)."""

from __future__ import annotations

import argparse

import numpy as np

from firmware_model import alpha as alpha_mod
from firmware_model.vehicle import DEFAULT_VEHICLE_PATH, corner_design, load_vehicle, modal_frequencies_hz
from savgs.cli import emit_json

BAND_TRAVEL_M = 0.05  # Fig. 9: band over ±50 mm of wheel travel


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("geometry", help="kinematic design figures of one corner")
    p.add_argument("--vehicle-config", default=str(DEFAULT_VEHICLE_PATH), metavar="PATH", help="vehicle YAML")
    p.add_argument("--corner", default="rear", help="corner name in the vehicle YAML (default rear)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def geometry_report(vehicle_path: str, corner_name: str) -> dict:
    corner = corner_design(load_vehicle(vehicle_path), corner_name)
    lin = corner.linear_params()
    offsets, alphas = alpha_mod.alpha_curve(corner)
    i_peak = int(np.argmax(alphas))
    band_lo, band_hi = alpha_mod.alpha_band(corner, BAND_TRAVEL_M, corner.params.nominal_offset_deg)
    f_body, f_hop = modal_frequencies_hz(lin)
    return {
        "corner": corner_name,
        "R_SD": float(corner.r_sd),
        "dR_dzH": float(corner.dr_dzh_per_m),
        "alpha_peak_m_per_rad": float(alphas[i_peak]),
        "alpha_peak_deg": float(offsets[i_peak]),
        "alpha_zero_deg": alpha_mod.alpha_zeros_deg(corner),
        "alpha_band_rel": [band_lo, band_hi],
        "k_eq": float(lin.k_eq_n_m),
        "c_eq": float(lin.c_eq_n_s_m),
        "f_sprung_hz": f_body,
        "f_wheelhop_hz": f_hop,
        "sd_preload_n": float(corner.sd_preload_n),
        "theta_sl_min_deg": float(np.degrees(corner.theta_sl_min0_rad)),
    }


def run(args: argparse.Namespace) -> int:
    report = geometry_report(args.vehicle_config, args.corner)
    if args.json:
        emit_json(report)
        return 0
    for key, value in report.items():
        unit = TEXT_UNITS.get(key, "")
        print(f"{key:22s} {_rounded(value)}{' ' + unit if unit else ''}")
    return 0


# Units of the text output (the JSON keys are SI and keep full precision).
TEXT_UNITS = {"R_SD": "", "dR_dzH": "1/m", "alpha_peak_m_per_rad": "m/rad", "alpha_peak_deg": "deg",
              "alpha_zero_deg": "deg", "alpha_band_rel": "(relative, over ±50 mm travel)", "k_eq": "N/m",
              "c_eq": "N s/m", "f_sprung_hz": "Hz", "f_wheelhop_hz": "Hz", "sd_preload_n": "N",
              "theta_sl_min_deg": "deg"}
TEXT_DIGITS = 4   # significant digits in the text output: the design data's own precision


def _rounded(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.0f}" if abs(value) >= 10 ** TEXT_DIGITS else f"{value:.{TEXT_DIGITS}g}"
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_rounded(v) for v in value) + "]"
    return str(value)
