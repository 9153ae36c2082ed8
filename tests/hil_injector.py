"""The fault tests' stand-in sensor side: ``savgs.bench.fault_injector`` under the names the HIL
tests use (``crc``, ``counter`` = a frozen counter, ``range``, or any fault of
``savgs.bench.fault_injector.FAULTS``). Run as a process (the HIL plan's simulator command):
``python tests/hil_injector.py BUS_YAML MAX_DURATION_S FAULT START_S END_S [REPORT_JSON]``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from savgs.bench.fault_injector import main

ALIASES = {"counter": "counter_frozen"}

if __name__ == "__main__":
    argv = sys.argv[1:]
    argv[2] = ALIASES.get(argv[2], argv[2])
    raise SystemExit(main(argv))
