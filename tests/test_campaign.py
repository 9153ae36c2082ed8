"""Campaigns (savgs/campaign/): the file is validated naming file and field; a spread changes the
plant through validated overrides; a campaign run is the `savgs simulate` run of the same request;
records on a 2-worker Dask cluster equal the same runs executed serially in this process; a worker
killed (SIGKILL) mid-campaign has its runs rerun, nothing lost, nothing duplicated; a resumed
campaign runs only what is missing, also after a torn last line; the CLI's --json keys."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from common.config import ConfigError
from firmware_model.vehicle import corner_design, load_vehicle
from savgs import runners
from savgs.campaign import engine, execute, report, spec, store
from savgs.controller_source import obtain_controller
from savgs.runners import ConfigPaths, RunRequest
from sim_bridge.actuator import load_actuator

REPO = Path(__file__).resolve().parent.parent
TIMING_KEYS = ("wall_s", "cpu_s", "pid", "attempts")       # what may differ between two executions of one run
SHORT_S = 2.6                                     # load transfer: the pulse is over at 2.4 s


def _write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _small(tmp_path: Path, points: int = 3, name: str = "small") -> Path:
    """load_transfer, short, sprung mass at ``points`` values and two damper scales: 2*points MIL runs."""
    return _write(tmp_path, f"""
name: {name}
seed: 5
runs:
  scenarios: [load_transfer]
  duration_s: {SHORT_S}
  spread:
    sprung_mass: {{min: 0.8, max: 1.2, points: {points}}}
    damper_scale: {{min: 0.9, max: 1.1, points: 2}}
""", f"{name}.yaml")


def _deterministic(record: dict) -> dict:
    out = {k: v for k, v in record.items() if k not in TIMING_KEYS}
    out["result"] = {k: v for k, v in out["result"].items() if k != "realtime_factor"}
    return out


@pytest.fixture(scope="module")
def client():
    with engine.connect(engine.EngineOptions(workers=2)) as c:
        yield c


def _run(plan: spec.Plan, path: Path, client, *, fresh: bool = False) -> engine.CampaignSummary:
    opts = engine.EngineOptions(retries=1, progress=False)
    with store.ResultStore(path, fresh=fresh) as st:
        return engine.run_campaign(plan, st, client, opts, path.parent / "controllers")


# --- the file ------------------------------------------------------------------------------------

@pytest.mark.parametrize(("body", "field"), [
    ("name: x\nseed: 1\nruns:\n  scenarios: [bumpy]\n", "runs.scenarios[0]"),
    ("name: x\nseed: 1\nruns:\n  scenarios: [bump]\n  spread:\n    tyre_stiffness: {min: 0, max: 1.1}\n",
     "runs.spread.tyre_stiffness.min"),
    ("name: x\nseed: 1\nruns:\n  scenarios: [bump]\n  spread:\n    sprung_mass: {min: 1.2, max: 0.8}\n",
     "runs.spread.sprung_mass"),
    ("name: x\nseed: 1\nruns:\n  scenarios: [bump]\n  exo_angles_deg: [10.0]\n", "runs.exo_angles_deg[0]"),
    ("name: x\nseed: 1\nruns:\n  scenarios: [bump]\n  levels: [hil]\n", "runs.levels[0]"),
    ("name: x\nseed: 1\nruns:\n  scenarios: [bump]\n  weights:\n    - {name: a, scale: {input_weights.nope: 2.0}}\n",
     "runs.weights[0].scale.input_weights.nope"),
    ("name: x\nseed: 1\nruns:\n  scenarios: [bump]\n  weights:\n    - {name: a, scale: {regularisation.fraction: 9}}\n",
     "runs.weights[0].scale.regularisation.fraction"),
    ("name: x\nseed: 1\nreplay:\n  logs: no_such_folder\n", "replay.logs"),
    ("name: x\nseed: 1\nrunz: {}\n", "runz"),
])
def test_bad_campaign_names_file_and_field(tmp_path: Path, body: str, field: str) -> None:
    path = _write(tmp_path, body)
    with pytest.raises(ConfigError) as exc:
        spec.load_campaign(path)
    assert exc.value.source == str(path)
    assert exc.value.field == field


def test_cli_bad_file_is_one_line_exit_2(tmp_path: Path) -> None:
    path = _write(tmp_path, "name: x\nseed: 1\nruns:\n  scenarios: [bump]\n  duration_s: -1\n")
    proc = subprocess.run([sys.executable, "-m", "savgs", "campaign", str(path), "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(REPO)), check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "runs.duration_s" in proc.stderr and str(path) in proc.stderr
    assert not (tmp_path / "o").exists()


def test_plan_product_sample_and_keys(tmp_path: Path) -> None:
    product = spec.plan_campaign(spec.load_campaign(_small(tmp_path)))
    assert len(product.runs) == 6
    assert sorted({r["spread"]["sprung_mass"] for r in product.runs}) == pytest.approx([0.8, 1.0, 1.2])
    sample_file = _write(tmp_path, "name: s\nseed: 9\nruns:\n  mode: sample\n  samples: 4\n  scenarios: [bump, "
                         "road_a]\n  random_road_seeds: 2\n  spread:\n    sprung_mass: {min: 0.8, max: 1.2}\n")
    a = spec.plan_campaign(spec.load_campaign(sample_file))
    b = spec.plan_campaign(spec.load_campaign(sample_file))
    assert len(a.runs) == 2 * 2 * 4 and [r["key"] for r in a.runs] == [r["key"] for r in b.runs]
    masses = {r["spread"]["sprung_mass"] for r in a.runs}
    assert len(masses) == 4 and all(0.8 <= m <= 1.2 for m in masses)
    other = spec.plan_campaign(spec.load_campaign(_write(tmp_path, sample_file.read_text().replace("seed: 9",
                                                                                                  "seed: 10"))))
    assert {r["spread"]["sprung_mass"] for r in other.runs} != masses


def test_spread_is_a_validated_override_of_the_plant(tmp_path: Path) -> None:
    vehicle = load_vehicle()
    nominal = corner_design(vehicle, "rear")
    heavy = corner_design(spec.spread_vehicle(vehicle, "rear", {"sprung_mass": 1.2, "damper_scale": 0.5,
                                                                "tyre_stiffness": 1.1}, "t"), "rear")
    assert heavy.sprung_mass_kg == pytest.approx(1.2 * nominal.sprung_mass_kg)
    assert heavy.params.damper.compression_low_n_s_m == pytest.approx(0.5 * nominal.params.damper.compression_low_n_s_m)
    assert heavy.params.damper.compression_knee_m_s == nominal.params.damper.compression_knee_m_s
    assert heavy.params.tyre_stiffness_n_m == pytest.approx(1.1 * nominal.params.tyre_stiffness_n_m)
    assert heavy.sd_preload_n == pytest.approx(1.2 * nominal.sd_preload_n)   # static balance follows the mass
    act = spec.spread_actuator(load_actuator(), {"actuator_limits": 0.9}, "t")
    assert act.limit_sets["peak"].torque_n_m == pytest.approx(0.9 * load_actuator().limit_sets["peak"].torque_n_m)
    with pytest.raises(ConfigError) as exc:
        spec.spread_vehicle(vehicle, "rear", {"unsprung_mass": -1.0}, "camp.yaml")
    assert exc.value.field == "runs.spread.unsprung_mass.unsprung_mass_kg"


def test_a_campaign_run_is_the_simulate_run_and_spread_changes_it(tmp_path: Path) -> None:
    plan = spec.plan_campaign(spec.load_campaign(_small(tmp_path)))
    art = obtain_controller(None, vehicle_path=ConfigPaths().vehicle, corner_name="rear")
    by_mass = {(r["spread"]["sprung_mass"], r["spread"]["damper_scale"]): r for r in plan.runs}
    nominal = execute.execute({**by_mass[(1.0, 0.9)], "spread": {}}, art, ConfigPaths())
    direct = runners.run(RunRequest(scenario="load_transfer", duration_s=SHORT_S)).to_json()
    assert nominal["status"] == "ok"
    assert nominal["result"]["ratio"] == direct["ratio"] and nominal["result"]["savgs"] == direct["savgs"]
    heavy = execute.execute(by_mass[(1.2, 0.9)], art, ConfigPaths())
    assert heavy["result"]["passive"]["zs_acc_rms"] != pytest.approx(direct["passive"]["zs_acc_rms"], rel=1e-3)


# --- the engine ----------------------------------------------------------------------------------

def test_parallel_records_equal_serial_ones(tmp_path: Path, client) -> None:
    plan = spec.plan_campaign(spec.load_campaign(_small(tmp_path)))
    summary = _run(plan, tmp_path / "par" / "results.jsonl", client)
    assert (summary.executed, summary.failed, summary.workers) == (6, 0, 2)
    parallel = store.ResultStore(tmp_path / "par" / "results.jsonl").records()
    assert len({r["pid"] for r in parallel}) == 2          # both workers ran some
    art = obtain_controller(None, vehicle_path=ConfigPaths().vehicle, corner_name="rear")
    serial = {r["key"]: execute.execute(r, art, ConfigPaths()) for r in plan.runs}
    assert sorted(r["key"] for r in parallel) == sorted(serial)
    for rec in parallel:
        assert _deterministic(rec) == _deterministic(serial[rec["key"]])
    assert summary.speedup_vs_serial is not None and summary.speedup_vs_serial > 0


def test_resume_runs_only_what_is_missing(tmp_path: Path, client) -> None:
    plan = spec.plan_campaign(spec.load_campaign(_small(tmp_path, points=2, name="resume")))
    path = tmp_path / "results.jsonl"
    first = _run(plan, path, client)
    assert (first.executed, first.skipped) == (4, 0)
    lines = path.read_text().splitlines(keepends=True)
    dropped = json.loads(lines[1])["key"]
    torn = lines[3][: len(lines[3]) // 2]                   # a record cut inside its write
    path.write_text(lines[0] + lines[2] + torn)
    again = _run(plan, path, client)
    assert (again.executed, again.skipped, again.failed) == (2, 2, 0)
    assert again.torn_bytes == len(torn.encode())
    records = store.ResultStore(path).records()
    keys = [r["key"] for r in records]
    assert sorted(keys) == sorted(r["key"] for r in plan.runs) and dropped in keys
    third = _run(plan, path, client)
    assert third.executed == 0 and third.speedup_vs_serial is None
    fresh = _run(plan, path, client, fresh=True)
    assert fresh.executed == 4 and len(store.ResultStore(path).records()) == 4


def test_worker_killed_mid_campaign(tmp_path: Path, client) -> None:
    plan = spec.plan_campaign(spec.load_campaign(_small(tmp_path, points=4, name="kill")))
    path = tmp_path / "results.jsonl"
    killed: list[int] = []

    def kill_one_busy_worker() -> None:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and not killed:
            if path.exists() and path.read_text().count("\n") >= 1:
                busy = [w for w, keys in client.processing().items() if keys]
                if busy:
                    pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                    os.kill(pid, signal.SIGKILL)
                    killed.append(pid)
                    return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one_busy_worker)
    killer.start()
    summary = _run(plan, path, client)
    killer.join()
    assert killed, "no worker was killed"
    records = store.ResultStore(path).records()
    keys = [r["key"] for r in records]
    assert len(keys) == len(set(keys)) == len(plan.runs) == 8       # nothing lost, nothing duplicated
    assert summary.failed == 0 and all(r["status"] == "ok" for r in records)
    assert summary.retried >= 1
    rerun = [r for r in records if r["attempts"] > 1]
    assert rerun and all(r["pid"] != killed[0] for r in rerun)


def test_weight_variant_resynthesised_cached_and_swept(tmp_path: Path, client) -> None:
    path = _write(tmp_path, f"""
name: weights
seed: 3
runs:
  scenarios: [load_transfer]
  duration_s: {SHORT_S}
  exo_angles_deg: [110.0, 120.0, 130.0]
  weights:
    - {{name: printed}}
    - {{name: wz2_x2, scale: {{output_weights.sprung_acceleration.gain: 2.0}}}}
""")
    plan = spec.plan_campaign(spec.load_campaign(path))
    results = tmp_path / "out" / "results.jsonl"
    first = _run(plan, results, client)
    assert (first.executed, first.failed) == (6, 0)
    cached = list((results.parent / "controllers").glob("wz2_x2-*.json"))
    assert len(cached) == 1
    mtime = cached[0].stat().st_mtime_ns
    records = {r["key"]: r for r in store.ResultStore(results).records()}
    at = {(r["spec"]["weights"], r["spec"]["exo_angle_deg"]): r["result"]["ratio"] for r in records.values()}
    assert all(at[("wz2_x2", a)] != at[("printed", a)] for a in (110.0, 120.0, 130.0))
    again = _run(plan, results, client, fresh=True)             # same runs, controller from the cache
    assert again.executed == 6 and cached[0].stat().st_mtime_ns == mtime
    for rec in store.ResultStore(results).records():
        assert _deterministic(rec) == _deterministic(records[rec["key"]])
    rep = report.write_report(plan, records, results.parent)
    assert len(rep["exo_sweeps"]) == 2
    for sweep in rep["exo_sweeps"]:
        assert sweep["angles_deg"] == [110.0, 120.0, 130.0]
        assert sweep["optimum_deg"] == sweep["angles_deg"][int(np.argmin(sweep["zs_acc_rms_ratio"]))]
    assert Path(rep["files"]["exo_sweep_1"]).is_file() and Path(rep["files"]["markdown"]).is_file()


# --- the command ---------------------------------------------------------------------------------

def test_cli_json_and_fleet_report(tmp_path: Path) -> None:
    path = _write(tmp_path, f"name: cli\nseed: 3\nreplay:\n  logs: {REPO / 'tests' / 'data'}\n")
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "savgs", "campaign", str(path), "--workers", "1", "--out", str(out), "--json"]
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)
    assert proc.returncode == 0, proc.stderr
    obj = json.loads(proc.stdout)
    assert list(obj)[:5] == ["runs", "failed", "retried", "speedup_vs_serial", "results"]
    assert (obj["runs"], obj["failed"], obj["retried"], obj["executed"]) == (1, 0, 0, 1)
    rep = json.loads((out / "report.json").read_text())
    assert rep["fleet"]["logs"] == 1 and rep["fleet"]["mismatches"] == 0
    assert rep["fleet"]["per_log"][0]["commands_compared"] > 0
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, check=False)   # resumed: nothing to do
    again = json.loads(proc.stdout)
    assert (again["executed"], again["skipped"], again["speedup_vs_serial"]) == (0, 1, None)
