"""Daemon and bus configs for the UDS tests: the shipped daemon YAML with the test control law,
no RT setup, generous input timeouts (the sensor node is a Python thread) and the diagnostics'
non-volatile store in the test's directory."""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import yaml

from tests.conftest import CONFIG

INPUT_TIMEOUT_PERIODS = 100.0   # 100 ms: on this loaded VM a daemon without RT priority is late by up to ~10 ms


def uds_configs(workdir: Path, interface: str, **diagnostics: Any) -> tuple[Path, Path]:
    """(daemon YAML, bus YAML) for a UDS test run on ``interface`` under ``workdir``."""
    workdir.mkdir(parents=True, exist_ok=True)
    data = yaml.safe_load((CONFIG / "daemon.yaml").read_text())
    data["control_law"]["factory"] = "tests.test_daemon_ecu:make_test_law"
    data["realtime"] = {"sched_fifo_priority": 0, "cpu_affinity": [], "mlockall": False, "gc_freeze": False,
                        "gc_disable": False}
    data["scheduler"]["input_poll_us"] = 0.0
    data["scheduler"]["input_wait_periods"] = 0.0    # the test's sensor node does not send every period
    for frame in data["ecu"]["inputs"].values():
        frame["timeout_periods"] = INPUT_TIMEOUT_PERIODS
    data["paths"] = {"timing_histogram": str(workdir / "timing.json"), "summary": str(workdir / "summary.json")}
    data["diagnostics"]["store"] = {"dtc_memory": str(workdir / "nvm" / "dtc_memory.json"),
                                    "calibration": str(workdir / "nvm" / "calibration.json")}
    data["diagnostics"].update(diagnostics)
    bus = yaml.safe_load((CONFIG / "bus.yaml").read_text())
    bus["interface"] = interface
    if interface == "virtual":
        bus["virtual"] = {"channel": f"uds_{uuid.uuid4().hex}", "receive_own_messages": False,
                          "preserve_timestamps": False}
    daemon_yaml, bus_yaml = workdir / "daemon.yaml", workdir / "bus.yaml"
    daemon_yaml.write_text(yaml.safe_dump(data, sort_keys=False))
    bus_yaml.write_text(yaml.safe_dump(bus, sort_keys=False))
    return daemon_yaml, bus_yaml
