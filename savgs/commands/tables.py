"""``savgs tables``: the paper's Tables 1–2 at MIL with its values side by side, plus the
Fig. 19 / 22 time series and Fig. 23 PSDs (§4.2.1, §4.2.2).

Runs bump and load transfer with peak and continuous limits and roads A–C with continuous
limits (``savgs.reports``), prints the markdown tables (or ``--json``) and writes
``tables.md``, ``tables.json`` and the PNGs to ``--out``, every file atomically.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common.atomic import write_text
from savgs import reports
from savgs.cli import UserError, emit_json
from savgs.commands import full_car
from savgs.commands.options import add_config_arguments, run_request
from savgs.paths import where
from sim_bridge.scenarios import load_scenario

DEFAULT_OUT_DIR = "out/tables"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("tables", help="Tables 1-2 (+ Fig. 19/22/23), or with --vehicle full Table 3 (+ Fig. 25), "
                                      "at MIL against the paper")
    p.add_argument("--vehicle", default="quarter", choices=("quarter", "full"),
                   help="quarter: Tables 1-2 of the rear quarter car; full: Table 3 and Fig. 25 of the full car")
    p.add_argument("--out", default=None, help=f"output directory (default {DEFAULT_OUT_DIR}, "
                                               f"{full_car.DEFAULT_OUT_DIR} for the full car)")
    p.add_argument("--duration", type=float, help="simulated seconds of each random road (default: scenario's, "
                                                  "60 s); the events keep their own window")
    p.add_argument("--seed", type=int, help="random-road and sensor-noise seed (default: configured)")
    add_config_arguments(p)
    full_car.add_arguments(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def write_figures(out_dir: Path, results: dict, bump_exo_offset_deg: float) -> dict[str, str]:
    """Fig. 19 (bump, peak limits), Fig. 22 (roads A and C samples), Fig. 23 (PSDs)."""
    from savgs import plots  # matplotlib loads only when a figure is drawn

    files = {"fig19": out_dir / "fig19_bump.png", "fig22": out_dir / "fig22_roads.png",
             "fig23": out_dir / "fig23_psd.png"}
    bump = results[("bump", "peak")]
    corner = bump.runs["passive"].setup.corner
    dt_s = bump.runs["passive"].dt_s
    plots.bump_panels(files["fig19"], dt_s, {k: r.out for k, r in bump.runs.items()}, corner, bump_exo_offset_deg,
                      "Fig. 19: bump 5 cm x 2 m at 20 km/h, peak limits")
    roads = {reports.SCENARIO_TITLES[s]: {k: r.out for k, r in results[(s, reports.TABLE2_LIMITS)].runs.items()}
             for s in reports.FIG23_ROADS}
    duration = min(results[(s, reports.TABLE2_LIMITS)].duration_s for s in reports.FIG23_ROADS)
    plots.road_samples(files["fig22"], dt_s, roads, corner.theta_sl_min0_rad, reports.fig22_window_s(duration),
                       "Fig. 22: 5 s of roads A and C")
    psds = {reports.SCENARIO_TITLES[road]: sigs for road, sigs in reports.road_psds(results).items()}
    plots.psd_panels(files["fig23"], psds, reports.PSD_UNITS, reports.PSD_PLOT_RANGE_HZ,
                     "Fig. 23: PSDs, passive vs SAVGS")
    return {k: str(v) for k, v in files.items()}


def run(args: argparse.Namespace) -> int:
    if args.vehicle == "full":
        args.out = args.out or full_car.DEFAULT_OUT_DIR
        return full_car.run_tables(args)
    args.out = args.out or DEFAULT_OUT_DIR
    if args.duration is not None and not args.duration > 0:   # refused before the event runs, not after
        raise UserError(f"--duration must be > 0, got {args.duration}")
    base = run_request(args, scenario="bump", duration_s=args.duration, seed=args.seed)
    results = reports.run_tables(base)
    report = reports.tables_report(results)
    markdown = reports.render_markdown(report)
    out_dir = Path(args.out)
    files = {"markdown": str(out_dir / "tables.md"), "json": str(out_dir / "tables.json")}
    bump_exo = load_scenario(base.configs.scenarios, "bump").spec.theta_e_offset_deg
    files.update(write_figures(out_dir, results, bump_exo))
    report["files"] = files
    write_text(files["markdown"], markdown)
    reports.write_json(files["json"], report)
    if args.json:
        emit_json(report)
    else:
        print(markdown, end="")
        print(f"wrote {', '.join(where(f) for f in files.values())}")
    return 0
