"""Plumbing of ``savgs tables`` and ``savgs sweep`` (issue 3 item 5 reporting) on short runs:
JSON keys, every paper value in the markdown, atomic files, the sweep optimum in range."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from firmware_model.artifact import write_artifact
from savgs import reports
from savgs.cli import UserError, main

SHORT_ROAD_S = "3"  # seconds of random road: enough for every code path, far too short for the physics
TABLE_KEYS = ("level", "road_duration_s", "table1", "table2", "power_avg_w", "paper_table1", "paper_table2",
              "psd_body_peak_change_db", "limits_respected", "runs", "files")
SWEEP_KEYS = ("scenario", "duration_s", "offsets_deg", "zs_acc_rms_ratio", "tire_force_dyn_rms_ratio",
              "power_avg_w", "power_avg_norm", "reference_offset_deg", "optimum_offset_deg",
              "optimum_offset_interp_deg", "optimum_by_metric_deg", "at_optimum", "limits_respected", "paper")


@pytest.fixture(scope="module")
def controller_path(artifact, tmp_path_factory) -> str:
    path = tmp_path_factory.mktemp("reports_controller") / "controller.json"
    write_artifact(path, artifact)
    return str(path)


@pytest.fixture(scope="module")
def tables_run(controller_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("tables")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["tables", "--duration", SHORT_ROAD_S, "--out", str(out), "--json", "--controller",
                     controller_path])
    return code, json.loads(buf.getvalue()), out


def test_tables_json_keys_and_shape(tables_run):
    code, report, _ = tables_run
    assert code == 0
    for key in TABLE_KEYS:
        assert key in report
    assert report["road_duration_s"] == pytest.approx(float(SHORT_ROAD_S))
    assert set(report["table1"]) == set(reports.TABLE1_SCENARIOS)
    assert set(report["table2"]) == set(reports.TABLE2_SCENARIOS)
    for _, _, key in reports.TABLE_ROWS:
        for s in reports.TABLE1_SCENARIOS:
            assert set(report["table1"][s]) == set(reports.TABLE1_LIMITS)
            assert report["table1"][s]["peak"][key] > 0.0
        for s in reports.TABLE2_SCENARIOS:
            assert report["table2"][s][key] > 0.0
    assert len(report["runs"]) == len(reports.table_runs())
    assert {r["limits"] for r in report["runs"] if r["scenario"] == "bump"} == {"peak", "continuous"}


def test_tables_markdown_carries_every_paper_value(tables_run):
    _, report, out = tables_run
    markdown = (out / "tables.md").read_text()
    for scenario in reports.TABLE1_SCENARIOS:
        for limits in reports.TABLE1_LIMITS:
            for value in reports.PAPER_TABLE1[scenario][limits].values():
                assert f"{value:.3f}" in markdown
    for scenario in reports.TABLE2_SCENARIOS:
        for value in reports.PAPER_TABLE2[scenario].values():
            assert f"{value:.3f}" in markdown
        assert f"{reports.PAPER_POWER_W[scenario]:.0f} W" in markdown
    assert json.loads((out / "tables.json").read_text())["table2"] == report["table2"]


def test_tables_files_written_without_leftovers(tables_run):
    _, report, out = tables_run
    for path in report["files"].values():
        assert (out / path.split("/")[-1]).stat().st_size > 0
    assert not list(out.glob(".*.tmp"))


def test_json_write_is_atomic(tmp_path):
    target = tmp_path / "tables.json"
    target.write_text('{"previous": true}\n')
    with pytest.raises(TypeError):
        reports.write_json(target, {"fine": list(range(1000)), "broken": object()})  # fails mid-stream
    assert json.loads(target.read_text()) == {"previous": True}
    assert not list(tmp_path.glob(".*.tmp"))
    with pytest.raises(TypeError):
        reports.write_json(tmp_path / "new.json", {"broken": object()})
    assert not (tmp_path / "new.json").exists()


def test_parse_offsets():
    grid = reports.parse_offsets("30:150:7.5")
    assert grid.size == 17 and grid[0] == 30.0 and grid[-1] == 150.0 and 90.0 in grid
    np.testing.assert_array_equal(reports.parse_offsets("90,45,45"), [45.0, 90.0])
    for bad in ("a:b:c", "30:150:0", "150:30:7.5", "x"):
        with pytest.raises(UserError):
            reports.parse_offsets(bad)


def test_sweep_reports_an_optimum_inside_the_swept_range(controller_path, tmp_path, capsys):
    offsets = "45,60,135"  # 90 deg not swept: the power reference run is added
    assert main(["sweep", "--offsets", offsets, "--duration", SHORT_ROAD_S, "--out", str(tmp_path), "--json",
                 "--controller", controller_path]) == 0
    report = json.loads(capsys.readouterr().out)
    for key in SWEEP_KEYS:
        assert key in report
    swept = [45.0, 60.0, 135.0]
    assert report["offsets_deg"] == swept
    assert report["optimum_offset_deg"] in swept
    assert swept[0] <= report["optimum_offset_interp_deg"] <= swept[-1]
    assert report["reference_offset_deg"] == 90.0
    assert all(v > 0 for v in report["power_avg_norm"])
    assert (tmp_path / "fig24_sweep.png").stat().st_size > 0
    assert json.loads((tmp_path / "sweep.json").read_text())["optimum_offset_deg"] == report["optimum_offset_deg"]


def test_sweep_rejects_offsets_outside_the_sl_range(controller_path, tmp_path, capsys):
    assert main(["sweep", "--offsets", "10:90:10", "--duration", SHORT_ROAD_S, "--out", str(tmp_path),
                 "--controller", controller_path]) == 2
    assert "SL range" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_parabolic_minimum():
    x = np.array([30.0, 45.0, 60.0, 75.0])
    assert reports.parabolic_minimum(x, (x - 50.0) ** 2) == pytest.approx(50.0)
    assert reports.parabolic_minimum(x, x) == 30.0  # minimum at the edge: the grid point
