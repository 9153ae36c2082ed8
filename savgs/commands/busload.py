"""``savgs busload``: worst-case CAN bus load of the wire contract (DESIGN.md §5, §8).

One job: load the vehicle's network, run ``dbc.busload.bus_load`` on each of its buses and
print the per-frame table, or with ``--json`` one object. ``--vehicle quarter`` (the default):
the classic-CAN DBC (``--dbc``) at ``--bitrate`` (and optional control rate), keys ``bitrate``,
``load_worst_case`` and ``frames`` (rows: ``name``, ``id``, ``dlc``, ``bits``, ``cycle_time_s``,
``load``). ``--vehicle full``: config/network_full.yaml, its DBC and the bus config it names
(nominal and data bit rates, overridable), keys ``fd``, ``bitrate``, ``data_bitrate``,
``load_worst_case`` (the worst bus), ``load_limit``, ``buses`` (one object per bus with
``name``, ``fd``, ``bitrate``, ``data_bitrate``, ``load_worst_case``, ``frames``) and
``frames`` (every bus's rows, each also with ``bus``, ``fd``, ``brs``, ``bits_nominal``,
``bits_data``, ``time_s``). Exit status 1 when the worst bus is over the 50 % design limit.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from common.config import ConfigError
from dbc.bus import load_bus_config
from dbc.busload import DEFAULT_BITRATE_BPS, LOAD_LIMIT, BusLoad, bus_load
from dbc.codec import DEFAULT_DBC_PATH, DbcError, load_database
from dbc.contract import FULL_NETWORK_PATH, load_contract
from savgs.cli import UserError, emit_json

PERCENT = 100.0
US_PER_S = 1e6
# Exit status when a bus is over the load limit (2 is a user mistake, savgs.cli).
EXIT_OVER_LIMIT = 1


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("busload", help="worst-case CAN bus load of the DBC frames",
                              description="worst-case CAN bus load of the DBC frames "
                              "(quarter car, or the full car's FD network)")
    p.add_argument("--vehicle", choices=("quarter", "full"), default="quarter",
                   help="quarter: the classic-CAN quarter car (default); full: the CAN FD full-car network")
    p.add_argument("--dbc", default=None, metavar="PATH",
                   help="quarter car's DBC file (default: the shipped dbc/savgs.dbc)")
    p.add_argument("--bitrate", type=int, default=None, metavar="N",
                   help=f"(nominal) bitrate in bit/s (default: quarter {DEFAULT_BITRATE_BPS}, full: its bus config)")
    p.add_argument("--data-bitrate", type=int, default=None, metavar="N",
                   help="CAN FD data-phase bitrate in bit/s (full only; default: its bus config)")
    p.add_argument("--rate-hz", type=float, default=None, metavar="R",
                   help="control rate: frames at the fastest GenMsgCycleTime are sent at R Hz")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def _row(f: Any) -> dict[str, Any]:
    return {"name": f.name, "id": f.frame_id, "dlc": f.dlc, "bits": f.bits, "cycle_time_s": f.cycle_time_s,
            "load": f.load}


def to_json(result: BusLoad) -> dict[str, Any]:
    """The quarter car's ``--json`` object (DESIGN.md §8): SI units, load as a fraction."""
    return {"bitrate": result.bitrate_bps, "load_worst_case": result.load_worst_case,
            "frames": [_row(f) for f in result.frames]}


def _bus_json(name: str, result: BusLoad) -> dict[str, Any]:
    rows = [{**_row(f), "bus": name, "fd": f.fd, "brs": f.brs, "bits_nominal": f.bits_nominal,
             "bits_data": f.bits_data, "time_s": f.time_s} for f in result.frames]
    return {"name": name, "fd": result.fd, "bitrate": result.bitrate_bps, "data_bitrate": result.data_bitrate_bps,
            "load_worst_case": result.load_worst_case, "frames": rows}


def to_json_network(buses: dict[str, BusLoad]) -> dict[str, Any]:
    """The full car's ``--json`` object (DESIGN.md §8): the worst bus's figures and every bus."""
    objs = [_bus_json(name, r) for name, r in buses.items()]
    worst = max(objs, key=lambda b: b["load_worst_case"])
    return {"fd": any(b["fd"] for b in objs), "bitrate": worst["bitrate"], "data_bitrate": worst["data_bitrate"],
            "load_worst_case": worst["load_worst_case"], "load_limit": LOAD_LIMIT, "buses": objs,
            "frames": [row for b in objs for row in b["frames"]]}


def format_table(result: BusLoad, name: str | None = None) -> str:
    """Aligned text table, one row per frame and a total line."""
    fd = result.fd
    header = ("frame", "id", "dlc", *(("nom_bits", "data_bits", "time_us") if fd else ("bits",)),
              "cycle_us", "load_%")

    def cells(f: Any) -> tuple[str, ...]:
        bits = (str(f.bits_nominal), str(f.bits_data), f"{f.time_s * US_PER_S:.1f}") if fd else (str(f.bits),)
        return (f.name, f"0x{f.frame_id:03X}", str(f.dlc), *bits, f"{f.cycle_time_s * US_PER_S:.0f}",
                f"{f.load * PERCENT:.2f}")

    rows = [cells(f) for f in result.frames]
    total = result.load_worst_case
    verdict = ("ok" if total <= LOAD_LIMIT else
               f"OVER the {LOAD_LIMIT * PERCENT:.0f} % design limit (exit status {EXIT_OVER_LIMIT})")
    footer = ("total", *([""] * (len(header) - 2)), f"{total * PERCENT:.2f}")
    widths = [max(len(r[i]) for r in (header, *rows, footer)) for i in range(len(header))]

    def line(cells: tuple[str, ...]) -> str:
        first = cells[0].ljust(widths[0])
        return "  ".join([first, *(c.rjust(w) for c, w in zip(cells[1:], widths[1:], strict=True))])

    rule = "-" * len(line(header))
    rates = f"{result.bitrate_bps} bit/s" + (f" / {result.data_bitrate_bps} bit/s data (CAN FD)" if fd else "")
    title = f"worst-case bus load{f' of bus {name}' if name else ''} at {rates}"
    return "\n".join([title, line(header), rule, *map(line, rows), rule, f"{line(footer)}  {verdict}"])


def _check_rates(args: argparse.Namespace) -> None:
    for flag, value in (("--bitrate", args.bitrate), ("--data-bitrate", args.data_bitrate)):
        if value is not None and value <= 0:
            raise UserError(f"{flag} must be > 0 bit/s, got {value}")
    if args.rate_hz is not None and not (math.isfinite(args.rate_hz) and args.rate_hz > 0):
        raise UserError(f"--rate-hz must be a finite number > 0, got {args.rate_hz}")


def _full_car(args: argparse.Namespace) -> dict[str, BusLoad]:
    """The full-car network's buses (one today: every frame of its DBC on the bus it names)."""
    if args.dbc is not None:
        raise UserError("--dbc is for --vehicle quarter; the full car's DBC is named by "
                        f"{FULL_NETWORK_PATH}")
    codec, network = load_contract(FULL_NETWORK_PATH)
    bus = load_bus_config(network.bus_path)
    bitrate = args.bitrate if args.bitrate is not None else bus.bitrate
    data_bitrate = args.data_bitrate if args.data_bitrate is not None else bus.data_bitrate
    return {network.bus_path.stem: bus_load(codec.database, bitrate, args.rate_hz, data_bitrate)}


def run(args: argparse.Namespace) -> int:
    _check_rates(args)
    try:
        if args.vehicle == "full":
            buses = _full_car(args)
        else:
            if args.data_bitrate is not None:
                raise UserError("--data-bitrate is for --vehicle full (the quarter car is classic CAN)")
            bitrate = args.bitrate if args.bitrate is not None else DEFAULT_BITRATE_BPS
            buses = {"": bus_load(load_database(args.dbc or DEFAULT_DBC_PATH), bitrate, args.rate_hz)}
    except (DbcError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise UserError(str(exc)) from None
    if args.json:
        emit_json(to_json_network(buses) if args.vehicle == "full" else to_json(buses[""]))
    else:
        print("\n\n".join(format_table(r, name or None) for name, r in buses.items()))
    worst = max(r.load_worst_case for r in buses.values())
    return EXIT_OVER_LIMIT if worst > LOAD_LIMIT else 0
