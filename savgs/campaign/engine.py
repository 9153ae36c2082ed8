"""The campaign engine: a plan's missing runs on Dask distributed, records streamed as they finish.

One job: connect (a ``LocalCluster`` of ``workers`` processes, one thread each, BLAS/OpenMP pools
at one thread, on loopback; or a running scheduler at ``scheduler``: the same code path after
``connect``), obtain each run's controller (the shipped artifact, or a weight variant's
resynthesis as a task of its own, cached on disk by the hash of what it is made from), submit every
run whose key has no ``ok`` record yet under the key ``run-<key>``, and append each record to the
``ResultStore`` in completion order. A run lost with its worker (process killed, node gone) is
rescheduled by the scheduler (up to ``distributed.scheduler.allowed-failures`` times, then it
fails as ``KilledWorker``); a run that raises is retried ``retries`` times (Dask ``retries=``);
either way its record's ``attempts`` says how many starts it took, read from the scheduler's task
state before the result is released. Runs are pure functions of their spec, so the records do not
depend on the number of workers or the order in which they finish.
"""

from __future__ import annotations

import contextlib
import logging
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from common.atomic import write_text
from common.config import ConfigError
from firmware_model.artifact import ControllerArtifact, load_artifact, to_json_text
from savgs.campaign.execute import execute, synthesise_variant
from savgs.campaign.spec import Plan
from savgs.campaign.store import ResultStore
from savgs.controller_source import obtain_controller

# Worker environment: one BLAS/OpenMP thread per single-threaded worker process (numpy's pools
# would otherwise start one thread per core in every worker and oversubscribe the cores).
BLAS_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
LOOPBACK = "127.0.0.1"       # the local cluster listens on loopback only
DEFAULT_RETRIES = 2          # a run that raises is started at most 3 times
RUN_PREFIX, SYNTH_PREFIX = "run-", "synth-"


@dataclass(frozen=True)
class EngineOptions:
    workers: int | None = None      # local cluster size (None: one per core)
    scheduler: str | None = None    # address of a running scheduler (then ``workers`` is unused)
    retries: int = DEFAULT_RETRIES
    progress: bool = True           # progress bar on stderr (drawn only on a terminal)


@dataclass(frozen=True)
class CampaignSummary:
    runs: int                       # runs the campaign names
    executed: int                   # runs started by this invocation
    skipped: int                    # runs already finished ``ok`` in the results file
    failed: int                     # of the executed, those that ended ``failed``
    retried: int                    # of the executed, those that needed more than one start
    wall_s: float                   # first submit to last record, s
    run_wall_s: float               # sum of the executed runs' own wall times, s
    workers: int                    # workers of the cluster when the campaign started
    results: Path
    torn_bytes: int                 # bytes of a torn last line cut from the results file

    @property
    def speedup_vs_serial(self) -> float | None:
        """Sum of per-run wall times over the campaign's wall time (None when nothing ran)."""
        return self.run_wall_s / self.wall_s if self.executed and self.wall_s > 0 else None


@contextlib.contextmanager
def connect(opts: EngineOptions) -> Iterator[Any]:
    """A ``distributed.Client`` on a fresh local cluster or on ``opts.scheduler``."""
    from distributed import Client, LocalCluster

    if opts.scheduler:
        with Client(opts.scheduler) as client:
            yield client
        return
    with LocalCluster(n_workers=opts.workers, threads_per_worker=1, processes=True, host=LOOPBACK,
                      dashboard_address=None, env=BLAS_ENV, silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        yield client


def _task_attempts(keys: list[str], retries: int, dask_scheduler: Any = None) -> dict[str, int]:
    """Runs on the scheduler: extra starts of each task (lost with a worker + retried after raising)."""
    out = {}
    for key in keys:
        ts = dask_scheduler.tasks.get(key)
        if ts is not None:
            out[key] = int(ts.suspicious) + max(0, retries - int(ts.retries))
    return out


def _share(client: Any, artifact: ControllerArtifact) -> Any:
    """``artifact`` on every worker under a key of its own: a content-hashed key would be shared with
    an earlier campaign's (whose release can then drop it under this one: "lost dependencies"), and
    one copy would die with a killed worker."""
    return client.scatter(artifact, hash=False, broadcast=True)


def _controllers(plan: Plan, todo: list[dict[str, Any]], client: Any, cache_dir: Path,
                 retries: int) -> tuple[dict[str | None, Any], dict[str, tuple[str, Path]]]:
    """variant -> artifact future, and the synthesis futures' keys -> (variant, cache file)."""
    campaign = plan.campaign
    needed = {r["weights"] for r in todo if r["kind"] == "scenario"}
    out: dict[str | None, Any] = {}
    synths: dict[str, tuple[str, Path]] = {}
    for variant in sorted(needed, key=str):
        cfg = campaign.weights.get(variant) if variant is not None else None
        if cfg is None:
            c = campaign.configs
            art = obtain_controller(None, config_path=c.controller, vehicle_path=c.vehicle,
                                    corner_name=campaign.spec.corner)
            out[variant] = _share(client, art)
            continue
        digest = plan.weights_hash[variant]
        path = cache_dir / f"{variant}-{digest[:16]}.json"
        if path.exists():
            try:
                out[variant] = _share(client, load_artifact(path))
                continue
            except ConfigError as exc:
                print(f"savgs campaign: {exc}; synthesising again", file=sys.stderr)
        key = f"{SYNTH_PREFIX}{digest}"
        out[variant] = client.submit(synthesise_variant, cfg, campaign.configs, campaign.spec.corner,
                                     f"{campaign.path}:{variant}", key=key, retries=retries)
        synths[key] = (variant, path)
    return out, synths


def _failed(spec: dict[str, Any], exc: BaseException) -> dict[str, Any]:
    return {"key": spec["key"], "spec": spec, "status": "failed", "error": f"{type(exc).__name__}: {exc}",
            "wall_s": 0.0, "cpu_s": 0.0}


def pending(plan: Plan, store: ResultStore) -> list[dict[str, Any]]:
    """The runs of ``plan`` without an ``ok`` record in ``store``, in plan order."""
    done = store.finished()
    return [r for r in plan.runs if r["key"] not in done]


def nothing_to_do(plan: Plan, store: ResultStore) -> CampaignSummary:
    """The summary of a campaign whose every run is finished (no cluster is started for it)."""
    return CampaignSummary(runs=len(plan.runs), executed=0, skipped=len(plan.runs), failed=0, retried=0, wall_s=0.0,
                           run_wall_s=0.0, workers=0, results=store.path, torn_bytes=store.torn_bytes)


def run_campaign(plan: Plan, store: ResultStore, client: Any, opts: EngineOptions, cache_dir: Path) -> CampaignSummary:
    """Run every run of ``plan`` without an ``ok`` record in ``store`` (module docstring)."""
    from distributed import as_completed
    from tqdm import tqdm

    todo = pending(plan, store)
    done = len(plan.runs) - len(todo)
    workers = len(client.scheduler_info()["workers"])
    t0 = time.perf_counter()
    artifacts, synths = _controllers(plan, todo, client, cache_dir, opts.retries)
    by_key = {f"{RUN_PREFIX}{r['key']}": r for r in todo}
    futures = [client.submit(execute, r, artifacts.get(r["weights"]) if r["kind"] == "scenario" else None,
                             plan.campaign.configs, key=k, retries=opts.retries) for k, r in by_key.items()]
    futures += [f for f in artifacts.values() if getattr(f, "key", None) in synths]
    failed = retried = 0
    run_wall_s = 0.0
    bar = tqdm(total=len(todo), file=sys.stderr, unit="run", disable=None if opts.progress else True,
               desc=plan.campaign.spec.name)
    with bar:
        for batch in as_completed(futures).batches():
            runs = [f for f in batch if f.key in by_key]
            extra = client.run_on_scheduler(_task_attempts, [f.key for f in runs], opts.retries) if runs else {}
            for fut in batch:
                if fut.key in synths:
                    variant, path = synths[fut.key]
                    if fut.status == "finished" and isinstance(art := fut.result(), ControllerArtifact):
                        write_text(path, to_json_text(art))
                    continue
                spec = by_key[fut.key]
                exc = fut.exception() if fut.status == "error" else None
                record = _failed(spec, exc) if exc is not None else fut.result()
                record["attempts"] = 1 + extra.get(fut.key, 0)
                store.append(record)
                fut.release()
                failed += record["status"] != "ok"
                retried += record["attempts"] > 1
                run_wall_s += record["wall_s"]
                bar.update(1)
    wall_s = time.perf_counter() - t0
    return CampaignSummary(runs=len(plan.runs), executed=len(todo), skipped=done, failed=failed, retried=retried,
                           wall_s=wall_s, run_wall_s=run_wall_s, workers=workers, results=store.path,
                           torn_bytes=store.torn_bytes)
