"""The simulator bridge as a bus node (sim_bridge/node.py, issue 4 item 3): frame cadence and
phase, E2E, command timing and validity, the drive watchdog, determinism, quantisation, the
energy balance, ground truth and metrics, the real-time loop on python-can's virtual bus and
``savgs sim``. Virtual time only; no wall-clock asserts (DESIGN §7)."""

from __future__ import annotations

import dataclasses
import json
import math
import threading

import can
import numpy as np
import pytest

from common.config import ConfigError
from dbc.bus import load_bus_config, open_bus
from dbc.codec import load_codec
from dbc.contract import control_rate_hz, load_contract
from savgs import cli
from savgs import metrics as savgs_metrics
from sim_bridge import groundtruth, plant
from sim_bridge.node import (
    SimNode,
    load_sim_config,
    node_from_config,
)
from sim_bridge.realtime import run_realtime
from sim_bridge.scenarios import load_scenario, scenario_inputs
from sim_bridge.sensors import load_sensors, make_sensors
from tests.conftest import CONFIG

# The quarter car's frames, by role, from the shipped wire contract.
WIRING = load_contract()[1].corners[0]
BODY_FRAME = WIRING.inputs["sprung_acc_m_s2"].frame
WHEEL_FRAME = WIRING.inputs["deflection_m"].frame
DRIVE_FRAME = WIRING.inputs["sl_angle_rad"].frame
CMD_FRAME = WIRING.command["mode"].frame
MS = 1e-3
ACTIVE, SAFE = 1, 3  # DBC SAVGS_CMD.Mode value table
# Phases off the 0.25 ms plant grid for the cadence test: sample instants fall between steps.
WHEEL_PHASE_S = 3e-4
DRIVE_PHASE_S = 5.5e-4


@pytest.fixture(scope="module")
def sim_cfg():
    return load_sim_config(CONFIG / "sim.yaml")


@pytest.fixture(scope="module")
def codec():
    return load_codec()


@pytest.fixture(scope="module")
def sensors_cfg():
    return load_sensors(CONFIG / "sensors.yaml", control_rate_hz(*load_contract()))


@pytest.fixture(scope="module")
def bump():
    return load_scenario(CONFIG / "scenarios.yaml", "bump")


def make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg, duration_s=0.2, sensors=None,
              drive=None) -> SimNode:
    inputs = scenario_inputs(bump, sim_cfg.plant_step_s, duration_s)
    return SimNode(rear, actuator_params, inputs, sensors or sensors_cfg, codec, drive or sim_cfg.drive,
                   load_contract()[1].corners[0])


@pytest.fixture
def node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg):
    return make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg)


def cmd(codec, t_s: float, speed: float, counter: int, mode: int = ACTIVE) -> can.Message:
    return codec.encode(CMD_FRAME, {"Mode": mode, "SlSpeedCmd_radps": speed, "SlAngleCmd_rad": 2.0},
                        counter % 16, t_s)


def run_ms(node: SimNode, until_ms: int, commands=(), start_ms: int = 1) -> list[can.Message]:
    """Advance in 1 ms calls; each command is handed over in the first call that reaches its timestamp."""
    pending = sorted(commands, key=lambda m: m.timestamp)
    frames = []
    for i in range(start_ms, until_ms + 1):
        t = i * MS
        due = [m for m in pending if m.timestamp <= t]
        pending = pending[len(due):]
        frames += node.advance(t, due)
    return frames


def by_frame(codec, frames):
    out: dict[str, list] = {}
    for m in frames:
        out.setdefault(codec.decode(m).name, []).append(m)
    return out


# ----------------------------------------------------------------------------- sensor frames

@pytest.fixture(scope="module")
def phased_run(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg):
    """1 s with the wheel and drive nodes off the plant grid, a moving SL (commands each 1 ms)."""
    cfg = dataclasses.replace(
        sensors_cfg,
        unsprung_accel=dataclasses.replace(sensors_cfg.unsprung_accel, phase_offset_s=WHEEL_PHASE_S),
        lvdt=dataclasses.replace(sensors_cfg.lvdt, phase_offset_s=WHEEL_PHASE_S),
        encoder=dataclasses.replace(sensors_cfg.encoder, phase_offset_s=DRIVE_PHASE_S))
    node = make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg, duration_s=1.1, sensors=cfg)
    commands = [cmd(codec, i * MS + 1e-4, 2.0 * math.sin(2 * math.pi * 3.0 * i * MS), i) for i in range(1000)]
    frames = run_ms(node, 1000, commands)
    return node, cfg, frames


def test_frame_cadence_and_phase_per_node(phased_run, codec):
    node, cfg, frames = phased_run
    phases = {BODY_FRAME: cfg.sprung_accel.phase_offset_s, WHEEL_FRAME: WHEEL_PHASE_S, DRIVE_FRAME: DRIVE_PHASE_S}
    groups = by_frame(codec, frames)
    assert set(groups) == set(phases)
    for name, msgs in groups.items():
        period = codec.frame(name).cycle_time_s
        stamps = np.array([m.timestamp for m in msgs])
        assert np.sum(stamps < 1.0) == round(1.0 / period)  # frames per second = 1 / GenMsgCycleTime
        grid = phases[name] + np.arange(stamps.size) * period
        np.testing.assert_allclose(stamps, grid, rtol=0, atol=1e-12)
        assert stamps[-1] <= 1.0
    assert np.all(np.diff([m.timestamp for m in frames]) >= 0.0)  # sent in time order


def test_e2e_counters_increment_per_frame(phased_run, codec):
    for msgs in by_frame(codec, phased_run[2]).values():
        decoded = [codec.decode(m) for m in msgs]
        assert all(d.usable for d in decoded)
        assert [d.counter for d in decoded] == [i % 16 for i in range(len(decoded))]


def test_encoded_values_equal_the_sensor_model_on_the_plant_output(phased_run, codec, rear):
    """A fresh sensor chain fed OUT[floor(t/dt)] reproduces every decoded value exactly: the
    sampling rule (latest step start ≤ instant), the models and the codec's rounding agree."""
    node, cfg, frames = phased_run
    gt = node.ground_truth()
    models = make_sensors(cfg)
    chains = {BODY_FRAME: {"SprungAccZ_mps2": ("sprung_accel", lambda r: r[plant.OUT_ZS_ACC])},
              WHEEL_FRAME: {"UnsprungAccZ_mps2": ("unsprung_accel", lambda r: r[plant.OUT_ZU_ACC]),
                            "SuspDeflection_m": ("lvdt", lambda r: r[plant.OUT_TRAVEL])},
              DRIVE_FRAME: {"SlAngle_rad": ("encoder",
                                            lambda r: (r[plant.OUT_TH_SL] - rear.theta_sl_min0_rad) % (2 * math.pi))}}
    for name, msgs in by_frame(codec, frames).items():
        message = codec.database.get_message_by_name(name)
        scale = {sig.name: sig.scale for sig in message.signals}
        for m in msgs:
            k = math.floor(m.timestamp / gt.dt_s + 1e-6)
            if k == gt.n_steps:  # the last instant, at the grid point the state reached: not a recorded step
                continue
            row = gt.out[k]
            raw = message.decode(m.data, scaling=False)  # the codes on the wire
            for sig, (sensor, true_of) in chains[name].items():
                value = models[sensor].sample(float(true_of(row)))
                assert raw[sig] == round(value / scale[sig]), (name, sig, m.timestamp)
            if name == DRIVE_FRAME:
                assert raw["SlSpeed_radps"] == round(row[plant.OUT_W_SL] / scale["SlSpeed_radps"])
    assert np.ptp(gt.out[:, plant.OUT_TH_SL]) > 0.05  # the SL really moved


def test_drive_limit_bits_follow_the_plant(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg):
    node = make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg, duration_s=0.3)
    frames = run_ms(node, 300, [cmd(codec, i * MS, 14.0 * (-1) ** (i // 60), i) for i in range(300)])
    gt = node.ground_truth()
    seen = 0
    for m in by_frame(codec, frames)[DRIVE_FRAME]:
        s = codec.decode(m).signals
        limited = gt.out[math.floor(m.timestamp / gt.dt_s + 1e-6), plant.OUT_LIMITED] > 0
        bits = s["TorqueLimited"] + s["PowerLimited"] + s["SpeedLimited"]
        assert bits == (1 if limited else 0)
        seen += limited
    assert seen > 0


# ----------------------------------------------------------------------------- commands

def test_command_acts_from_the_first_step_at_or_after_its_timestamp(node, codec):
    t_c = 10.1 * MS  # between plant steps 40 (10.0 ms) and 41 (10.25 ms)
    frames = node.advance(5 * MS, [cmd(codec, t_c, 2.0, 0)])  # handed over before its time
    frames += run_ms(node, 25, start_ms=6)  # ends before the watchdog would trip
    gt = node.ground_truth()
    k_c = math.ceil(t_c / gt.dt_s)
    assert k_c == 41
    assert np.all(gt.omega_cmd_rad_s[:k_c] == 0.0) and np.all(gt.omega_cmd_rad_s[k_c:] == 2.0)
    # the drive's reference moves only over step k_c: OUT at the start of k_c still holds it
    th_ref = gt.out[:, plant.OUT_TH_REF]
    assert np.all(th_ref[:k_c + 1] == th_ref[0]) and th_ref[k_c + 1] > th_ref[0]
    assert list(gt.cmd_step) == [k_c] and gt.cmd_time_s[0] == t_c
    assert node.link.late_commands == 0


def test_a_command_received_after_its_step_acts_late_and_is_counted(node, codec):
    run_ms(node, 20)
    node.advance(21 * MS, [cmd(codec, 10.1 * MS, 2.0, 0)])
    gt = node.ground_truth()
    assert list(gt.cmd_step) == [80]  # the next step to integrate after 20 ms
    assert node.link.late_commands == 1


def test_corrupted_command_is_ignored(node, codec):
    good = cmd(codec, 10 * MS, 2.0, 0)
    bad = cmd(codec, 11 * MS, -3.0, 1)
    data = bytearray(bad.data)
    data[3] ^= 0x10  # a bit of the speed: the CRC no longer matches
    bad = can.Message(timestamp=bad.timestamp, arbitration_id=bad.arbitration_id, data=bytes(data),
                      is_extended_id=False)
    assert not codec.decode(bad).crc_ok
    run_ms(node, 15, [good, bad])
    gt = node.ground_truth()
    assert set(np.unique(gt.omega_cmd_rad_s)) == {0.0, 2.0}
    assert node.link.rejected["crc"] == 1 and len(gt.cmd_step) == 1


def test_repeated_counter_and_modes(node, codec, sim_cfg):
    n = sim_cfg.drive.recover_commands
    commands = [cmd(codec, 10 * MS, 2.0, 5), cmd(codec, 11 * MS, -1.0, 5)]     # repeated counter: stale
    commands += [cmd(codec, (12 + i) * MS, 1.5, 6 + i, mode=SAFE) for i in range(n)]   # valid, but SAFE: hold
    t_follow = (12 + n) * MS
    commands += [cmd(codec, t_follow + i * MS, 1.0, 6 + n + i) for i in range(3)]
    run_ms(node, 12 + n + 4, commands)
    gt = node.ground_truth()
    assert node.link.rejected["counter_repeated"] == 1 and node.link.fault_holds == 1
    k = [round(t / gt.dt_s) for t in (10 * MS, 11 * MS, t_follow)]
    assert np.all(gt.omega_cmd_rad_s[k[0]:k[1]] == 2.0)
    # the faulty step holds at once, and so do the clean SAFE commands after it
    assert np.all(gt.omega_cmd_rad_s[k[1]:k[2]] == 0.0) and np.all(gt.command_live[k[1]:k[2]])
    assert np.all(gt.omega_cmd_rad_s[k[2]:] == 1.0)


def test_a_fault_holds_the_drive_until_enough_clean_commands(node, codec, sim_cfg):
    n = sim_cfg.drive.recover_commands
    commands = [cmd(codec, 10 * MS, 2.0, 5), cmd(codec, 11 * MS, 2.0, 9)]      # counter jump: a second sender
    commands += [cmd(codec, (12 + i) * MS, 1.0, 10 + i) for i in range(n + 2)]
    run_ms(node, 12 + n + 3, commands)
    gt = node.ground_truth()
    assert node.link.rejected["counter_sequence"] == 1
    k_fault, k_back = round(11 * MS / gt.dt_s), round((12 + n - 1) * MS / gt.dt_s)
    assert np.all(gt.omega_cmd_rad_s[k_fault:k_back] == 0.0)      # n - 1 clean commands: still holding
    assert np.all(gt.omega_cmd_rad_s[k_back:] == 1.0)               # the n-th clean command acts


def test_a_second_sender_at_3x_never_drives_the_actuator(node, codec):
    """The ECU's commands (counter c, 0.5 rad/s) and a spoofer's (its own counter, 3 frames per ms, 14 rad/s)
    interleave: every plant step sees a counter or rate fault, so the drive holds."""
    commands = [cmd(codec, i * MS, 0.5, i) for i in range(10, 20)]
    attack = [cmd(codec, i * MS + j * MS / 4, 14.0, 3 * i + j) for i in range(20, 60) for j in (1, 2, 3)]
    commands += [cmd(codec, i * MS, 0.5, i) for i in range(20, 60)] + attack
    run_ms(node, 61, commands)
    gt = node.ground_truth()
    k_attack = round(20 * MS / gt.dt_s)
    assert np.all(gt.omega_cmd_rad_s[k_attack:] != 14.0)
    assert np.max(np.abs(gt.omega_cmd_rad_s[k_attack:])) <= 0.5
    assert node.link.rejected["rate"] > 0 and node.link.fault_holds > 0


def test_watchdog_zeroes_speed_after_the_timeout_and_a_new_command_resumes(node, codec, sim_cfg):
    timeout = sim_cfg.drive.watchdog_timeout_s
    last = 30 * MS
    commands = [cmd(codec, i * MS, 2.0, i) for i in range(10, 31)] + [cmd(codec, 100 * MS, 1.0, 9)]
    frames = run_ms(node, 120, commands)
    gt = node.ground_truth()
    k_first, k_last, k_trip, k_resume = (math.ceil(t / gt.dt_s - 1e-6)
                                         for t in (10 * MS, last, last + timeout, 100 * MS))
    assert list(gt.watchdog_trip_step) == [k_trip, k_resume + k_trip - k_last]
    assert np.all(gt.omega_cmd_rad_s[k_first:k_trip] == 2.0)
    assert np.all(gt.omega_cmd_rad_s[k_trip:k_resume] == 0.0) and not np.any(gt.command_live[k_trip:k_resume])
    assert np.all(gt.omega_cmd_rad_s[k_resume:] == 1.0)  # any counter is accepted after a trip
    # (the second trip, 20 ms after the last command at 100 ms, is at the grid point the state reached)
    # the SL stops once the drive holds: speed decays to ~0 within 20 ms of the trip
    assert abs(gt.out[k_resume - 1, plant.OUT_W_SL]) < 0.05 < abs(gt.out[k_trip, plant.OUT_W_SL])
    enabled = {round(m.timestamp / MS): codec.decode(m).signals["DriveEnabled"]
               for m in by_frame(codec, frames)[DRIVE_FRAME]}
    assert [enabled[i] for i in (9, 10, 49, 50, 99, 100)] == [0, 1, 1, 0, 0, 1]


# ----------------------------------------------------------------------------- determinism, physics

def test_deterministic_and_independent_of_how_time_is_cut(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg):
    commands = [cmd(codec, i * MS + 2e-4, 1.5 * math.sin(0.05 * i), i) for i in range(150)]
    runs = []
    for cut in ("ms", "ms", "random"):
        node = make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg)
        if cut == "ms":
            frames = run_ms(node, 150, commands)
        else:
            rng = np.random.default_rng(7)
            frames, t, pending = [], 0.0, list(commands)
            while t < 150 * MS:
                t = min(150 * MS, t + rng.uniform(0.05, 2.3) * MS)
                due = [m for m in pending if m.timestamp <= t]
                pending = pending[len(due):]
                frames += node.advance(t, due)
        runs.append((node.ground_truth(), [(m.arbitration_id, bytes(m.data), m.timestamp) for m in frames]))
    (gt0, f0), *others = runs
    for gt, f in others:
        assert np.array_equal(gt.out, gt0.out) and np.array_equal(gt.omega_cmd_rad_s, gt0.omega_cmd_rad_s)
        assert f == f0


def test_energy_residual_small_with_a_moving_sl(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg):
    """Over the bump (at ~2 s) with the SL driven back and forth through the bus."""
    node = make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg, duration_s=3.0)
    run_ms(node, 3000, [cmd(codec, i * MS, 3.0 * math.sin(2 * math.pi * 1.5 * i * MS), i) for i in range(3000)])
    m = node.metrics()
    gt = node.ground_truth()
    assert abs(gt.x_end[plant.X_W_DRIVE] - gt.x_start[plant.X_W_DRIVE]) > 1.0
    assert m["energy_residual_rel"] <= 1e-6
    assert m["commands"]["applied"] == 3000 and m["commands"]["watchdog_trips"] == 0


def test_metrics_are_savgs_metrics_and_ground_truth_round_trips(phased_run, rear, tmp_path):
    node = phased_run[0]
    gt = node.ground_truth()
    m = node.metrics()
    assert groundtruth.run_metrics(gt.out, rear.static_tyre_load_n) == \
        savgs_metrics.run_metrics(gt.out, rear.static_tyre_load_n)
    assert all(m[k] == v for k, v in gt.metrics().items())
    assert set(groundtruth.METRIC_KEYS) == set(savgs_metrics.METRIC_KEYS)
    assert m["actuator"]["torque_max_abs_n_m"] == np.max(np.abs(gt.out[:, plant.OUT_TORQUE]))
    gt.save(tmp_path / "gt.npz")
    back = groundtruth.GroundTruth.load(tmp_path / "gt.npz")
    for f in dataclasses.fields(gt):
        a, b = getattr(gt, f.name), getattr(back, f.name)
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b


# ----------------------------------------------------------------------------- configuration

def test_sensor_grid_must_match_the_dbc(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg):
    slow = dataclasses.replace(sensors_cfg, sprung_accel=dataclasses.replace(sensors_cfg.sprung_accel,
                                                                             sample_rate_hz=500.0))
    with pytest.raises(ConfigError, match="GenMsgCycleTime"):
        make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg, sensors=slow)
    split = dataclasses.replace(sensors_cfg, lvdt=dataclasses.replace(sensors_cfg.lvdt, phase_offset_s=1e-4))
    with pytest.raises(ConfigError, match="one sample grid"):
        make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg, sensors=split)
    bad_mode = dataclasses.replace(sim_cfg.drive, follow_modes=("ACTIVE", "TURBO"))
    with pytest.raises(ConfigError, match="TURBO"):
        make_node(rear, actuator_params, bump, sensors_cfg, codec, sim_cfg, drive=bad_mode)


# ----------------------------------------------------------------------------- real time, CLI

def test_run_realtime_on_the_virtual_bus(sim_cfg, tmp_path):
    """A fake ECU answers every ACT_DRIVE frame with a command; an external stop ends the run.
    Only counts and files are checked, never latencies."""
    bus_cfg = load_bus_config(CONFIG / "bus.yaml")
    bus_cfg = dataclasses.replace(bus_cfg, virtual=dataclasses.replace(bus_cfg.virtual, channel="test_sim_node_rt"))
    node = node_from_config(sim_cfg, "bump", 1.0)
    codec = node.codec
    stop = threading.Event()
    received: list[can.Message] = []
    with open_bus(bus_cfg, "virtual") as sim_bus, \
            can.Bus(interface="virtual", channel=bus_cfg.virtual.channel) as ecu:
        def ecu_loop() -> None:
            counter = 0
            while not stop.is_set():
                m = ecu.recv(timeout=0.01)
                if m is None:
                    continue
                received.append(m)
                if codec.decode(m).name == DRIVE_FRAME:
                    ecu.send(cmd(codec, 0.0, 1.0, counter))
                    counter += 1
                if len(received) >= 150:
                    stop.set()
        thread = threading.Thread(target=ecu_loop)
        thread.start()
        try:
            report = run_realtime(node, sim_bus, 1.0, sim_cfg.realtime,
                                  align_to_grid=sim_cfg.pacing.align_to_grid, out_dir=tmp_path, stop=stop)
        finally:
            stop.set()
            thread.join()
    assert report["timing"]["stopped_by"] == "stop"
    assert sum(report["frames_sent"].values()) >= 150 and all(codec.decode(m).usable for m in received)
    assert report["commands"]["applied"] > 0
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["duration_s"] == report["duration_s"]
    assert set(groundtruth.METRIC_KEYS) <= set(on_disk)
    gt = groundtruth.GroundTruth.load(tmp_path / "groundtruth.npz")
    assert gt.n_steps == node.step_index and len(gt.cmd_step) == report["commands"]["applied"]


def test_savgs_sim_on_the_virtual_bus(tmp_path, capsys):
    rc = cli.main(["sim", "--scenario", "bump", "--interface", "virtual", "--duration", "0.05",
                   "--out", str(tmp_path), "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert report["scenario"] == "bump" and report["bus"]["interface"] == "virtual"
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "groundtruth.npz").is_file()


@pytest.mark.parametrize(("args", "words"), [
    (["--scenario", "nope"], "unknown scenario"),
    (["--scenario", "bump", "--interface", "bogus"], "unknown bus interface"),
    (["--scenario", "bump", "--sim-config", "/nonexistent/sim.yaml"], "cannot read"),
    (["--scenario", "bump", "--bus-config", "/nonexistent/bus.yaml"], "cannot read"),
    (["--scenario", "bump", "--duration", "-1"], "--duration"),
])
def test_savgs_sim_bad_input_is_one_line(args, words, capsys, tmp_path):
    rc = cli.main(["sim", *args, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and words in err and len(err.strip().splitlines()) == 1


def test_unknown_interface_in_bus_yaml(tmp_path, capsys):
    text = (CONFIG / "bus.yaml").read_text().replace("interface: socketcan", "interface: carrier_pigeon")
    (tmp_path / "bus.yaml").write_text(text)
    rc = cli.main(["sim", "--scenario", "bump", "--bus-config", str(tmp_path / "bus.yaml"), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "interface" in err and len(err.strip().splitlines()) == 1


@pytest.mark.vcan
def test_sim_node_over_real_vcan0(sim_cfg, tmp_path):
    """Inside uml-vcan: the node's frames cross a real vcan0 intact, with kernel timestamps."""
    bus_cfg = load_bus_config(CONFIG / "bus.yaml")
    node = node_from_config(sim_cfg, "bump", 0.2)
    with open_bus(bus_cfg, "socketcan") as sim_bus, can.Bus(interface="socketcan", channel="vcan0") as rx:
        report = run_realtime(node, sim_bus, 0.2, sim_cfg.realtime,
                                  align_to_grid=sim_cfg.pacing.align_to_grid, out_dir=tmp_path)
        got = []
        while (m := rx.recv(timeout=0.5)) is not None:
            got.append(m)
    assert len(got) == sum(report["frames_sent"].values())
    assert all(node.codec.decode(m).usable and m.timestamp > 0.0 for m in got)
