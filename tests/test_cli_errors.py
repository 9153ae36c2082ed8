"""What a newcomer sees: the run summary of every level, and the errors and notes of the CLI
(exit status and the words a user needs), through the real ``savgs`` process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from daemon.state import State
from savgs.commands.simulate import summary_lines
from savgs.run_check import RunCheckLimits, check, drive_view, load_run_check_limits

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / "tests" / "data"


def _cli(*args: str, cwd: Path | None = None, env: dict | None = None,
         timeout: float = 300) -> subprocess.CompletedProcess:
    full_env = {**os.environ, "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.run([sys.executable, "-m", "savgs", *args], capture_output=True, text=True, timeout=timeout,
                          cwd=cwd, env=full_env)


# --- run summary and run check ---------------------------------------------------------------

def test_drive_view_counts_the_commands_per_state():
    modes = np.array([State.INIT] * 10 + [State.ACTIVE] * 80 + [State.DEGRADED] * 3 + [State.SAFE] * 5)
    view = drive_view(modes, watchdog_trips=1, duration_s=0.1, rate_hz=1000.0)
    assert view["cycles_in_state"] == {"INIT": 10, "ACTIVE": 80, "DEGRADED": 3, "SAFE": 5}
    assert view["control_cycles"] == 100 and view["commands_applied"] == 98
    assert view["cycles_without_command"] == 2 and view["watchdog_trips"] == 1


def test_check_names_every_limit_exceeded():
    limits = load_run_check_limits()
    modes = np.array([State.INIT] * 10 + [State.ACTIVE] * 4000 + [State.SAFE] * (limits.max_safe_cycles + 150))
    report = {"drive": drive_view(modes, 0, 6.0, 1000.0),
              "timing": {"daemon": {"cycles": 10_000, "overruns": 500}},
              "rt": {"daemon": {"warnings": ["SCHED_FIFO priority 80 not set (Operation not permitted)"]}, "sim": {}}}
    verdict = check(report, limits)
    assert verdict["measures"] == "fail-safe"
    text = " ".join(verdict["reasons"])
    assert "SAFE cycles during the scenario" in text and "passive suspension" in text
    assert "without a command" in text             # 6000 cycles, 4160 commands
    assert "daemon overran 500 of 10000 cycles" in text
    assert verdict["rt_warnings"] == ["daemon: SCHED_FIFO priority 80 not set (Operation not permitted)"]


def test_clean_run_measures_the_control():
    modes = np.array([State.INIT] * 10 + [State.ACTIVE] * 5990)
    verdict = check({"drive": drive_view(modes, 0, 6.0, 1000.0)})
    assert verdict == {"measures": "control", "reasons": [], "rt_warnings": []}


@pytest.fixture(scope="module")
def sil_bump(artifact_path, tmp_path_factory):
    """``savgs simulate --level sil`` as a user runs it, text and JSON (one run each)."""
    cwd = tmp_path_factory.mktemp("sil_bump")
    args = ("simulate", "--scenario", "bump", "--level", "sil", "--duration", "1.5", "--controller", str(artifact_path))
    return _cli(*args, cwd=cwd), _cli(*args, "--json", cwd=cwd)


def test_sil_text_says_what_the_ecu_did(sil_bump):
    text, _ = sil_bump
    assert text.returncode == 0, text.stderr
    out = text.stdout
    assert "zs_acc_rms [m/s²]" in out and "tire_force_dyn_rms [N]" in out and "power_avg_w [W]" in out
    assert "ECU during the scenario" in out and "ACTIVE" in out and "SAFE 0" in out
    assert "cycles without a command" in out and "drive watchdog trips" in out
    assert "verdict: the figure measures the control law" in out


def test_sil_json_carries_the_check_and_stays_one_object(sil_bump):
    _, js = sil_bump
    assert js.returncode == 0, js.stderr
    report = json.loads(js.stdout)
    assert report["run_check"]["measures"] == "control"
    drive = report["drive"]
    assert drive["cycles_in_state"]["SAFE"] == 0 and drive["cycles_in_state"]["ACTIVE"] > 0
    # the same real run flagged when the limits say so: INIT's 10 debounce cycles over a limit of 5
    strict = RunCheckLimits(max_degraded_cycles=0, max_safe_cycles=0, max_init_cycles=5,
                            max_cycles_without_command_percent=1.0, max_watchdog_trips=0,
                            max_overruns_per_million=0.0)
    flagged = {**report, "run_check": check(report, strict)}
    assert flagged["run_check"]["measures"] == "fail-safe"
    warning = [line for line in summary_lines(flagged) if line.startswith("WARNING")]
    assert len(warning) == 1 and "INIT cycles during the scenario" in warning[0]
    assert "measures the ECU's fail-safe, not the control law" in warning[0]


def test_mil_text_says_there_is_no_ecu(artifact_path, tmp_path):
    res = _cli("simulate", "--scenario", "bump", "--level", "mil", "--duration", "1.5", "--controller",
               str(artifact_path), cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "ECU: none at MIL" in res.stdout and "commands clamped" in res.stdout
    assert "verdict: the figure measures the control law" in res.stdout


# --- --bus isolated without namespaces ------------------------------------------------------------

def _fake_unshare(tmp_path: Path, probe_ok: bool) -> dict:
    """A PATH whose ``unshare`` fails as the kernel refuses a namespace (or only the run, not the probe)."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    script = bin_dir / "unshare"
    probe = 'case "$*" in *" -- true") exit 0;; esac\n' if probe_ok else ""
    script.write_text(f"#!/bin/sh\n{probe}echo 'unshare: unshare failed: Operation not permitted' >&2\nexit 1\n")
    script.chmod(0o755)
    return {"PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}", "TMPDIR": str(tmp_path)}


def test_isolated_without_namespaces_says_what_is_needed(artifact_path, tmp_path):
    res = _cli("simulate", "--scenario", "bump", "--level", "hil", "--bus", "isolated", "--controller",
               str(artifact_path), cwd=tmp_path, env=_fake_unshare(tmp_path, probe_ok=False))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr and res.stdout == ""
    err = res.stderr
    assert "Operation not permitted" in err and "namespace" in err
    assert "root" in err and "CAP_SYS_ADMIN" in err and "unprivileged user namespaces" in err
    assert "kernel.unprivileged_userns_clone" in err and "user.max_user_namespaces" in err
    assert "--bus vcan0" in err
    assert not list(tmp_path.glob("savgs-hil-*")), "an empty work dir was left behind"


def test_failed_hil_run_keeps_the_logs_it_points_to(artifact_path, tmp_path):
    res = _cli("simulate", "--scenario", "bump", "--level", "hil", "--bus", "isolated", "--controller",
               str(artifact_path), cwd=tmp_path, env=_fake_unshare(tmp_path, probe_ok=True))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "the HIL run did not start" in res.stderr and "unshare" in res.stderr
    logs = Path(res.stderr.rsplit("logs in ", 1)[1].strip())
    assert logs.is_dir() and (logs / "plan.json").is_file() and (logs / "daemon.yaml").is_file()


# --- replay of a log without metadata ---------------------------------------------------------------

@pytest.fixture(scope="module")
def bare_sil_log(tmp_path_factory) -> Path:
    """The reference SIL log copied without its .meta.json (as `cp` or candump would leave it)."""
    path = tmp_path_factory.mktemp("bare") / "bump_sil.log"
    path.write_bytes((DATA / "bump_sil.log").read_bytes())
    return path


@pytest.fixture(scope="module")
def replay_cwd(artifact_path, tmp_path_factory) -> Path:
    """A working directory whose out/controller.json (the daemon's default artifact) is current."""
    cwd = tmp_path_factory.mktemp("replay_cwd")
    (cwd / "out").mkdir()
    (cwd / "out" / "controller.json").write_bytes(Path(artifact_path).read_bytes())
    return cwd


def test_replay_without_metadata_says_what_it_assumed(bare_sil_log, replay_cwd):
    res = _cli("replay", str(bare_sil_log), "--show", "2", cwd=replay_cwd)
    assert res.returncode == 1                     # HIL defaults on a SIL log: mismatches
    out = res.stdout
    assert "has no metadata" in out and f"{bare_sil_log}.meta.json is missing" in out
    assert "cycle latency 70 µs" in out and "exogenous SL angle" in out
    assert "--cycle-latency-us 0 --exo-angle-deg" in out
    assert "these mismatches may come from the defaults assumed" in out


def test_replay_without_metadata_json_note_on_stderr(bare_sil_log, replay_cwd):
    res = _cli("replay", str(bare_sil_log), "--json", "--cycle-latency-us", "0", "--exo-angle-deg", "120",
               cwd=replay_cwd)
    assert res.returncode == 0, res.stderr         # the options the note names reproduce the SIL log
    report = json.loads(res.stdout)
    assert report["mismatches"] == 0 and report["metadata"] is False
    assert report["assumed_without_metadata"] == {"own_frames_received": False}
    assert "has no metadata" in res.stderr


def test_replay_with_metadata_has_no_note(replay_cwd):
    res = _cli("replay", str(DATA / "bump_sil.log"), cwd=replay_cwd)
    assert res.returncode == 0 and "has no metadata" not in res.stdout


# --- smaller cases -------------------------------------------------------------------------------------

def test_record_scenario_without_a_source_says_what_is_needed(tmp_path):
    res = _cli("record", str(tmp_path / "x.log"), "--scenario", "bump")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "--duration S or --frames N" in res.stderr and "add --sil" in res.stderr and "--hil" in res.stderr
    assert not (tmp_path / "x.log").exists()


def test_simulate_refuses_a_bus_below_hil():
    res = _cli("simulate", "--scenario", "bump", "--level", "sil", "--bus", "vcan0")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "--bus vcan0 is for --level hil" in res.stderr and "virtual bus" in res.stderr


def test_busload_over_its_limit_exits_1_and_says_so():
    res = _cli("busload", "--bitrate", "250000")
    assert res.returncode == 1
    assert "OVER the 50 % design limit (exit status 1)" in res.stdout
    ok = _cli("busload")
    assert ok.returncode == 0 and "ok" in ok.stdout.splitlines()[-1]


def test_geometry_text_is_rounded_with_units_json_keeps_precision():
    text = _cli("geometry")
    js = json.loads(_cli("geometry", "--json").stdout)
    assert text.returncode == 0
    rows = dict(line.split(None, 1) for line in text.stdout.splitlines())
    assert rows["k_eq"].endswith("N/m") and rows["f_sprung_hz"].endswith("Hz")
    assert rows["R_SD"] == f"{js['R_SD']:.4g}" != repr(js["R_SD"])
    assert len(repr(js["R_SD"])) > 8            # the JSON value is not rounded


def test_stale_default_controller_is_kept_aside_and_said(artifact_path, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    old = out / "controller.json"
    old.write_bytes(Path(artifact_path).read_bytes())
    config = tmp_path / "controller.yaml"        # the same weights, another file: another config hash
    config.write_text((REPO / "config" / "controller.yaml").read_text() + "\n# edited\n")
    res = _cli("simulate", "--scenario", "bump", "--duration", "0.5", "--controller-config", str(config),
               cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert "was synthesised from another configuration" in res.stderr
    assert f"kept as {out / 'controller.stale.json'}" in res.stderr and "re-run" not in res.stderr
    assert (out / "controller.stale.json").read_bytes() == Path(artifact_path).read_bytes()
    assert old.read_bytes() != Path(artifact_path).read_bytes()


# --- progress -----------------------------------------------------------------------------------------

def test_progress_on_stderr_never_on_json_stdout(artifact_path, tmp_path):
    env = {"SAVGS_PROGRESS": "1"}
    sil = _cli("simulate", "--scenario", "road_a", "--level", "sil", "--duration", "1", "--controller",
               str(artifact_path), "--json", cwd=tmp_path, env=env)
    assert sil.returncode == 0, sil.stderr
    assert json.loads(sil.stdout)["level"] == "sil"          # stdout: one JSON object and nothing else
    assert "SIL run" in sil.stderr and "s simulated" in sil.stderr
    sweep = _cli("sweep", "--offsets", "90,100", "--duration", "0.5", "--controller", str(artifact_path),
                 "--out", str(tmp_path / "sweep"), "--json", cwd=tmp_path, env=env)
    assert sweep.returncode == 0, sweep.stderr
    assert json.loads(sweep.stdout)["offsets_deg"] == [90.0, 100.0]
    # its total: a fast run may never redraw before the bar is removed
    assert "sweep: road_a at each Δθ_e" in sweep.stderr and "/2 [" in sweep.stderr
    quiet = _cli("sweep", "--offsets", "90", "--duration", "0.5", "--controller", str(artifact_path),
                 "--out", str(tmp_path / "sweep"), cwd=tmp_path, env={"SAVGS_PROGRESS": "0"})
    assert quiet.returncode == 0 and "sweep: road_a" not in quiet.stderr
