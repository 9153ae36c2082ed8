"""``savgs replay LOG``: recorded sensor frames back through the daemon, compared with what it sent.

One job: parse the command line into a ``savgs.replay.session.ReplayRequest``, run it and report.
``--mode lockstep`` (default) replays through ``EcuCore`` on the log's virtual clock and exits 1 on any mismatch;
``--mode realtime`` runs the daemon in real time on a real bus (savgs/hil.py) with this
command's ``--mode play`` in the simulator's place (MessageSync, original timing), records what
comes back and checks that recording in lockstep; ``--mode play`` only sends the sensor frames.
``--controller ARTIFACT`` replays against another controller and reports the change in command
RMS and mode shares. A log the daemon recorded itself (``savgs daemon --record``, metadata
``consumption_order``, or ``--consumption-order``) is replayed cycle by cycle exactly as the
daemon drained it, with no drain-time guessing. ``--json``: DESIGN.md §8 keys ``frames``,
``commands_compared``, ``mismatches``, ``max_abs_diff``, ``realtime_factor`` first, then the rest; in lockstep
``realtime_factor`` is the log's duration over the command's wall time after start-up of the interpreter (DBC,
configuration, log reading, law construction, replay, report; ``lockstep_realtime_factor``: the replay loop alone).
``--firmware c|python`` picks the replayed ECU's build (daemon/firmware.py). Bad input is one
line (file, problem, line or frame number) and exit status 2, with nothing written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from common.atomic import write_text
from daemon.main import load_daemon_config, load_network
from savgs.cli import UserError, emit_json
from savgs.paths import DEFAULT_BUS_CONFIG, DEFAULT_DAEMON_CONFIG, DEFAULT_FIRMWARE_CONFIG, DEFAULT_VEHICLE_CONFIG
from savgs.replay import DEFAULT_TOL, DEFAULT_WINDOW_S, HIL_CYCLE_LATENCY_S, ReplayError, diff_text, session
from savgs.replay.session import ReplayRequest
from savgs.runners import BUSES, DEFAULT_CORNER

US_PER_S = 1e6
EXIT_MISMATCH = 1
REPORT_NAME = "replay.json"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("replay", help="replay a recorded log through the daemon and compare its commands",
                       description=__doc__.splitlines()[0])
    p.add_argument("log", metavar="LOG", help="recorded log (.log candump, .asc, .blf, .mf4)")
    p.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime", "play"),
                   help="lockstep (default): through the ECU core on the log's clock, exit 1 on any mismatch; "
                   "realtime: the daemon on a real bus fed with the log, then checked in lockstep; "
                   "play: only send the log's sensor frames with their original timing")
    p.add_argument("--controller", metavar="ARTIFACT", help="replay against this controller artifact instead")
    p.add_argument("--controller-config", help="--controller: the controller YAML it was synthesised from "
                   "(default: the one the artifact names); a stale artifact is refused")
    p.add_argument("--vehicle-config", default=str(DEFAULT_VEHICLE_CONFIG), metavar="PATH", help="vehicle YAML")
    p.add_argument("--corner", default=DEFAULT_CORNER,
                   help=f"corner (axle) of the vehicle YAML the log was recorded on (default {DEFAULT_CORNER})")
    p.add_argument("--firmware-config", default=str(DEFAULT_FIRMWARE_CONFIG), metavar="PATH",
                   help="firmware step YAML")
    p.add_argument("--daemon-config", default=str(DEFAULT_DAEMON_CONFIG), help="daemon YAML (rate, validity, state)")
    p.add_argument("--firmware", choices=("python", "c"),
                   help="firmware build the replayed ECU runs: python (step and cantools codec) or c (the generated "
                   "C step and codec); default: the daemon YAML's firmware")
    p.add_argument("--tol", type=float, default=DEFAULT_TOL, help=f"tolerance (default {DEFAULT_TOL:g})")
    p.add_argument("--exo-angle-deg", type=float, help="exogenous SL angle (default: metadata, else the log's)")
    p.add_argument("--cycle-latency-us", type=float, help="assumed drain-to-send time (default: metadata, else "
                   f"{HIL_CYCLE_LATENCY_S * US_PER_S:g})")
    p.add_argument("--window-us", type=float, default=DEFAULT_WINDOW_S * US_PER_S,
                   help="how far before a command a frame may have missed its cycle")
    p.add_argument("--no-evidence", action="store_true", help="place frames by the default rule only")
    p.add_argument("--consumption-order", action="store_true",
                   help="the log was recorded by the daemon (savgs daemon --record): drains and instants from its "
                   "order (default: as its metadata says)")
    p.add_argument("--own-frames", choices=("auto", "yes", "no"), default="auto",
                   help="does the daemon read its own frames back (auto: metadata; udp_multicast does)")
    p.add_argument("--show", type=int, default=20, help="mismatch lines printed (default 20)")
    p.add_argument("--bus", default="isolated", choices=BUSES, help="realtime: the bus")
    p.add_argument("--bus-config", default=str(DEFAULT_BUS_CONFIG), help="bus YAML (realtime, play)")
    p.add_argument("--interface", help="play: override the bus YAML's interface")
    p.add_argument("--out", help="directory for the report (and, realtime, the run's files)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def replay_request(args: argparse.Namespace) -> ReplayRequest:
    """The ``ReplayRequest`` of the command line (µs options in seconds)."""
    return ReplayRequest(
        log=Path(args.log), controller=Path(args.controller) if args.controller else None,
        controller_config=Path(args.controller_config) if args.controller_config else None,
        vehicle_config=Path(args.vehicle_config), corner=args.corner, firmware_config=Path(args.firmware_config),
        daemon_config=Path(args.daemon_config), tol=args.tol, exo_angle_deg=args.exo_angle_deg,
        cycle_latency_s=args.cycle_latency_us / US_PER_S if args.cycle_latency_us is not None else None,
        window_s=args.window_us / US_PER_S, evidence=not args.no_evidence, consumption_order=args.consumption_order,
        own_frames_received={"yes": True, "no": False}.get(args.own_frames), bus=args.bus,
        bus_config=Path(args.bus_config), interface=args.interface, out_dir=Path(args.out) if args.out else None,
        firmware=args.firmware)


def run(args: argparse.Namespace) -> int:
    started_s = time.perf_counter()   # lockstep's realtime_factor counts from here (codec, log, law, replay)
    req = replay_request(args)
    codec = load_network(load_daemon_config(req.daemon_config))[0]   # the contract the daemon ran with
    try:
        if args.mode == "play":
            rep = session.play(req, codec)
            print(f"played {rep.frames_sent} sensor frames ({rep.send_errors} send errors) in {rep.wall_s:.1f} s",
                  file=sys.stderr)
            return 0
        if args.mode == "realtime":
            report, result = session.replay_realtime(req, codec)
        else:
            report, result = session.replay_lockstep(req, codec, started_s=started_s)
    except ReplayError as exc:
        raise UserError(str(exc)) from None
    if args.out is not None:
        write_text(Path(args.out) / REPORT_NAME, _dumps(report))
    notes = metadata_notes(args.log, report)
    if args.json:
        emit_json(report)
        for line in notes:
            print(f"savgs replay: {line}", file=sys.stderr)
    else:
        for line in notes:
            print(line)
        print(diff_text(result, args.show))
        if notes and report["mismatches"]:
            print(MISMATCH_HINT)
        if "change" in report:
            ch = report["change"]
            print(f"command RMS {ch['recorded']['command_rms_radps']:.4g} -> {ch['replayed']['command_rms_radps']:.4g}"
                  f" rad/s ({ch['command_rms_change_radps']:+.4g}); sprung acc RMS seen by the sensor "
                  f"{ch['recorded']['sprung_acc_rms_mps2']:.4g} m/s^2 (recorded, open loop)")
        print(f"{report['frames']} frames, {report['commands_compared']} commands compared, "
              f"{report['realtime_factor']:.1f}x real time")
    return EXIT_MISMATCH if report["mismatches"] else 0


MISMATCH_HINT = ("these mismatches may come from the defaults assumed without metadata (above): a SIL log "
                 "(savgs record --sil) replays with --cycle-latency-us 0 --exo-angle-deg <its angle, e.g. 120 for "
                 "the bump>; a log the daemon recorded (savgs daemon --record) with --consumption-order")


def metadata_notes(log: str, report: dict[str, Any]) -> list[str]:
    """The note on a log replayed without its ``.meta.json``: what was assumed, and how to override it."""
    assumed = report.get("assumed_without_metadata")
    if assumed is None:
        return []
    parts = []
    if "cycle_latency_us" in assumed:
        parts.append(f"cycle latency {assumed['cycle_latency_us']:g} µs (the HIL default: the frames received that "
                     f"long before a command are its cycle's; SIL: 0)")
    if "exo_angle_deg" in assumed:
        parts.append(f"exogenous SL angle {assumed['exo_angle_deg']:.7g} deg (decoded from the log's first command, "
                     f"quantised on the wire)")
    if "own_frames_received" in assumed:
        parts.append("the daemon reads its own frames back" if assumed["own_frames_received"]
                     else "the daemon does not read its own frames back (udp_multicast does: --own-frames yes)")
    return [f"note: {log} has no metadata ({log}.meta.json is missing): assumed "
            + ("; ".join(parts) if parts else "nothing (every option given)")
            + ". A SIL log replays with --cycle-latency-us 0 --exo-angle-deg <its angle, e.g. 120 for the bump>."]


def _dumps(obj: Any) -> str:
    return json.dumps(obj, indent=1) + "\n"
