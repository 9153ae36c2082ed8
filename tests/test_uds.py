"""UDS diagnostics (daemon/diagnostics/) on python-can's virtual bus: the daemon in a thread of the
test process, udsoncan + can-isotp as the tester (tests/uds_scenario.py), and the pieces that
need no bus (DTC status bits, seed/key, calibration validation, the loop's handoff)."""

from __future__ import annotations

import json
import math
import threading
from pathlib import Path
from typing import Any

import pytest
from udsoncan.ResponseCode import ResponseCode as RC

from common.signals import StopFlag
from daemon.main import run_daemon
from tests.uds_rig import uds_configs
from tests.uds_scenario import CAL_EXO_DEG, run_scenario

BODY_ACC_TIMEOUT_DTC = "5A2187"     # corner RL (index 2 -> 0x5A20), slot 1 (BODY_ACC), FTB 0x87 missing message


def check_scenario(out: dict[str, Any]) -> None:
    """The acceptance items, the same on every bus."""
    assert out["active_at_start"]
    assert out["part_number"] == "SAVGS-ECU-0001" and out["serial_number"] == "HIL-0001"
    assert out["software_version"]
    assert len(bytes.fromhex(out["config_sha256"])) == 4 * 32 and out["config_sha256"] != "00" * 128
    assert set(out["ecu_state"]["corners"]) == {"RL"} and out["ecu_state"]["cycles"] > 0
    assert out["unknown_did_nrc"] == RC.RequestOutOfRange
    assert out["functional_tester_present"] and out["functional_exo_deg"] == pytest.approx(90.0)
    # the timeout: its DTC with testFailedThisOperationCycle, pending, confirmed, failedSinceClear,
    # and testFailed cleared again once the sensor is back
    assert out["safe_after_gap"] and out["active_after_gap"]
    after, before = out["faults_after"]["inputs"]["BODY_ACC"], out["faults_before"]["inputs"]["BODY_ACC"]
    assert after["timeouts"] > before["timeouts"]
    assert out["test_failed_cleared"]
    status = out["dtcs_after_gap"][BODY_ACC_TIMEOUT_DTC]
    assert status & 0x2E == 0x2E and not status & 0x01, f"status 0x{status:02X}"
    # calibration
    assert out["write_default_session_nrc"] == RC.ServiceNotSupportedInActiveSession
    assert out["write_locked_nrc"] == RC.SecurityAccessDenied
    assert out["wrong_key_nrc"] == RC.InvalidKey
    assert out["unlock"] and out["write_ok"]
    assert out["angle_on_wire_before_deg"] == pytest.approx(90.0, abs=0.01)
    assert out["exo_read_back_deg"] == pytest.approx(CAL_EXO_DEG)
    assert out["angle_on_wire_after_deg"] == pytest.approx(CAL_EXO_DEG, abs=0.01)
    assert out["out_of_range_nrc"] == RC.RequestOutOfRange
    assert out["recover_not_below_safe_nrc"] == RC.RequestOutOfRange
    assert out["wrong_length_nrc"] == RC.IncorrectMessageLengthOrInvalidFormat
    assert out["debounce_write_ok"]
    # after the restart: calibration persisted and applied, the DTC still stored (pending: failed in the
    # last operation cycle; not failed in this one), then cleared
    assert out["active_after_restart"]
    assert out["exo_after_restart_deg"] == pytest.approx(CAL_EXO_DEG)
    assert out["recover_debounce_after_restart"] == 50
    assert out["angle_on_wire_after_restart_deg"] == pytest.approx(CAL_EXO_DEG, abs=0.01)
    status = out["dtcs_after_restart"][BODY_ACC_TIMEOUT_DTC]
    assert status & 0x2C == 0x2C and not status & 0x03, f"status 0x{status:02X}"
    assert out["clear_ok"] and out["clear_unknown_group_nrc"] == RC.RequestOutOfRange
    # cleared: no failure bit left (0x50, "not completed since clear", until the next tests run; then 0x00)
    assert out["dtcs_after_clear"].get(BODY_ACC_TIMEOUT_DTC, 0) & 0x2F == 0


def test_uds_scenario_on_the_virtual_bus(tmp_path: Path) -> None:
    daemon_yaml, bus_yaml = uds_configs(tmp_path, "virtual")
    runs: list[dict[str, Any]] = []

    def start() -> tuple[threading.Thread, StopFlag]:
        stop = StopFlag()
        t = threading.Thread(target=lambda: runs.append(run_daemon(daemon_yaml, bus_yaml, stop=stop,
                                                                   log=lambda _line: None)), daemon=True)
        t.start()
        return t, stop

    def stop(handle: tuple[threading.Thread, StopFlag]) -> dict[str, Any]:
        t, flag = handle
        flag.request("test")
        t.join(30)
        return runs[-1]["diagnostics"] if runs else {}

    out = run_scenario(bus_yaml, daemon_yaml, start, stop)
    print(json.dumps({k: out[k] for k in ("timing", "dtcs_after_gap", "first_run")}, default=str))
    check_scenario(out)
    assert out["first_run"]["host"] == "thread" and out["first_run"]["commands_applied"] == 2
    assert out["first_run"]["tick_faults"] == 0
    store = json.loads((tmp_path / "nvm" / "calibration.json").read_text())
    assert math.isclose(store["exo_angle_deg"], CAL_EXO_DEG)
