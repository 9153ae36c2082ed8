"""UDS diagnostics over udp_multicast inside a lo-only network namespace (DESIGN.md §7): the
daemon as a ``savgs daemon`` process whose UDS server is a forked child (diagnostics.host auto),
the tester, sensor node and observer in the scenario program (tests/uds_scenario.py), all
inside the namespace that ``unshare --net`` makes and that ends with its last process."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from savgs.hil import namespace_prefix
from tests.test_uds import check_scenario
from tests.uds_rig import uds_configs

pytestmark = pytest.mark.skipif(shutil.which("unshare") is None or shutil.which("ip") is None,
                                reason="needs util-linux unshare and iproute2 ip")
SCENARIO = Path(__file__).resolve().parent / "uds_scenario.py"
RUN_TIMEOUT_S = 600


def test_uds_scenario_on_udp_multicast_in_a_namespace(tmp_path: Path) -> None:
    daemon_yaml, bus_yaml = uds_configs(tmp_path, "udp_multicast")
    out_json = tmp_path / "scenario.json"
    cmd = [*namespace_prefix(), sys.executable, str(SCENARIO), str(bus_yaml), str(daemon_yaml), str(tmp_path),
           str(out_json), "--setup-lo"]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=RUN_TIMEOUT_S)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(out_json.read_text())
    print(json.dumps({k: out[k] for k in ("timing", "dtcs_after_gap", "first_run", "second_run")}))
    check_scenario(out)
    assert out["first_run"]["exit"] == 0 and out["second_run"]["exit"] == 0
    summary = json.loads((tmp_path / "summary.json").read_text())     # the second run's
    assert summary["diagnostics"]["host"] == "process" and summary["diagnostics"]["tick_faults"] == 0
    assert summary["loop_faults"] == 0 and summary["ecu"]["internal_faults"] == 0
