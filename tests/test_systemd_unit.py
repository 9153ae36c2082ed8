"""The shipped systemd unit and networkd files (deploy/systemd/) against the daemon's and the bus's config.

The unit repeats what config/daemon.yaml and config/bus.yaml say (RT priority, CPU, bit rate, transmit
queue); these tests hold the copies equal. ``systemd-analyze verify`` checks the unit's syntax where
systemd's tools are installed (no running systemd needed); the ExecStart path is pointed at this
checkout's venv for it, as an installation would.
"""

from __future__ import annotations

import configparser
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from tests.conftest import CONFIG, REPO

DEPLOY = REPO / "deploy" / "systemd"
UNIT = DEPLOY / "savgs-ecu.service"
INSTALLED_SAVGS = "/opt/savgs-hil/.venv/bin/savgs"


def _ini(path: Path) -> configparser.ConfigParser:
    parser = configparser.ConfigParser(interpolation=None, strict=True)
    parser.optionxform = str          # systemd keys are case-sensitive
    parser.read_string(path.read_text())
    return parser


def test_unit_is_a_notify_service_with_watchdog_and_rt_limits():
    unit = _ini(UNIT)
    svc = unit["Service"]
    daemon = yaml.safe_load((CONFIG / "daemon.yaml").read_text())
    assert svc["Type"] == "notify" and svc["NotifyAccess"] == "main"
    assert svc["WatchdogSec"].endswith("s") and float(svc["WatchdogSec"][:-1]) > 0
    assert svc["Restart"] == "on-failure"
    assert svc["LimitMEMLOCK"] == "infinity"
    assert int(svc["LimitRTPRIO"]) == daemon["realtime"]["sched_fifo_priority"]
    assert [int(c) for c in svc["CPUAffinity"].split()] == daemon["realtime"]["cpu_affinity"]
    argv = shlex.split(svc["ExecStart"])
    assert argv[0] == INSTALLED_SAVGS and argv[1] == "daemon"
    assert "--daemon-config" in argv and "--bus-config" in argv
    assert "can0" in unit["Unit"]["BindsTo"]


def test_networkd_files_match_the_bus_config():
    bus = yaml.safe_load((CONFIG / "bus.yaml").read_text())
    netdev = _ini(DEPLOY / "80-vcan0.netdev")
    assert netdev["NetDev"]["Kind"] == "vcan" and netdev["NetDev"]["Name"] == "vcan0"
    assert _ini(DEPLOY / "80-vcan0.network")["Match"]["Name"] == "vcan0"
    for link in ("80-vcan0.link", "80-can0.link"):
        assert int(_ini(DEPLOY / link)["Link"]["TransmitQueueLength"]) == bus["vcan_txqueuelen"]
    bitrate = _ini(DEPLOY / "80-can0.network")["CAN"]["BitRate"]
    assert bitrate == "1M" and bus["bitrate"] == 1_000_000


def test_systemd_analyze_verify(tmp_path):
    assert shutil.which("systemd-analyze"), "systemd-analyze missing: apt-get install systemd (make test does)"
    savgs = Path(sys.executable).with_name("savgs")
    assert savgs.is_file(), f"no savgs console script beside {sys.executable} (make venv installs it)"
    unit = tmp_path / UNIT.name
    unit.write_text(UNIT.read_text().replace(INSTALLED_SAVGS, str(savgs)))
    done = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
