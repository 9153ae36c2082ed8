"""``savgs campaign FILE.yaml``: a campaign of runs on Dask distributed, results streamed, a report.

One job: parse the command line, load and plan the campaign (``savgs.campaign.spec``), run what the
results file lacks on a local cluster (``--workers``, default one per core) or a running scheduler
(``--scheduler``) through ``savgs.campaign.engine``, then write the report
(``savgs.campaign.report``). ``--json``: ``runs``, ``failed``, ``retried``, ``speedup_vs_serial``
(sum of the executed runs' own wall times over the campaign's wall time; null when nothing ran),
``results`` (the JSON lines file), then the rest. Exit status 1 when a run failed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from savgs.cli import emit_json
from savgs.errors import UserError

DEFAULT_OUT_ROOT = Path("out/campaigns")
RESULTS_NAME = "results.jsonl"
CONTROLLERS_DIR = "controllers"
EXIT_FAILED = 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("campaign", help="run a campaign file (sweeps, spread, fleet replay) on Dask")
    p.add_argument("file", metavar="FILE", help="campaign YAML (config/campaigns/)")
    p.add_argument("--workers", type=int, help="local cluster: worker processes, one thread each "
                   "(default one per core)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="use the running Dask scheduler at ADDRESS "
                   "(tcp://host:port) instead of a local cluster")
    p.add_argument("--out", help=f"output directory (default {DEFAULT_OUT_ROOT}/<campaign name>)")
    p.add_argument("--fresh", action="store_true", help="ignore earlier results: start a new results file")
    p.add_argument("--retries", type=int, default=2, help="retries of a run that raises (default 2)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from savgs.campaign.engine import EngineOptions, connect, nothing_to_do, pending, run_campaign
    from savgs.campaign.report import write_report
    from savgs.campaign.spec import load_campaign, plan_campaign
    from savgs.campaign.store import ResultStore

    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    if args.retries < 0:
        raise UserError(f"--retries must be >= 0, got {args.retries}")
    if args.workers is not None and args.scheduler:
        raise UserError("--workers sizes a local cluster; a running scheduler (--scheduler) has its own workers")
    plan = plan_campaign(load_campaign(args.file))
    out_dir = Path(args.out) if args.out else DEFAULT_OUT_ROOT / plan.campaign.spec.name
    opts = EngineOptions(workers=args.workers, scheduler=args.scheduler, retries=args.retries,
                         progress=not args.no_progress)
    with ResultStore(out_dir / RESULTS_NAME, fresh=args.fresh) as store:
        if store.torn_bytes:
            print(f"savgs campaign: cut a torn last line ({store.torn_bytes} bytes) from {store.path}", file=sys.stderr)
        if pending(plan, store):
            with connect(opts) as client:
                summary = run_campaign(plan, store, client, opts, out_dir / CONTROLLERS_DIR)
        else:
            summary = nothing_to_do(plan, store)
        report = write_report(plan, {r["key"]: r for r in store.records()}, out_dir)
    obj = {"runs": summary.runs, "failed": summary.failed, "retried": summary.retried,
           "speedup_vs_serial": summary.speedup_vs_serial, "results": str(summary.results),
           "campaign": plan.campaign.spec.name, "executed": summary.executed, "skipped": summary.skipped,
           "workers": summary.workers, "wall_s": summary.wall_s, "run_wall_s": summary.run_wall_s,
           "report": report["files"]}
    if args.json:
        emit_json(obj)
    else:
        print(f"campaign {obj['campaign']}: {summary.runs} runs ({summary.executed} run now, {summary.skipped} "
              f"already done), {summary.failed} failed, {summary.retried} retried, {summary.workers} workers, "
              f"{summary.wall_s:.1f} s wall")
        if summary.speedup_vs_serial is not None:
            print(f"sum of run wall times / campaign wall time: {summary.speedup_vs_serial:.2f}")
        print(f"results {summary.results}; report {report['files']['markdown']}")
    return EXIT_FAILED if summary.failed else 0
