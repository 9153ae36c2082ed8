"""Worst-case bus load (DESIGN.md §5) and the ``savgs busload`` command (§8)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
import yaml
from cantools.database.can import Database

from dbc.busload import DEFAULT_BITRATE_BPS, LOAD_LIMIT, bus_load, frame_bits_worst_case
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
    # 1 ms frames: 115 + 95 + 115 + 125 bits; 10 ms heartbeat: 135 bits.
    by_hand = (115 + 95 + 115 + 125) / 1e-3 / 1e6 + 135 / 10e-3 / 1e6
    assert result.load_worst_case == pytest.approx(by_hand) == pytest.approx(0.4635)
    assert result.load_worst_case <= LOAD_LIMIT


def test_500k_overloads_the_limit(db: Database) -> None:
    assert bus_load(db, 500_000).load_worst_case > 0.9


def test_2khz_rate_rescales_only_the_cycle_frames(db: Database) -> None:
    result = bus_load(db, rate_hz=2000.0)
    assert result.load_worst_case > 0.9
    cycles = {f.name: f.cycle_time_s for f in result.frames}
    assert cycles.pop("SAVGS_STATUS") == pytest.approx(0.010)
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
    assert out["load_worst_case"] == pytest.approx(0.4635)
    assert {r["name"] for r in out["frames"]} == {"SAVGS_CMD", "BODY_ACC", "WHEEL_NODE", "ACT_DRIVE",
                                                  "SAVGS_STATUS"}
    for row in out["frames"]:
        assert set(row) == {"name", "id", "dlc", "bits", "cycle_time_s", "load"}


def test_command_json_rate_and_bitrate(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run(["--json", "--rate-hz", "2000", "--bitrate", "2000000"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["bitrate"] == 2_000_000
    assert out["load_worst_case"] == pytest.approx(0.91350 / 2)


def test_command_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run([]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "1000000 bit/s" in lines[0]
    body = [ln for ln in lines[1:] if not ln.startswith("-")]
    assert len({len(ln) for ln in body[:-1]}) == 1  # aligned columns
    assert any(ln.startswith("ACT_DRIVE") and "0x120" in ln for ln in body)
    assert "46.35" in lines[-1] and "ok" in lines[-1]


@pytest.mark.parametrize("argv", [["--bitrate", "0"], ["--rate-hz", "-1"], ["--dbc", "/no/such.dbc"]])
def test_command_user_errors(argv: list[str]) -> None:
    with pytest.raises(UserError):
        _run(argv)
