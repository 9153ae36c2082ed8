"""``savgs export-mf4 LOG``: a recorded log as an ASAM MDF 4 measurement with the ECU's internal signals.

One job: parse the command line (the replay's options: daemon YAML, controller, exogenous angle, ...)
into a ``ReplayRequest``, write the measurement (``savgs.mf4_export``: the log's frames with the DBC
embedded, plus the per-cycle state, controller output u, alpha, command and timing channels with
units) and report it. ``--out`` defaults to the log's name with ``.mf4``. Exit 2 with one line when
the log is unreadable or its replay does not reproduce the recorded commands. ``--json``: one object
with ``log``, ``out``, ``meta``, ``frames``, ``cycles``, ``controller_steps``, ``commands_compared``,
``mismatches``, ``consumption_order``, ``channels`` (name, unit, samples).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from common.units import US_PER_S
from dbc.codec import DEFAULT_DBC_PATH, load_codec
from savgs.cli import emit_json
from savgs.commands.replay import replay_request
from savgs.mf4_export import default_out, export_mf4
from savgs.paths import DEFAULT_BUS_CONFIG, DEFAULT_DAEMON_CONFIG, DEFAULT_FIRMWARE_CONFIG, DEFAULT_VEHICLE_CONFIG
from savgs.replay import DEFAULT_TOL, DEFAULT_WINDOW_S
from savgs.runners.request import DEFAULT_CORNER

HELP = "a daemon-side (or SIL) log as ASAM MDF 4: raw frames, DBC, internal signals with units"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-mf4", help=HELP, description=HELP)
    p.add_argument("log", metavar="LOG", help="daemon-side log (savgs daemon --record, savgs record --hil: "
                   "<stem>.daemon.log) or a SIL recording; .log, .asc, .blf or .mf4")
    p.add_argument("--out", help="the .mf4 to write (default: LOG with .mf4)")
    p.add_argument("--controller", metavar="ARTIFACT", help="the controller artifact the daemon ran (default: "
                   "the daemon YAML's)")
    p.add_argument("--controller-config", help="--controller: the controller YAML it was synthesised from")
    p.add_argument("--vehicle-config", default=str(DEFAULT_VEHICLE_CONFIG), metavar="PATH", help="vehicle YAML")
    p.add_argument("--corner", default=DEFAULT_CORNER, help="the corner's axle design data (with --controller)")
    p.add_argument("--firmware-config", default=str(DEFAULT_FIRMWARE_CONFIG), metavar="PATH", help="firmware YAML")
    p.add_argument("--daemon-config", default=str(DEFAULT_DAEMON_CONFIG), help="the daemon YAML the log ran with")
    p.add_argument("--exo-angle-deg", type=float, help="exogenous SL angle (default: metadata, else the log's)")
    p.add_argument("--consumption-order", action="store_true",
                   help="the daemon recorded the log (default: as its metadata says)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run, tol=DEFAULT_TOL, cycle_latency_us=None, window_us=DEFAULT_WINDOW_S * US_PER_S,
                   no_evidence=True, own_frames="auto", bus="isolated", bus_config=str(DEFAULT_BUS_CONFIG),
                   interface=None, firmware="python")   # the channels come from the Python step's detail


def run(args: argparse.Namespace) -> int:
    req = replay_request(args)
    out = Path(args.out) if args.out else default_out(req.log)
    report = export_mf4(req, out, load_codec(DEFAULT_DBC_PATH))
    if args.json:
        emit_json(report)
    else:
        print(f"wrote {out}: {report['frames']} frames, {len(report['channels'])} channels over "
              f"{report['cycles']} cycles ({report['controller_steps']} controller steps), "
              f"replay {report['mismatches']} mismatches in {report['commands_compared']} commands")
    return 0
