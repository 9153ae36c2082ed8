"""``savgs record OUT``: record a bus, a HIL run or a SIL run to a log with its metadata (DESIGN.md §5).

One job: parse the command line, make the recording (``savgs.record_session``) and report it.
``OUT``'s suffix picks the format (``.log`` candump, ``.asc``, ``.blf``, ``.mf4`` ASAM MDF 4 with
the DBC embedded); ``OUT.meta.json`` is
written beside it. Sources: the bus of ``--bus-config`` (default), ``--hil`` (daemon and
simulator as two processes, savgs/hil.py; ``--bus isolated|vcan0|auto``; the daemon's own
consumption-order log is kept beside ``OUT`` as ``<stem>.daemon.log``, ``daemon_log`` in the
JSON), ``--sil`` (in one process over the virtual bus, deterministic). The runs are set up from
a ``savgs.runners.RunRequest``, as ``savgs simulate``'s. ``--json``: one object with ``frames``, ``log``,
``meta``, ``source``, ``duration_s``, ``realtime_factor``, ``by_frame`` (DESIGN.md §8).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from dbc.logs import write_meta
from savgs import record_session, runners
from savgs.cli import UserError, emit_json
from savgs.commands.options import add_config_arguments, config_paths, run_request
from savgs.paths import DEFAULT_BUS_CONFIG
from savgs.replay import ReplayError, check_log_suffix
from savgs.runners import RunRequest
from sim_bridge.scenarios import SCENARIO_NAMES


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("record", help="record a bus, a HIL or a SIL run to .log/.asc/.blf/.mf4 with metadata",
                       description="record a bus, a HIL run or a SIL run to a log (.log, .asc, .blf, .mf4) "
                       "with its metadata beside it")
    p.add_argument("out", metavar="OUT", help="log file: .log (candump), .asc, .blf or .mf4 (ASAM MDF 4)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--hil", action="store_true", help="record a HIL run (daemon + simulator processes)")
    src.add_argument("--sil", action="store_true", help="record a SIL run (virtual bus, virtual clock)")
    p.add_argument("--scenario", choices=SCENARIO_NAMES, help="--hil/--sil: the scenario")
    p.add_argument("--duration", type=float, help="seconds (bus: required unless --frames; runs: the scenario's)")
    p.add_argument("--frames", type=int, help="bus: stop after this many frames")
    p.add_argument("--seed", type=int, help="random-road seed (default: the scenario's)")
    p.add_argument("--limits", choices=runners.LIMIT_SETS, help="actuator limit set (default: the scenario's)")
    p.add_argument("--bus", default="isolated", choices=runners.BUSES, help="--hil: which bus")
    p.add_argument("--bus-config", default=str(DEFAULT_BUS_CONFIG), help="bus YAML")
    p.add_argument("--interface", help="bus: override the bus YAML's interface")
    add_config_arguments(p)
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


READY_LINE = "savgs record: listening, recording into"  # on stderr once no frame can be missed


def _run_request(args: argparse.Namespace) -> RunRequest:
    if not args.scenario:
        raise UserError("--hil/--sil need --scenario")
    return run_request(args, scenario=args.scenario, level="hil" if args.hil else "sil", limits=args.limits,
                       duration_s=args.duration, seed=args.seed, bus=args.bus)


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    try:
        check_log_suffix(out)
    except ReplayError as exc:
        raise UserError(str(exc)) from None
    if not (args.sil or args.hil) and args.duration is None and args.frames is None:
        run_hint = (f"; --scenario {args.scenario} alone starts no run: add --sil (virtual bus, deterministic) or "
                    f"--hil (daemon and simulator processes) to record one" if args.scenario else "")
        raise UserError(f"recording the bus of --bus-config needs --duration S or --frames N{run_hint}")
    if args.sil:
        report = record_session.record_sil(_run_request(args), out)
    elif args.hil:
        report = record_session.record_hil(_run_request(args), out)
    else:
        report = record_session.record_live_bus(
            out, config_paths(args), interface=args.interface, duration_s=args.duration, max_frames=args.frames,
            scenario=args.scenario, artifact=Path(args.controller) if args.controller else None,
            on_ready=lambda: print(f"{READY_LINE} {out}", file=sys.stderr, flush=True))
    meta_file = write_meta(out, report.pop("meta"))
    report = {"frames": report["frames"], "log": str(out), "meta": str(meta_file),
              "source": "sil" if args.sil else "hil" if args.hil else "bus", **report}
    report["by_frame"] = record_session.frames_by_name(out)
    if args.json:
        emit_json(report)
    else:
        print(f"recorded {report['frames']} frames to {out} ({report['source']}); metadata {meta_file}")
        print("  " + ", ".join(f"{k} {v}" for k, v in report["by_frame"].items()))
        if report.get("daemon_log"):
            print(f"daemon-side log (consumption order, replays exactly): {report['daemon_log']}")
    return 0
