"""The ``savgs`` console script: one sub-command per module in ``savgs.commands``, loaded lazily.

``COMMANDS`` is a light registry (name, module, one-line help): the top-level parser lists every
command from it without importing any command module, and only the module of the command being run
(or whose own ``--help`` is asked) is imported, so ``savgs --help`` starts without numba, scipy,
matplotlib or cantools. User mistakes (``ConfigError``, ``UserError``) end as one line on stderr and
exit status 2; ``--json`` output is one JSON object on stdout and nothing else.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from typing import Any

from common.config import ConfigError
from savgs.errors import UserError

__all__ = ["COMMANDS", "Command", "UserError", "build_parser", "command_in", "emit_json", "main"]


@dataclass(frozen=True)
class Command:
    """One sub-command: its name, the module whose ``add_parser(subparsers)`` declares its options
    and registers ``func=run(args) -> int``, and the one-line help the top-level ``--help`` shows
    (the module passes the same text to ``add_parser``)."""

    name: str
    module: str
    help: str


COMMANDS = (
    Command("geometry", "savgs.commands.geometry", "kinematic design figures of one corner"),
    Command("simulate", "savgs.commands.simulate", "run a scenario, passive vs SAVGS"),
    Command("busload", "savgs.commands.busload", "worst-case CAN bus load of the DBC frames"),
    Command("demo", "savgs.commands.demo", "bump run, passive vs SAVGS: table + plot"),
    Command("synth", "savgs.commands.synth", "synthesise, verify and discretise the H-inf controller"),
    Command("sim", "savgs.commands.sim", "simulator bridge: plant + sensor nodes on the CAN bus, real time"),
    Command("linearise", "savgs.commands.linearise",
            "Fig. 6/10: conventional vs energy-based linear model over SL angle"),
    Command("tables", "savgs.commands.tables",
            "Tables 1-2 (+ Fig. 19/22/23), or with --vehicle full Table 3 (+ Fig. 25), at MIL against the paper"),
    Command("readings", "savgs.commands.readings", "readings of §3 measured on Table 1 (MIL) and §3.6.2"),
    Command("tables-reference", "savgs.commands.tables_reference",
            "write or check the Tables 1-2 regression reference (MIL)"),
    Command("sweep", "savgs.commands.sweep", "Fig. 24: sweep of the constant exogenous SL command"),
    Command("daemon", "savgs.commands.daemon", "run the SAVGS ECU daemon on the CAN bus"),
    Command("bench", "savgs.commands.bench", "benchmarks (timing, faults, soak)"),
    Command("record", "savgs.commands.record",
            "record a bus, a HIL or a SIL run to .log/.asc/.blf/.mf4 with metadata"),
    Command("replay", "savgs.commands.replay", "replay a recorded log through the daemon and compare its commands"),
    Command("export-mf4", "savgs.commands.export_mf4",
            "a daemon-side (or SIL) log as ASAM MDF 4: raw frames, DBC, internal signals with units"),
    Command("campaign", "savgs.commands.campaign", "run a campaign file (sweeps, spread, fleet replay) on Dask"),
    Command("keygen", "savgs.commands.keygen", "create the SecOC key file of a network (mode 0600)"),
)


DESCRIPTION = ("SAVGS HIL: the quarter car of the paper in simulation (MIL, SIL, HIL) and its full car (MIL), "
               "the H-inf controllers, the CAN ECU daemon and log replay. "
               "'savgs COMMAND --help' lists a command's options.")


def emit_json(obj: Any) -> None:
    """Print one JSON object on stdout (the --json contract)."""
    sys.stdout.write(json.dumps(obj, indent=2, sort_keys=False) + "\n")


def command_in(argv: Sequence[str]) -> str | None:
    """The registered command ``argv`` runs (its first positional word), or None (``--help``, no or unknown word)."""
    names = {c.name for c in COMMANDS}
    for word in argv:
        if not word.startswith("-"):
            return word if word in names else None
    return None


def build_parser(loaded: Collection[str] | None = None) -> argparse.ArgumentParser:
    """The ``savgs`` parser; the commands named in ``loaded`` (all when None) get their full options
    from their module, the others are listed by name and help only (parsing them fails)."""
    parser = argparse.ArgumentParser(prog="savgs", description=DESCRIPTION)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for command in COMMANDS:
        if loaded is None or command.name in loaded:
            importlib.import_module(command.module).add_parser(sub)
        else:
            sub.add_parser(command.name, help=command.help, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    words = sys.argv[1:] if argv is None else argv
    command = command_in(words)
    args = build_parser(loaded=() if command is None else (command,)).parse_args(words)
    try:
        return int(args.func(args) or 0)
    except (ConfigError, UserError) as exc:
        print(f"savgs {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"savgs {args.command}: interrupted", file=sys.stderr)
        return 130
