"""``savgs sweep``: Fig. 24 — constant exogenous SL command swept on a random road (§4.2.2).

RMS sprung acceleration and RMS dynamic tyre force normalised by the passive suspension,
average power normalised by the Δθ_e = 90 deg case; reports the optimum (paper ≈ 52.5 deg on
road A) and writes ``sweep.json`` and ``fig24_sweep.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from savgs import reports
from savgs.cli import emit_json
from savgs.commands.options import add_config_arguments, run_request
from savgs.paths import where
from sim_bridge.scenarios import SCENARIO_NAMES

DEFAULT_OUT_DIR = "out/sweep"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="Fig. 24: sweep of the constant exogenous SL command")
    p.add_argument("--scenario", default=reports.DEFAULT_SWEEP_SCENARIO, choices=SCENARIO_NAMES,
                   help=f"scenario of the scenarios YAML (default {reports.DEFAULT_SWEEP_SCENARIO})")
    p.add_argument("--offsets", default=reports.DEFAULT_SWEEP_OFFSETS,
                   help=f"Δθ_e in deg: start:stop:step or a comma list (default {reports.DEFAULT_SWEEP_OFFSETS})")
    p.add_argument("--duration", type=float, help="simulated seconds (default: scenario's)")
    p.add_argument("--seed", type=int, help="random-road and sensor-noise seed (default: configured)")
    p.add_argument("--out", default=DEFAULT_OUT_DIR, help=f"output directory (default {DEFAULT_OUT_DIR})")
    add_config_arguments(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from savgs import plots  # matplotlib loads only when a figure is drawn

    offsets = reports.parse_offsets(args.offsets)
    req = run_request(args, scenario=args.scenario, duration_s=args.duration, seed=args.seed)
    report, _ = reports.run_sweep(req, offsets)
    out_dir = Path(args.out)
    files = {"json": str(out_dir / "sweep.json"), "fig24": str(out_dir / "fig24_sweep.png")}
    report["files"] = files
    curves = {"RMS z̈_s / passive": np.array(report["zs_acc_rms_ratio"]),
              "RMS ΔF_tz / passive": np.array(report["tire_force_dyn_rms_ratio"]),
              f"P_avg / P_avg({report['reference_offset_deg']:g} deg)": np.array(report["power_avg_norm"])}
    plots.sweep_plot(files["fig24"], offsets, curves, report["optimum_offset_deg"],
                     f"Fig. 24: exogenous command sweep, {args.scenario}, {report['duration_s']:.0f} s")
    reports.write_json(files["json"], report)
    if args.json:
        emit_json(report)
        return 0
    print(f"{'Δθ_e [deg]':>10s} {'z̈_s RMS':>10s} {'ΔF_tz RMS':>10s} {'P_avg [W]':>10s} {'P/P90':>8s}")
    for row in zip(report["offsets_deg"], report["zs_acc_rms_ratio"], report["tire_force_dyn_rms_ratio"],
                   report["power_avg_w"], report["power_avg_norm"], strict=True):
        print(f"{row[0]:10.1f} {row[1]:10.3f} {row[2]:10.3f} {row[3]:10.1f} {row[4]:8.3f}")
    opt, paper = report["at_optimum"], report["paper"]
    print(f"optimum Δθ_e = {report['optimum_offset_deg']:.1f} deg (parabolic {report['optimum_offset_interp_deg']:.1f};"
          f" paper {paper['optimum_offset_deg']:.1f}): z̈_s {opt['zs_acc_rms_ratio']:.3f} (paper "
          f"{paper['zs_acc_rms_ratio_at_optimum']:.3f}), ΔF_tz {opt['tire_force_dyn_rms_ratio']:.3f} (paper "
          f"{paper['tire_force_dyn_rms_ratio_at_optimum']:.3f}), {opt['power_avg_w']:.0f} W (paper "
          f"{paper['power_avg_w_at_optimum']:.0f} W); limits respected: {report['limits_respected']}")
    print(f"wrote {', '.join(where(f) for f in files.values())}")
    return 0
