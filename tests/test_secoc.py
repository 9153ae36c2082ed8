"""SecOC-style authentication of the full car's FD frames (issue 13 item 3; dbc/secoc.py): the MAC and
its layout, freshness and replay, key files, the ECU and the drive node on a python-can virtual bus.
The real-bus cases (a forged MAC and a replayed frame on udp_multicast across processes) are in
tests/test_full_car_hil.py; the per-frame cost in bench/bench_secoc.py."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys
import uuid

import can
import pytest
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from common.config import ConfigError, build
from daemon.ecu import EcuCore
from daemon.inputs import InputConfig
from daemon.main import load_daemon_config
from daemon.state import State
from dbc.contract import FULL_NETWORK_PATH, load_contract
from dbc.e2e import E2ESender
from dbc.secoc import (
    FV_BYTES,
    FV_MODULO,
    KEY_BYTES,
    MAC_BYTES,
    AuthVerdict,
    SecOc,
    SecOcConfig,
    create_key,
    load_key,
)
from sim_bridge.drive_link import DriveCommandParams, DriveLink
from tests.conftest import CONFIG, REPO
from tests.test_hardening import AccLaw

CODEC, NETWORK = load_contract(FULL_NETWORK_PATH)
KEY = bytes(range(KEY_BYTES))
OTHER_KEY = bytes(range(1, KEY_BYTES + 1))
RATE_HZ = 1000.0
PERIOD_S = 1.0 / RATE_HZ
T0 = 1_765_900_000.0
NOMINAL_ANGLE = round(math.radians(90.0), 4)
CORNER = "CORNER_FL"


def secoc(key: bytes = KEY) -> SecOc:
    assert NETWORK.secoc is not None
    return SecOc(CODEC, NETWORK.secoc, key)


def corner_values() -> dict[str, dict[str, float]]:
    """Plausible constant values of every corner frame (the ECU goes ACTIVE on them)."""
    roles = {"sprung_acc_m_s2": 0.5, "unsprung_acc_m_s2": 0.0, "deflection_m": 0.0, "sl_angle_rad": NOMINAL_ANGLE,
             "drive_fault": 0, "sl_speed_rad_s": 0.0, "enabled": 1, "torque_limited": 0, "power_limited": 0,
             "speed_limited": 0, "over_temp": 0}
    values: dict[str, dict[str, float]] = {}
    for c in NETWORK.corners:
        for role, ref in {**c.inputs, **c.drive_status}.items():
            values.setdefault(ref.frame, {})[ref.signal] = roles[role]
    return values


def frame_at(sender: E2ESender, name: str, t: float) -> can.Message:
    return sender.encode(name, corner_values()[name], t)


# ----------------------------------------------------------------------------- the authenticator


def test_the_mac_is_aes128_cmac_over_the_profile_1_layout() -> None:
    # NIST SP 800-38B / RFC 4493 example 2: the primitive is AES-128-CMAC
    c = CMAC(algorithms.AES(bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")))
    c.update(bytes.fromhex("6bc1bee22e409f96e93d7e117393172a"))
    assert c.finalize().hex() == "070a16b46b4d4144f79bdd9dd04a287c"
    s = secoc()
    spec = CODEC.frame(CORNER)
    first, length = spec.secoc_reserved
    msg = frame_at(E2ESender(CODEC, s.sender()), CORNER, T0)
    data = bytes(msg.data)
    fv = s.tick(T0)
    c = CMAC(algorithms.AES(KEY))
    c.update(spec.data_ids[0].to_bytes(2, "big") + data[2:first] + data[first + length:] + fv.to_bytes(8, "big"))
    assert data[first] == fv % FV_MODULO
    assert data[first + FV_BYTES:first + length] == c.finalize()[:MAC_BYTES]
    assert CODEC.decode(msg).crc_ok   # the E2E CRC covers the authenticator


def test_every_command_and_corner_frame_is_authenticated_and_the_status_frame_is_not() -> None:
    s = secoc()
    names = {n for n, spec in CODEC.frames.items() if spec.frame_id in s.frame_ids}
    assert names == {*NETWORK.command_frames, *NETWORK.input_frames}
    assert set(NETWORK.status.auth_bits) == set(NETWORK.input_frames)


def test_a_genuine_stream_passes_across_the_8_bit_wrap_and_a_burst() -> None:
    s = secoc()
    sender, check = E2ESender(CODEC, s.sender()), s.check(CODEC.frame(CORNER).frame_id)
    times = [T0 + k * PERIOD_S for k in range(600)] + [T0 + 0.6] * 8   # 600 ms, then 8 frames at once
    verdicts = [check.check(frame_at(sender, CORNER, t).data, t) for t in times]
    assert verdicts == [AuthVerdict.OK] * len(times)


def test_a_forged_a_replayed_and_a_late_frame_fail() -> None:
    s = secoc()
    spec = CODEC.frame(CORNER)
    sender, check = E2ESender(CODEC, s.sender()), s.check(spec.frame_id)
    sent = [frame_at(sender, CORNER, T0 + k * PERIOD_S) for k in range(300)]
    for m in sent[:257]:
        assert check.check(m.data, m.timestamp) is AuthVerdict.OK
    # a replay inside the window: authentic, not fresh
    assert check.check(sent[256].data, sent[256].timestamp + PERIOD_S) is AuthVerdict.NOT_FRESH
    # the frame of 256 ms ago (same FV byte, same alive counter): its MAC is for its own FV
    assert CODEC.decode(sent[1]).counter == CODEC.decode(sent[257]).counter
    assert check.check(sent[1].data, sent[257].timestamp) is AuthVerdict.MAC_FAIL
    # a signal changed by someone without the key, CRC recomputed
    forged = bytearray(sent[257].data)
    forged[3] ^= 0x01
    forged = spec.e2e.protect(bytes(forged), spec.data_ids[0])
    assert CODEC.decode_data(spec.frame_id, forged).crc_ok
    assert check.check(forged, sent[257].timestamp) is AuthVerdict.MAC_FAIL
    # the genuine frame, then the same one delayed past the acceptance window
    assert check.check(sent[257].data, sent[257].timestamp) is AuthVerdict.OK
    window = NETWORK.secoc.acceptance_window_s
    assert check.check(sent[258].data, sent[258].timestamp + window + 2 * PERIOD_S) is AuthVerdict.MAC_FAIL
    # under another key nothing verifies
    other = secoc(OTHER_KEY).check(spec.frame_id)
    assert other.check(sent[259].data, sent[259].timestamp) is AuthVerdict.MAC_FAIL


def test_a_window_the_8_bits_cannot_name_is_refused() -> None:
    with pytest.raises(ConfigError, match="acceptance_window_s"):
        build(SecOcConfig, {"key_file": "k", "freshness_tick_s": 0.001, "acceptance_window_s": 0.2}, "net.yaml",
              "secoc")


# ----------------------------------------------------------------------------- key files


def test_keygen_writes_a_private_key_and_never_overwrites_one(tmp_path) -> None:
    path = create_key(tmp_path / "keys" / "k.key")
    assert path.stat().st_mode & 0o777 == 0o600
    assert len(load_key(path)) == KEY_BYTES
    with pytest.raises(ConfigError, match="exists already"):
        create_key(path)
    assert not [p for p in path.parent.iterdir() if p != path]   # no temporary left beside it


@pytest.mark.parametrize(("mode", "text", "match"), [
    (0o644, KEY.hex(), "group- or world-accessible.*chmod 600"),
    (0o640, KEY.hex(), "group- or world-accessible"),
    (0o600, KEY.hex()[:-2], "15 bytes, AES-128 needs 16"),
    (0o600, "not hex", "one hex string"),
])
def test_a_loose_or_malformed_key_file_is_refused_by_name(tmp_path, mode, text, match) -> None:
    path = tmp_path / "k.key"
    path.write_text(text + "\n")
    os.chmod(path, mode)
    with pytest.raises(ConfigError, match=match) as exc:
        load_key(path)
    assert str(path) in str(exc.value)


def test_the_daemon_refuses_to_start_with_a_loose_key_file(tmp_path) -> None:
    """`savgs daemon` on the full network whose key file is world-readable: one line, exit 2, nothing run."""
    key = tmp_path / "loose.key"
    key.write_text(KEY.hex() + "\n")
    os.chmod(key, 0o644)
    net = tmp_path / "network_full.yaml"
    text = FULL_NETWORK_PATH.read_text().replace("key_file: var/secoc_dev.key", f"key_file: {key}")
    net.write_text(text.replace("dbc: savgs_fd.dbc", f"dbc: {REPO / 'dbc' / 'savgs_fd.dbc'}"))
    daemon_yaml = tmp_path / "daemon.yaml"
    daemon_yaml.write_text(f"base: {CONFIG / 'daemon_full.yaml'}\nnetwork: {net}\n")
    res = subprocess.run([sys.executable, "-m", "savgs", "daemon", "--daemon-config", str(daemon_yaml),
                          "--bus-config", str(CONFIG / "bus_full.yaml"), "--duration", "1"],
                         capture_output=True, text=True, cwd=REPO, timeout=120, check=False)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and str(key) in res.stderr and "chmod 600" in res.stderr


def test_keygen_cli_keeps_an_existing_key_only_when_asked(tmp_path) -> None:
    path = tmp_path / "k.key"
    run = [sys.executable, "-m", "savgs", "keygen", str(path)]
    assert subprocess.run(run, capture_output=True, cwd=REPO, check=False).returncode == 0
    again = subprocess.run(run, capture_output=True, text=True, cwd=REPO, check=False)
    assert again.returncode == 2 and "exists already" in again.stderr
    os.chmod(path, 0o644)
    kept = subprocess.run([*run, "--if-missing"], capture_output=True, text=True, cwd=REPO, check=False)
    assert kept.returncode == 2 and "chmod 600" in kept.stderr    # an existing key is checked, not trusted


# ----------------------------------------------------------------------------- the ECU and the drive


class FdRig:
    """The four corner units and the ECU core on one python-can virtual channel (FD), one cycle per
    period; ``forge`` names the corner frames sent under another key."""

    def __init__(self) -> None:
        opts = {"interface": "virtual", "channel": f"secoc-{uuid.uuid4().hex}", "preserve_timestamps": True}
        self.node, self.ecu_bus = can.Bus(**opts), can.Bus(**opts)
        cfg = load_daemon_config(CONFIG / "daemon_full.yaml")
        ecu = dataclasses.replace(cfg.ecu, inputs={f: InputConfig(3.0) for f in NETWORK.input_frames})
        law = AccLaw()
        self.core = EcuCore(ecu, CODEC, NETWORK, {c.name: law for c in NETWORK.corners}, rate_hz=RATE_HZ,
                            secoc=secoc(), exo_angle_deg=90.0)
        self.genuine = E2ESender(CODEC, secoc().sender())
        self.forger = E2ESender(CODEC, secoc(OTHER_KEY).sender())
        self.forge: set[str] = set()
        self.k = 0
        self.outs: list[list[can.Message]] = []

    def cycle(self) -> list[can.Message]:
        now = T0 + self.k * PERIOD_S
        if self.k:
            for name in NETWORK.input_frames:
                sender = self.forger if name in self.forge else self.genuine
                self.node.send(frame_at(sender, name, now - PERIOD_S + 3e-4))
        frames = []
        while (msg := self.ecu_bus.recv(timeout=0.0)) is not None:
            frames.append(msg)
        out = self.core.cycle(now, frames)
        self.outs.append(out)
        self.k += 1
        return out

    def close(self) -> None:
        self.node.shutdown()
        self.ecu_bus.shutdown()


def test_the_ecu_never_uses_a_forged_corner_frame_and_says_why() -> None:
    rig = FdRig()
    try:
        for _ in range(200):
            rig.cycle()
        assert rig.core.state is State.ACTIVE
        st = rig.core.validity.by_name[CORNER]
        accepted = st.frames_accepted
        rig.forge = {CORNER}
        for _ in range(50):
            rig.cycle()
        assert st.frames_accepted == accepted and st.auth_faults >= 49
        assert st.frames_passed == accepted    # nothing of the forger's passed a check
        corner_states = {c.name: c.state for c in rig.core.corners}
        assert corner_states["FL"] in (State.DEGRADED, State.SAFE)
        status = [CODEC.decode(m) for out in rig.outs[-50:] for m in out if CODEC.decode(m).name == "SAVGS_STATUS"]
        assert status and all(d.usable for d in status)
        assert any(d.signals["AuthFailFL"] for d in status)
        assert not any(d.signals["AuthFailFR"] or d.signals["CrcFailFL"] for d in status)
        # every command the ECU sent verifies at the drive
        cmd_id = CODEC.frame(NETWORK.command_frames[0]).frame_id
        check = secoc().check(cmd_id)
        cmds = [m for out in rig.outs for m in out if m.arbitration_id == cmd_id]
        assert all(check.check(m.data, m.timestamp) is AuthVerdict.OK for m in cmds)
    finally:
        rig.close()


def test_an_ecu_without_the_key_does_not_start() -> None:
    cfg = load_daemon_config(CONFIG / "daemon_full.yaml")
    ecu = dataclasses.replace(cfg.ecu, inputs={f: InputConfig(3.0) for f in NETWORK.input_frames})
    law = AccLaw()
    with pytest.raises(ConfigError, match=r"secoc: .* needs its key"):
        EcuCore(ecu, CODEC, NETWORK, {c.name: law for c in NETWORK.corners}, rate_hz=RATE_HZ)


def test_the_drive_follows_only_authentic_commands() -> None:
    params = DriveCommandParams(watchdog_timeout_s=0.01, max_delta_counter=1, follow_modes=("ACTIVE",),
                                rate_burst_frames=8.0, recover_commands=1)
    wiring = NETWORK.corner("FL")
    link = DriveLink(CODEC, wiring, params, 1e-4, secoc())
    link.auth.offset_s = T0        # the drive's virtual time 0 is T0 on the bus clock
    cmd = NETWORK.command_frames[0]
    signals = dict.fromkeys(CODEC.frame(cmd).signal_names, 0.0)
    mode = {v: k for k, v in CODEC.choices(cmd, wiring.command["mode"].signal).items()}["ACTIVE"]
    signals.update({wiring.command["mode"].signal: mode, wiring.command["sl_speed_cmd_rad_s"].signal: 1.0})
    genuine = E2ESender(CODEC, secoc().sender())
    forged = E2ESender(CODEC, secoc(OTHER_KEY).sender())
    for s in (genuine, forged):
        assert s.auth is not None
        s.auth.offset_s = T0
    link.receive([genuine.encode(cmd, signals, 0.001)])
    link.prepare(10)
    assert link.omega_cmd_rad_s == 1.0
    link.receive([forged.encode(cmd, {**signals, wiring.command["sl_speed_cmd_rad_s"].signal: -5.0}, 0.002)])
    link.prepare(20)
    assert link.omega_cmd_rad_s == 1.0 and link.rejected["auth"] == 1
    replay = genuine.encode(cmd, signals, 0.003)
    link.receive([replay, replay])
    link.prepare(30)
    assert link.rejected["freshness"] == 1 and len(link.log) == 2
