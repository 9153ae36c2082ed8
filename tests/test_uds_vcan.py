"""UDS diagnostics over the real SocketCAN vcan0 inside ../shared/tools/uml-vcan (from .ci/run):
the same scenario as on the virtual bus and on udp_multicast (tests/uds_scenario.py), the
daemon a ``savgs daemon`` process whose UDS server is a forked child with kernel CAN filters.
The guest has one vCPU and a 10 ms tick (DESIGN.md §7): nothing here is about time."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from dbc.bus import load_bus_config
from tests.conftest import CONFIG
from tests.test_uds import check_scenario
from tests.uds_rig import uds_configs

pytestmark = pytest.mark.vcan
SCENARIO = Path(__file__).resolve().parent / "uds_scenario.py"
RUN_TIMEOUT_S = 600
ISOTP_RX_TIMEOUT_MS = 10000
GUEST_RATE_HZ = 100.0
VCAN_TXQUEUELEN_MIN = 100


def _txqueuelen(n: int) -> int:
    """vcan0's transmit queue: uml-vcan leaves the vcan default of 10 frames, which a burst of ISO-TP
    consecutive frames overflows (ENOBUFS); bus.yaml's vcan_txqueuelen is the length to use."""
    subprocess.run(["ip", "link", "set", "vcan0", "txqueuelen", str(n)], check=False, capture_output=True)
    return int(Path("/sys/class/net/vcan0/tx_queue_len").read_text())


def test_uds_scenario_on_vcan0(tmp_path: Path) -> None:
    assert _txqueuelen(load_bus_config(CONFIG / "bus.yaml").vcan_txqueuelen) >= VCAN_TXQUEUELEN_MIN
    # the guest's one vCPU runs everything (UML makes every syscall expensive): the contract at 100 Hz,
    # and ISO-TP may wait seconds for a frame
    daemon_yaml, bus_yaml = uds_configs(tmp_path, "socketcan", rate_hz=GUEST_RATE_HZ, isotp={
        "tx_padding": 0xCC, "blocksize": 0, "stmin": 0, "rx_flowcontrol_timeout": ISOTP_RX_TIMEOUT_MS,
        "rx_consecutive_frame_timeout": ISOTP_RX_TIMEOUT_MS})
    out_json = tmp_path / "scenario.json"
    res = subprocess.run([sys.executable, str(SCENARIO), str(bus_yaml), str(daemon_yaml), str(tmp_path),
                          str(out_json)], capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(out_json.read_text())
    check_scenario(out)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["diagnostics"]["host"] == "process" and summary["bus"]["interface"] == "socketcan"
