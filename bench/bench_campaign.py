"""Campaign speed-up: the same campaign with ``--workers 1`` and ``--workers N``, measured in the same run.

Runs ``savgs campaign FILE --fresh --json`` as a subprocess (the whole command: cluster start,
numba compilation in every worker, runs, report) alternately with 1 and N workers, ``--rounds``
times, and prints each wall time [s], the ratio wall(1) / wall(N) per round, the command's own
``speedup_vs_serial`` (sum of run wall times / campaign wall time) and the 1-minute load average
before and after each run (the machine is shared: a ratio measured under other load says so).

    .venv/bin/python bench/bench_campaign.py [--campaign config/campaigns/quick.yaml] [--workers 2] [--rounds 1]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULT_CAMPAIGN = REPO / "config" / "campaigns" / "quick.yaml"


def run_once(campaign: Path, workers: int, out: Path) -> dict:
    load_before = os.getloadavg()[0]
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "savgs", "campaign", str(campaign), "--workers", str(workers),
                           "--out", str(out), "--fresh", "--json", "--no-progress"], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(REPO)), cwd=REPO, check=False)
    wall_s = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"savgs campaign failed ({proc.returncode}): {proc.stderr.strip()}")
    obj = json.loads(proc.stdout)
    return {"workers": workers, "wall_s": wall_s, "runs": obj["runs"], "failed": obj["failed"],
            "speedup_vs_serial": obj["speedup_vs_serial"], "load_before": load_before,
            "load_after": os.getloadavg()[0]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", type=Path, default=DEFAULT_CAMPAIGN, help="campaign YAML")
    ap.add_argument("--workers", type=int, default=2, help="workers of the parallel run (default 2)")
    ap.add_argument("--rounds", type=int, default=1, help="1-worker / N-worker pairs (default 1)")
    args = ap.parse_args()
    print(f"{os.cpu_count()} CPUs; campaign {args.campaign}")
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-campaign-") as tmp:
        for i in range(args.rounds):
            serial = run_once(args.campaign, 1, Path(tmp) / f"w1-{i}")
            parallel = run_once(args.campaign, args.workers, Path(tmp) / f"w{args.workers}-{i}")
            for r in (serial, parallel):
                print(f"round {i}: {r['workers']} worker(s): {r['runs']} runs, {r['wall_s']:.1f} s wall, "
                      f"sum of run walls / wall {r['speedup_vs_serial']:.2f}, load average {r['load_before']:.2f} -> "
                      f"{r['load_after']:.2f}")
            ratio = serial["wall_s"] / parallel["wall_s"]
            rows.append(ratio)
            print(f"round {i}: wall-time speed-up {args.workers} workers vs 1: {ratio:.2f}")
    print(f"speed-up per round: {', '.join(f'{r:.2f}' for r in rows)}; best {max(rows):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
