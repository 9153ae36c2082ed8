"""``savgs demo`` (``make demo``): the bump of §4.2.1 at MIL, table on stdout, plot and JSON
in the output directory."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from common.atomic import write_text
from savgs import runners
from savgs.commands.options import add_config_arguments, run_request
from savgs.commands.simulate import print_table
from savgs.paths import where
from sim_bridge.scenarios import load_scenario


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="bump run, passive vs SAVGS: table + plot")
    p.add_argument("--out", default="out", help="output directory (default out/)")
    add_config_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from savgs import plots  # matplotlib loads only when a figure is drawn

    req = run_request(args, scenario="bump", level="mil")
    result = runners.run(req)
    report = result.to_json()
    print_table(report)
    out_dir = Path(args.out)
    exo_offset_deg = load_scenario(req.configs.scenarios, "bump").spec.theta_e_offset_deg
    plots.bump_panels(out_dir / "bump.png", runners.PLANT_STEP_S, {k: r.out for k, r in result.runs.items()},
                      result.runs["passive"].setup.corner, exo_offset_deg,
                      f"Bump 5 cm x 2 m at 20 km/h (§4.2.1), MIL, {report['limits']} limits, from t = 0")
    write_text(out_dir / "bump.json", json.dumps(report, indent=2) + "\n")
    print(f"wrote {where(out_dir / 'bump.png')} and {where(out_dir / 'bump.json')}")
    return 0
