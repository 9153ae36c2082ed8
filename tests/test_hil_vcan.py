"""HIL over the real SocketCAN vcan0 inside ../shared/tools/uml-vcan (from .ci/run).

The guest has one vCPU and a 10 ms tick (DESIGN.md §7), so the daemon's 3 ms input timeouts
trip and it falls to SAFE often: this test checks only that both processes talk over vcan0
(kernel timestamps, both directions, the §8 JSON), never latency or control quality. Real-time
scheduling is switched off here: SCHED_FIFO on a single vCPU would starve the other process."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from tests.conftest import CONFIG

pytestmark = pytest.mark.vcan


def _without_rt(src, dst, key):
    data = yaml.safe_load(src.read_text())
    data[key]["sched_fifo_priority"] = 0
    data[key]["cpu_affinity"] = []
    dst.write_text(yaml.safe_dump(data))
    return dst


def test_hil_bump_over_vcan0(tmp_path, artifact_path):
    daemon_cfg = _without_rt(CONFIG / "daemon.yaml", tmp_path / "daemon.yaml", "realtime")
    sim_data = yaml.safe_load((CONFIG / "sim.yaml").read_text())
    sim_data["realtime"].update(sched_fifo_priority=0, cpu_affinity=[])
    sim_data["files"] = {k: str((CONFIG / v).resolve()) for k, v in sim_data["files"].items()}
    sim_cfg = tmp_path / "sim.yaml"
    sim_cfg.write_text(yaml.safe_dump(sim_data))
    res = subprocess.run([sys.executable, "-m", "savgs", "simulate", "--scenario", "bump", "--level", "hil",
                          "--bus", "vcan0", "--duration", "2.5", "--controller", str(artifact_path),
                          "--daemon-config", str(daemon_cfg), "--sim-config", str(sim_cfg), "--json"],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    assert report["bus"]["kind"] == "vcan0" and report["bus"]["interface"] == "socketcan"
    assert report["bus"]["commands"]["received"] > 0                       # ECU -> simulator
    assert report["ecu"]["inputs"]["BODY_ACC"]["accepted"] > 0              # simulator -> ECU
    assert report["limits_respected"] is True
