"""Daemon and bus configs for the UDS tests: the shipped daemon YAML with a proportional test law,
no RT setup, generous input timeouts (the sensor node is a Python thread) and the diagnostics'
non-volatile store in the test's directory; optionally the same contract at a lower control rate
(uml-vcan's single vCPU)."""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import yaml

from dbc.contract import DEFAULT_NETWORK_PATH, network_dbc_path, write_dbc_at_period
from tests.conftest import CONFIG
from tests.test_daemon_ecu import GAIN, PropLaw

INPUT_TIMEOUT_S = 0.3     # on this shared VM a daemon without RT priority stalls for 10-100+ ms at times
SHIPPED_RATE_HZ = 1000.0


def make_law(axle: str, rate_hz: float = SHIPPED_RATE_HZ) -> PropLaw:
    """``control_law.factory`` of the UDS tests: the daemon tests' proportional law at ``rate_hz``."""
    return PropLaw(GAIN, rate_hz)


def _network_at(workdir: Path, rate_hz: float) -> Path:
    """config/network.yaml naming a copy of its DBC whose every-cycle frames run at ``rate_hz``."""
    dbc = write_dbc_at_period(network_dbc_path(DEFAULT_NETWORK_PATH), workdir / "savgs_rate.dbc", 1.0 / rate_hz)
    data = yaml.safe_load(DEFAULT_NETWORK_PATH.read_text())
    data["dbc"] = str(dbc)
    path = workdir / "network.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def uds_configs(workdir: Path, interface: str, rate_hz: float = SHIPPED_RATE_HZ,
                **diagnostics: Any) -> tuple[Path, Path]:
    """(daemon YAML, bus YAML) for a UDS test run on ``interface`` under ``workdir``."""
    workdir.mkdir(parents=True, exist_ok=True)
    data = yaml.safe_load((CONFIG / "daemon.yaml").read_text())
    data["control_law"] = {"factory": "tests.uds_rig:make_law", "args": {"rate_hz": rate_hz}}
    if rate_hz != SHIPPED_RATE_HZ:
        data["network"] = str(_network_at(workdir, rate_hz))
    data["realtime"] = {"sched_fifo_priority": 0, "cpu_affinity": [], "mlockall": False, "gc_freeze": False,
                        "gc_disable": False}
    data["scheduler"]["input_poll_us"] = 0.0
    data["scheduler"]["input_wait_periods"] = 0.0    # the test's sensor node does not send every period
    for frame in data["ecu"]["inputs"].values():
        frame["timeout_periods"] = INPUT_TIMEOUT_S * rate_hz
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
