"""``savgs keygen``: create the SecOC key file of a network (``dbc.secoc``; DESIGN.md §5).

One job: write a new random AES-128 key, mode 0600, atomically, at the path given or at the one the
network file names (``secoc.key_file``; default config/network_full.yaml). An existing key file is
kept: without ``--if-missing`` that is an error (a key is replaced by removing it first, on purpose),
with it the command does nothing (``make`` provisions the development key this way). ``--json``:
``path``, ``created``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from dbc.contract import FULL_NETWORK_PATH, load_contract
from dbc.secoc import create_key, load_key
from savgs.cli import UserError, emit_json


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser("keygen", help="create the SecOC key file of a network (mode 0600)",
                              description="create the SecOC key file of a network: a random AES-128 key, "
                              "mode 0600")
    p.add_argument("path", nargs="?", default=None,
                   help="key file to create (default: secoc.key_file of --network)")
    p.add_argument("--network", default=str(FULL_NETWORK_PATH), metavar="YAML",
                   help="network file whose secoc.key_file is the default path (default: config/network_full.yaml)")
    p.add_argument("--if-missing", action="store_true",
                   help="keep an existing key file (after checking it) instead of failing")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.path is not None:
        path = Path(args.path)
    else:
        _, network = load_contract(args.network)
        if network.secoc_key_path is None:
            raise UserError(f"{args.network}: the network has no secoc section: give the key file's path")
        path = network.secoc_key_path
    created = not (args.if_missing and path.exists())
    if created:
        create_key(path)
    else:
        load_key(path)   # an existing key must still be usable: private, 16 bytes
    if args.json:
        emit_json({"path": str(path), "created": created})
    else:
        print(f"{'created' if created else 'kept'} {path}")
    return 0
