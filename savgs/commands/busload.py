"""``savgs busload``: worst-case CAN bus load of the wire contract (DESIGN.md §5, §8).

One job: load the DBC, run ``dbc.busload.bus_load`` at the given bitrate (and optional
control rate) and print the per-frame table, or with ``--json`` one object with the keys
``bitrate``, ``load_worst_case`` and ``frames`` (rows: ``name``, ``id``, ``dlc``, ``bits``,
``cycle_time_s``, ``load``).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from dbc.busload import DEFAULT_BITRATE_BPS, LOAD_LIMIT, BusLoad, bus_load
from dbc.codec import DEFAULT_DBC_PATH, DbcError, load_database
from savgs.cli import UserError, emit_json

PERCENT = 100.0
US_PER_S = 1e6


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("busload", help="worst-case CAN bus load of the DBC frames",
                              description=__doc__.splitlines()[0])
    p.add_argument("--dbc", default=str(DEFAULT_DBC_PATH), metavar="PATH",
                   help="DBC file (default: the shipped dbc/savgs.dbc)")
    p.add_argument("--bitrate", type=int, default=DEFAULT_BITRATE_BPS, metavar="N",
                   help=f"bus bitrate in bit/s (default {DEFAULT_BITRATE_BPS})")
    p.add_argument("--rate-hz", type=float, default=None, metavar="R",
                   help="control rate: frames at the fastest GenMsgCycleTime are sent at R Hz")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def to_json(result: BusLoad) -> dict[str, Any]:
    """The ``--json`` object (DESIGN.md §8): SI units, load as a fraction."""
    return {
        "bitrate": result.bitrate_bps,
        "load_worst_case": result.load_worst_case,
        "frames": [{"name": f.name, "id": f.frame_id, "dlc": f.dlc, "bits": f.bits,
                    "cycle_time_s": f.cycle_time_s, "load": f.load} for f in result.frames],
    }


def format_table(result: BusLoad) -> str:
    """Aligned text table, one row per frame and a total line."""
    header = ("frame", "id", "dlc", "bits", "cycle_us", "load_%")
    rows = [(f.name, f"0x{f.frame_id:03X}", str(f.dlc), str(f.bits),
             f"{f.cycle_time_s * US_PER_S:.0f}", f"{f.load * PERCENT:.2f}") for f in result.frames]
    total = result.load_worst_case
    verdict = "ok" if total <= LOAD_LIMIT else f"OVER the {LOAD_LIMIT * PERCENT:.0f} % limit"
    footer = ("total", "", "", "", "", f"{total * PERCENT:.2f}")
    widths = [max(len(r[i]) for r in (header, *rows, footer)) for i in range(len(header))]

    def line(cells: tuple[str, ...]) -> str:
        first = cells[0].ljust(widths[0])
        return "  ".join([first, *(c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True))])

    rule = "-" * len(line(header))
    return "\n".join([f"worst-case bus load at {result.bitrate_bps} bit/s", line(header), rule,
                      *map(line, rows), rule, f"{line(footer)}  {verdict}"])


def run(args: argparse.Namespace) -> int:
    if args.bitrate <= 0:
        raise UserError(f"--bitrate must be > 0 bit/s, got {args.bitrate}")
    if args.rate_hz is not None and not (math.isfinite(args.rate_hz) and args.rate_hz > 0):
        raise UserError(f"--rate-hz must be a finite number > 0, got {args.rate_hz}")
    try:
        result = bus_load(load_database(args.dbc), args.bitrate, args.rate_hz)
    except (DbcError, ValueError) as exc:
        raise UserError(str(exc)) from None
    if args.json:
        emit_json(to_json(result))
    else:
        print(format_table(result))
    return 0
