"""HIL on a real bus across OS processes (issue 4): the daemon and the simulator (or a fault
injector) on udp_multicast inside a lo-only network namespace made by the launcher, every
frame recorded by python-can's candump writer; the checks read the daemon's own consumption log,
which loses no frame.

Timing figures are printed for the closing note, never asserted against the wall clock:
"SAFE within 10 ms" is checked as a number of daemon cycles (the daemon sends one command
per cycle and skips, rather than catches up, after an overrun).
"""

from __future__ import annotations

import itertools
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import can
import pytest

from dbc.codec import load_codec
from savgs.hil import HilRequest, run_hil
from tests.conftest import CONFIG

pytestmark = pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare")
INJECTOR = Path(__file__).resolve().parent / "hil_injector.py"
CYCLE_S = 1e-3
SAFE_WITHIN_CYCLES = 10      # issue 4: SAFE within 10 ms of the first missed deadline at 1 kHz
RECOVER_DEBOUNCE_CYCLES = 100  # config/daemon.yaml ecu.state.recover_debounce_cycles
SENSOR_FRAMES = ("BODY_ACC", "WHEEL_NODE", "ACT_DRIVE")


def _request(tmp_path: Path, artifact_path: Path, **kw) -> HilRequest:
    base = dict(scenario="bump", duration_s=6.0, bus="isolated", exo_angle_deg=90.0,
                artifact_path=str(artifact_path), controller_config=str(CONFIG / "controller.yaml"),
                vehicle_path=str(CONFIG / "vehicle.yaml"), corner="rear", sim_config=str(CONFIG / "sim.yaml"),
                daemon_config=str(CONFIG / "daemon.yaml"), bus_config=str(CONFIG / "bus.yaml"),
                workdir=tmp_path / "hil", record=True)
    base.update(kw)
    return HilRequest(**base)


def _commands(rows):
    codec = load_codec()
    modes = codec.choices("SAVGS_CMD", "Mode")
    return [(t, modes.get(int(s["Mode"]), str(s["Mode"])), s["SlSpeedCmd_radps"]) for t, n, s, _ in rows
            if n == "SAVGS_CMD"]


def _daemon_rows(log: Path) -> list[tuple[float, str, dict, int | None]]:
    """Rows (time, frame, signals, counter) from the daemon's own consumption log (every command it sent, every frame
    it drained; the bus recorder loses frames on a loaded machine, which made a recovery look
    shorter than the debounce, and a lost run of 15 frames look like a repeated counter): the
    sensor frames it drained and the frames it sent, its own udp_multicast echoes left out."""
    codec = load_codec()
    sensor_ids = {codec.frame(name).frame_id for name in SENSOR_FRAMES}
    rows = []
    for msg in can.LogReader(str(log)):
        if msg.is_rx == (msg.arbitration_id in sensor_ids):
            d = codec.decode(msg)
            rows.append((msg.timestamp, d.name, d.signals, d.counter))
    return rows


def test_kill_and_restart_the_simulator(tmp_path, artifact_path):
    run = run_hil(_request(tmp_path, artifact_path, kill_sim_at_s=6.0, restart_sim_at_s=7.0))
    rows = _daemon_rows(run.daemon_record_path)
    cmds = _commands(rows)
    sensor_t = sorted(t for t, n, _, _ in rows if n in SENSOR_FRAMES)
    gaps = [(b - a, a) for a, b in itertools.pairwise(sensor_t)]
    gap_s, t_last = max(gaps)
    assert gap_s > 0.5, "the kill left no gap in the sensor traffic"
    first_missed = t_last + CYCLE_S
    after = [c for c in cmds if c[0] > first_missed and c[0] < t_last + gap_s]
    i_safe = next(i for i, c in enumerate(after) if c[1] == "SAFE")
    print(f"SAFE {1e3 * (after[i_safe][0] - first_missed):.1f} ms after the first missed deadline "
          f"({i_safe + 1} cycles)")
    assert i_safe + 1 <= SAFE_WITHIN_CYCLES
    assert all(c[2] == 0.0 and c[1] in ("DEGRADED", "SAFE") for c in after[i_safe:])
    # back to ACTIVE after the debounce once the restarted simulator talks again
    t_back = t_last + gap_s
    later = [c for c in cmds if c[0] >= t_back]
    i_active = next(i for i, c in enumerate(later) if c[1] == "ACTIVE")
    print(f"ACTIVE again {1e3 * (later[i_active][0] - t_back):.0f} ms after the simulator came back")
    assert i_active >= RECOVER_DEBOUNCE_CYCLES * 0.9
    assert any(c[2] != 0.0 for c in later[i_active:])
    summary = run.daemon_summary
    assert summary["ecu"]["internal_faults"] == 0 and summary["loop_faults"] == 0
    assert summary["stop_reason"] == "SIGTERM"


@pytest.mark.parametrize("fault", ["crc", "counter", "range"])
def test_bad_frames_are_never_used(tmp_path, artifact_path, fault):
    start_s, end_s = 1.0, 1.5           # after the daemon's first ACTIVE command
    template = (sys.executable, str(INJECTOR), "{bus_yaml}", "60.0", fault, repr(start_s), repr(end_s))
    run = run_hil(_request(tmp_path, artifact_path, sim_cmd_template=template))
    rows = _daemon_rows(run.daemon_record_path)
    cmds = _commands(rows)
    body = [(t, s, c) for t, n, s, c in rows if n == "BODY_ACC"]
    codec = load_codec()
    bad_t = [msg.timestamp for msg in can.LogReader(str(run.daemon_record_path))
             if msg.is_rx and msg.arbitration_id == codec.frame("BODY_ACC").frame_id and not codec.decode(msg).usable]
    if fault == "counter":  # usable on its own; bad only as a repeat
        bad_t = [t for (t, _, c), (_, _, c_prev) in zip(body[1:], body[:-1], strict=True) if c == c_prev]
    assert bad_t, "the injector sent no bad frame"
    before = [c for c in cmds if c[0] < bad_t[0]]
    assert any(c[1] == "ACTIVE" and c[2] != 0.0 for c in before), "never ACTIVE before the fault"
    window = [c for c in cmds if bad_t[0] + 5 * CYCLE_S <= c[0] <= bad_t[-1]]
    assert window and all(c[2] == 0.0 and c[1] in ("DEGRADED", "SAFE") for c in window)
    if fault == "range":
        # a used out-of-range acceleration (65.5 against 1.0 m/s²) would kick the command through
        # the controller's feedthrough: next to the first bad frame it changes no faster than before
        # (a flipped CRC bit or a repeated counter carries the same value, so the wire cannot tell)
        steps_before = [abs(b[2] - a[2]) for a, b in itertools.pairwise(before[-200:])]
        around = [c for c in cmds if bad_t[0] - 2 * CYCLE_S <= c[0] <= bad_t[0] + 5 * CYCLE_S]
        steps_around = [abs(b[2] - a[2]) for a, b in itertools.pairwise(around) if b[2] != 0.0]
        print(f"range: command step before <= {max(steps_before):.4f} rad/s, around the first bad frame "
              f"<= {max(steps_around, default=0.0):.4f} rad/s")
        assert max(steps_around, default=0.0) <= 2 * max(steps_before) + 2e-3
    counts = run.daemon_summary["ecu"]["inputs"]["BODY_ACC"]
    assert counts[{"crc": "crc", "counter": "counter", "range": "range"}[fault]] > 0
    assert run.daemon_summary["ecu"]["internal_faults"] == 0


def test_hil_scenario_json_over_isolated_bus(tmp_path, artifact_path):
    res = subprocess.run([sys.executable, "-m", "savgs", "simulate", "--scenario", "bump", "--level", "hil",
                          "--bus", "isolated", "--duration", "3", "--controller", str(artifact_path), "--json",
                          "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    report = json.loads(res.stdout)
    for key in ("scenario", "level", "duration_s", "passive", "savgs", "ratio", "limits_respected",
                "energy_residual_rel", "realtime_factor", "timing", "bus"):
        assert key in report
    assert report["level"] == "hil" and report["bus"]["kind"] == "isolated"
    assert report["limits_respected"] is True
    assert report["ecu"]["cycles_in_state"]["ACTIVE"] > 0
    timing = report["timing"]["daemon"]
    assert timing["cycles"] > 1000 and math.isfinite(timing["wake_late_us"]["p99"])
