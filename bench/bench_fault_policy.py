"""The full car's corner-fault policy comparison (``savgs.full_car_faults``), run and printed.

One job: run ``compare`` (one corner's sensor fault on the bump and on road B under each fault
domain, at SIL) and print its JSON (and write it atomically with ``--out``). An analysis, not a
timed benchmark: every figure is a simulated result; nothing is asserted.

    .venv/bin/python bench/bench_fault_policy.py [--kind silent|crc] [--duration-road-b S] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from common.atomic import write_text  # noqa: E402
from savgs.full_car_faults import DEFAULT_ROAD_B_S, compare  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kind", default="silent", choices=("silent", "crc"), help="the corner fault")
    ap.add_argument("--duration-road-b", type=float, default=DEFAULT_ROAD_B_S, help="road B run length, s")
    ap.add_argument("--out", help="also write the JSON here (atomic)")
    args = ap.parse_args(argv)
    text = json.dumps(compare(args.kind, args.duration_road_b), indent=1)
    if args.out:
        write_text(args.out, text + "\n")
    sys.stdout.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
