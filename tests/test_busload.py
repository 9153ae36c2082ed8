"""Worst-case bus load (DESIGN.md §5) and the ``savgs busload`` command (§8)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
import yaml
from cantools.database.can import Database

from dbc.busload import DEFAULT_BITRATE_BPS, LOAD_LIMIT, bus_load, fd_frame_bits_worst_case, frame_bits_worst_case
from dbc.codec import DEFAULT_DBC_PATH, load_database
from savgs.cli import UserError
from savgs.commands import busload as busload_cmd

BUS_YAML = Path(__file__).resolve().parents[1] / "config" / "bus.yaml"


@pytest.fixture(scope="module")
def db() -> Database:
    return load_database()


def test_frame_bits_match_canbusload_worst_case() -> None:
    assert frame_bits_worst_case(0) == 55
    assert frame_bits_worst_case(8) == 135
    # DESIGN.md §5: an 8-byte frame is 270 us at 500 kbit/s.
    assert frame_bits_worst_case(8) / 500_000 == pytest.approx(270e-6)


def test_one_frame_by_hand(db: Database) -> None:
    row = {f.name: f for f in bus_load(db, 1_000_000).frames}["BODY_ACC"]
    # BODY_ACC: DLC 4 -> 55 + 10*4 = 95 bits every 1 ms = 95 kbit/s = 9.5 % of 1 Mbit/s.
    assert (row.frame_id, row.dlc, row.bits, row.cycle_time_s) == (0x100, 4, 95, 0.001)
    assert row.load == pytest.approx(95 / 0.001 / 1_000_000) == pytest.approx(0.095)


def test_default_configuration_within_limit(db: Database) -> None:
    result = bus_load(db)
    assert result.bitrate_bps == DEFAULT_BITRATE_BPS
    # 1 ms frames: 115 + 95 + 115 + 125 bits; 10 ms heartbeat 135 bits and diagnosis 95 bits.
    by_hand = (115 + 95 + 115 + 125) / 1e-3 / 1e6 + (135 + 95) / 10e-3 / 1e6
    assert result.load_worst_case == pytest.approx(by_hand) == pytest.approx(0.473)
    assert result.load_worst_case <= LOAD_LIMIT


def test_500k_overloads_the_limit(db: Database) -> None:
    assert bus_load(db, 500_000).load_worst_case > 0.9


def test_2khz_rate_rescales_only_the_cycle_frames(db: Database) -> None:
    result = bus_load(db, rate_hz=2000.0)
    assert result.load_worst_case > 0.9
    cycles = {f.name: f.cycle_time_s for f in result.frames}
    assert cycles.pop("SAVGS_STATUS") == pytest.approx(0.010)
    assert cycles.pop("SAVGS_DIAG") == pytest.approx(0.010)
    assert set(cycles.values()) == {0.0005}


def test_bad_inputs_raise(db: Database, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="bitrate"):
        bus_load(db, 0)
    with pytest.raises(ValueError, match="rate"):
        bus_load(db, rate_hz=float("inf"))
    text = DEFAULT_DBC_PATH.read_text().replace('BA_ "GenMsgCycleTime" BO_ 288 1;\n', "")
    path = tmp_path / "no_cycle.dbc"
    path.write_text(text)
    with pytest.raises(ValueError, match=r"ACT_DRIVE.*GenMsgCycleTime"):
        bus_load(load_database(path))


def test_bus_yaml_bitrate_is_the_default() -> None:
    cfg = yaml.safe_load(BUS_YAML.read_text())
    assert cfg["bitrate"] == DEFAULT_BITRATE_BPS
    assert cfg["interface"] in ("socketcan", "udp_multicast", "virtual")
    assert cfg["interface"] in cfg


# --- the command ------------------------------------------------------------------------

def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    busload_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(["busload", *argv])
    return args.func(args)


def test_command_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"bitrate", "load_worst_case", "frames"}
    assert out["bitrate"] == DEFAULT_BITRATE_BPS
    assert out["load_worst_case"] == pytest.approx(0.473)
    assert {r["name"] for r in out["frames"]} == {"SAVGS_CMD", "BODY_ACC", "WHEEL_NODE", "ACT_DRIVE",
                                                  "SAVGS_STATUS", "SAVGS_DIAG"}
    for row in out["frames"]:
        assert set(row) == {"name", "id", "dlc", "bits", "cycle_time_s", "load"}


def test_command_json_rate_and_bitrate(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["--json", "--rate-hz", "2000", "--bitrate", "2000000"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["bitrate"] == 2_000_000
    assert out["load_worst_case"] == pytest.approx(0.92300 / 2)


def test_command_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run([]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "1000000 bit/s" in lines[0]
    body = [ln for ln in lines[1:] if not ln.startswith("-")]
    assert len({len(ln) for ln in body[:-1]}) == 1  # aligned columns
    assert any(ln.startswith("ACT_DRIVE") and "0x120" in ln for ln in body)
    assert "47.30" in lines[-1] and "ok" in lines[-1]


@pytest.mark.parametrize("argv", [["--bitrate", "0"], ["--rate-hz", "-1"], ["--dbc", "/no/such.dbc"]])
def test_command_user_errors(argv: list[str]) -> None:
    with pytest.raises(UserError):
        _run(argv)


# --- CAN FD --------------------------------------------------------------------------------

FD_DBC = DEFAULT_DBC_PATH.with_name("savgs_fd.dbc")


def test_fd_frame_bits_by_hand() -> None:
    # CORNER_FL, 20 data bytes, counted field by field (ISO 11898-1:2015 FD base format):
    # nominal: SOF 1 + ID 11 + RRS 1 + IDE 1 + FDF 1 + res 1 + BRS 1 = 17, worst-case stuff
    #   (17 - 1) // 4 = 4, CRC delimiter 1 + ACK 1 + ACK delimiter 1 + EOF 7 + IFS 3 = 13 -> 34;
    # data: ESI 1 + DLC 4 + 160 data bits = 165; dynamic stuff from SOF to the end of the data
    #   (17 + 165 - 1) // 4 = 45, minus the 4 already counted = 41; stuff count 4 + CRC-21 21 = 25
    #   with 1 + 25 // 4 = 7 fixed stuff bits -> 165 + 41 + 25 + 7 = 238.
    assert fd_frame_bits_worst_case(20) == (34, 238)
    # CRC-17 up to 16 bytes: 21-bit field, 6 fixed stuff bits. 16 bytes: 5 + 128 + 33 + 21 + 6 = 193.
    assert fd_frame_bits_worst_case(16) == (34, 193)
    # No data: 5 + (21 // 4 - 4 = 1) + 21 + 6 = 33 (the docstring's 33 + 10 n).
    assert fd_frame_bits_worst_case(0) == (34, 33)
    assert fd_frame_bits_worst_case(64) == (34, 38 + 10 * 64)
    # 81.6 us at 1 Mbit/s / 5 Mbit/s: 34 us + 238 / 5 us.
    row = {f.name: f for f in bus_load(load_database(FD_DBC), 1_000_000, data_bitrate_bps=5_000_000).frames}
    fl = row["CORNER_FL"]
    assert (fl.fd, fl.brs, fl.dlc, fl.bits_nominal, fl.bits_data, fl.bits) == (True, True, 20, 34, 238, 272)
    assert fl.time_s == pytest.approx(34e-6 + 238 / 5e6) == pytest.approx(81.6e-6)
    assert fl.load == pytest.approx(0.0816)


def test_fd_network_within_limit_at_1_and_5_mbit() -> None:
    db = load_database(FD_DBC)
    result = bus_load(db, 1_000_000, data_bitrate_bps=5_000_000)
    assert result.fd and result.data_bitrate_bps == 5_000_000
    # 1 ms: command 24 B (34 + 278 / 5 us) + four 20-byte corner frames; 10 ms: status 16 B (34 + 193 / 5).
    by_hand = ((34 + 278 / 5) + 4 * (34 + 238 / 5)) / 1000 + (34 + 193 / 5) / 10_000
    assert result.load_worst_case == pytest.approx(by_hand) == pytest.approx(0.42326)
    assert result.load_worst_case <= LOAD_LIMIT
    # SAE J2284-4's 500 kbit/s / 2 Mbit/s cannot carry it.
    assert bus_load(db, 500_000, data_bitrate_bps=2_000_000).load_worst_case > 0.9


def test_fd_without_brs_runs_at_nominal_rate(tmp_path: Path) -> None:
    text = FD_DBC.read_text().replace('BA_ "CANFD_BRS" BO_ 272 1;', 'BA_ "CANFD_BRS" BO_ 272 0;')
    path = tmp_path / "no_brs.dbc"
    path.write_text(text)
    row = {f.name: f for f in bus_load(load_database(path), 1_000_000, data_bitrate_bps=5_000_000).frames}
    assert not row["CORNER_FL"].brs and row["CORNER_FR"].brs
    assert (row["CORNER_FL"].bits_nominal, row["CORNER_FL"].bits_data) == (272, 0)
    assert row["CORNER_FL"].time_s == pytest.approx(272e-6)


def test_fd_needs_a_data_bitrate() -> None:
    db = load_database(FD_DBC)
    with pytest.raises(ValueError, match="data bitrate"):
        bus_load(db, 1_000_000)
    with pytest.raises(ValueError, match="data bitrate"):
        bus_load(db, 1_000_000, data_bitrate_bps=500_000)


def test_command_full_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["--vehicle", "full", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"fd", "bitrate", "data_bitrate", "load_worst_case", "buses", "frames"} <= set(out)
    assert (out["fd"], out["bitrate"], out["data_bitrate"]) == (True, 1_000_000, 5_000_000)
    assert out["load_worst_case"] == pytest.approx(0.42326) and out["load_worst_case"] <= LOAD_LIMIT
    assert len(out["buses"]) == 1
    bus = out["buses"][0]
    assert {"name", "fd", "bitrate", "data_bitrate", "load_worst_case", "frames"} <= set(bus)
    assert out["load_worst_case"] == max(b["load_worst_case"] for b in out["buses"])
    assert {r["name"] for r in out["frames"]} == {"SAVGS_CMD", "CORNER_FL", "CORNER_FR", "CORNER_RL",
                                                  "CORNER_RR", "SAVGS_STATUS"}
    for row in out["frames"]:
        assert {"name", "id", "dlc", "bits", "bits_nominal", "bits_data", "time_s", "fd", "brs", "bus",
                "cycle_time_s", "load"} <= set(row)
    assert sum(r["load"] for r in out["frames"]) == pytest.approx(out["load_worst_case"])


def test_command_exits_nonzero_over_the_limit(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["--vehicle", "full", "--json", "--bitrate", "500000", "--data-bitrate", "2000000"]) == 1
    assert json.loads(capsys.readouterr().out)["load_worst_case"] > LOAD_LIMIT
    assert _run(["--bitrate", "500000"]) == 1
    assert "OVER" in capsys.readouterr().out.splitlines()[-1]


def test_command_full_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["--vehicle", "full"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "1000000 bit/s / 5000000 bit/s data" in lines[0]
    assert any(ln.startswith("CORNER_RR") and "0x113" in ln and "81.6" in ln for ln in lines)
    assert "42.33" in lines[-1] and "ok" in lines[-1]


@pytest.mark.parametrize("argv", [["--vehicle", "full", "--dbc", str(DEFAULT_DBC_PATH)],
                                  ["--data-bitrate", "2000000"], ["--vehicle", "full", "--data-bitrate", "0"]])
def test_command_full_user_errors(argv: list[str]) -> None:
    with pytest.raises(UserError):
        _run(argv)
