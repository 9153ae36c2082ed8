"""``savgs synth``: synthesise, verify and discretise the H-inf controller (paper §3, DESIGN.md §4, §8).

Writes the controller artifact (firmware_model.artifact), the §3.6.2 SVD and Fig. 17/18 Bode
data as .npz files and their PNG plots. ``--json`` prints exactly the keys of DESIGN.md §8.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path
from typing import Any

import numpy as np

from common.atomic import write_bytes
from savgs.cli import emit_json
from savgs.paths import (
    DEFAULT_ARTIFACT,
    DEFAULT_CONTROLLER_CONFIG,
    DEFAULT_VEHICLE_CONFIG,
    default_artifact_path,
    where,
)

DATA_SUBDIR = "synth"
DEFAULT_CORNER = "rear"  # the paper's main case; another axle gets its own artifact and data dir


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("synth", help="synthesise, verify and discretise the H-inf controller",
                              description="synthesise, verify and discretise the H-inf controller of paper §3; "
                              "write the artifact, SVD and Bode data and plots")
    p.add_argument("--controller-config", default=str(DEFAULT_CONTROLLER_CONFIG), metavar="PATH",
                   help=f"controller YAML (default {DEFAULT_CONTROLLER_CONFIG})")
    p.add_argument("--vehicle-config", default=str(DEFAULT_VEHICLE_CONFIG), metavar="PATH",
                   help="vehicle YAML (corner parameters)")
    p.add_argument("--corner", default=DEFAULT_CORNER,
                   help=f"axle (corner design) in the vehicle YAML (default {DEFAULT_CORNER})")
    p.add_argument("--out", default=None, help=f"controller artifact path (default {DEFAULT_ARTIFACT}, "
                                               "out/controller_<corner>.json for another corner)")
    p.add_argument("--data-dir", default=None,
                   help=f"directory for SVD/Bode data and plots (default: <out dir>/{DATA_SUBDIR}, "
                        f"{DATA_SUBDIR}_<corner> for another corner)")
    p.add_argument("--no-plots", action="store_true", help="write the data files but no PNGs")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=run)


def _write_npz(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    write_bytes(path, buf.getvalue())
    return path


def run(args: argparse.Namespace) -> int:
    from firmware_model.artifact import write_artifact  # the synthesis stack loads only when it runs
    from firmware_model.hinf import bode_data, svd_data
    from savgs.synthesis import synthesise_artifact

    res = synthesise_artifact(args.controller_config, args.vehicle_config, args.corner)
    design, cfg, dcfg, corner, disc, figures = res.design, res.cfg, res.dcfg, res.corner, res.disc, res.figures
    out = write_artifact(args.out or default_artifact_path(args.corner), res.artifact)
    subdir = DATA_SUBDIR if args.corner == DEFAULT_CORNER else f"{DATA_SUBDIR}_{args.corner}"
    data_dir = Path(args.data_dir) if args.data_dir else out.parent / subdir
    svd, bode = svd_data(design, corner, cfg), bode_data(design, corner, cfg)
    _write_npz(data_dir / "svd.npz", svd)
    _write_npz(data_dir / "bode.npz", bode)
    if not args.no_plots:
        from savgs.synthesis_plots import write_plots

        write_plots(data_dir, svd, bode)
    summary = {"gamma": design.gamma_synthesis, "gamma_checked_norm": design.checked_norm,
               "order": design.controller.n_states, "fs_hz": dcfg.rate_hz,
               "discrete_stable": disc.stable, "artifact": str(out)}
    if args.json:
        emit_json(summary)
    else:
        sys.stdout.write(
            f"best gamma {design.gamma_best:.4f}, synthesised at {design.gamma_synthesis:.4f} "
            f"(checked norm {design.checked_norm:.4f}), order {summary['order']}\n"
            f"road→sprung acc at {cfg.analysis.attenuation_check_hz:g} Hz: {figures['attenuation_db']:+.2f} dB; "
            f"tracking DC gain {figures['tracking_dc_gain']:.4f}\n"
            f"Tustin at {dcfg.rate_hz:g} Hz: closed-loop max |z| {disc.closed_loop_pole_radius:.7f} "
            f"({'stable' if disc.stable else 'UNSTABLE'}), error at {dcfg.check_frequency_hz:g} Hz "
            f"{100 * disc.tustin_error:.1f} %\n"
            f"artifact {where(out)}; data and plots in {where(data_dir)}\n")
    return 0 if disc.stable else 1
