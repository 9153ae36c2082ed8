"""The generated C controller (firmware_model.codegen, csrc/, c_law, cbuild) against the
Python step (§4.1, eq. 23–24): same commands, reproducible sources, stale builds refused."""

from __future__ import annotations

import copy
import csv
import dataclasses
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.atomic import write_files
from common.config import ConfigError, file_sha256
from daemon.main import load_daemon_config, load_network, make_control_laws
from dbc import ccodec, csource
from dbc.logs import read_meta
from firmware_model import c_law, cbuild, codegen
from firmware_model.artifact import write_artifact
from firmware_model.step import ControlInputs, FirmwareController
from savgs.replay import ReplaySetup, lockstep, read_log
from tests.conftest import CONFIG, REPO

WIRE_STEP_RAD_S = 0.001          # SlSpeedCmd_radps resolution (dbc/savgs.dbc)
DOUBLE_TOL_RAD_S = 1e-9          # float64 twins differ only in the summation order of the product
PERIOD_S = 1e-3
DATA = Path(__file__).resolve().parent / "data"
HARNESS_COLUMNS = ("reset", "sprung_acc_m_s2", "unsprung_acc_m_s2", "deflection_m", "sl_angle_rad", "exo_angle_rad")
DTYPES = ("float32", "float64")


@pytest.fixture(scope="module")
def ext_dir(tmp_path_factory):
    """Both precisions of the step extension, built from the current sources."""
    d = tmp_path_factory.mktemp("c_law_ext")
    for dtype in DTYPES:
        c_law.build_extension(dtype, d)
    return d


def _python_law(artifact, rear, firmware_params, dtype: str) -> FirmwareController:
    return FirmwareController(artifact, rear, dataclasses.replace(firmware_params, dtype=dtype))


def _c_law(artifact, rear, firmware_params, dtype: str, ext_dir) -> c_law.CFirmwareController:
    return c_law.CFirmwareController(_python_law(artifact, rear, firmware_params, dtype),
                                     c_law.load_extension(dtype, ext_dir))


def _drive_inputs(n: int, seed: int) -> list[ControlInputs]:
    """A plausible 1 kHz drive: wheel hop, body motion, LVDT travel and the SL near 90 deg."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * PERIOD_S
    sprung = 1.5 * np.sin(2 * np.pi * 1.3 * t) + rng.normal(0, 0.2, n)
    unsprung = 15.0 * np.sin(2 * np.pi * 11.0 * t) + rng.normal(0, 2.0, n)
    travel = 0.02 * np.sin(2 * np.pi * 1.7 * t) + rng.normal(0, 2e-5, n)
    angle = math.radians(90.0) + 0.4 * np.sin(2 * np.pi * 0.5 * t)
    return [ControlInputs(float(a), float(b), float(c), float(d))
            for a, b, c, d in zip(sprung, unsprung, travel, angle, strict=True)]


# ------------------------------------------------------------------ generated sources


def _generate(out: Path, artifact_path: Path, dtype: str) -> Path:
    write_files(out, codegen.generate(artifact_path, dtype=dtype))
    write_files(out, csource.generate())
    return out


def test_sources_are_reproducible_and_carry_their_inputs_sha(tmp_path, artifact_path, monkeypatch):
    a = _generate(tmp_path / "a", artifact_path, "float32")
    b = _generate(tmp_path / "b", artifact_path, "float32")
    names = sorted(p.name for p in a.iterdir())
    assert names == sorted(p.name for p in b.iterdir())
    for name in names:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    art_sha = file_sha256(artifact_path)
    dbc_sha = file_sha256(REPO / "dbc" / "savgs.dbc")
    assert art_sha in (a / "savgs_fw_model.c").read_text()
    assert f'SAVGS_FW_ARTIFACT_SHA256 "{art_sha}"' in (a / "savgs_fw_model.h").read_text()
    for name in ("savgs_dbc.c", "savgs_dbc.h", "savgs_codec.c", "savgs_e2e.c"):
        assert dbc_sha in (a / name).read_text(), name
    # ... from another working directory too: the stamps name the inputs relative to the project
    # (common.paths.portable_path), so the compiled codec is not stale when run outside the checkout
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    d = _generate(tmp_path / "d", artifact_path, "float32")
    for name in names:
        assert (d / name).read_bytes() == (a / name).read_bytes(), name
    ccodec.load_extension()                  # DbcError if stale from here
    c_law.load_extension("float64")
    monkeypatch.chdir(REPO)
    # another precision is another firmware
    c = _generate(tmp_path / "c", artifact_path, "float64")
    assert (c / "savgs_fw_model.c").read_bytes() != (a / "savgs_fw_model.c").read_bytes()


def test_strict_build_and_stale_artifact_refused_naming_the_file(tmp_path, artifact, artifact_path):
    art = tmp_path / "controller.json"
    shutil.copy(artifact_path, art)
    out = _generate(tmp_path / "fw", art, "float32")
    lib, harness = cbuild.build(out)          # -std=c99 -Wall -Wextra -Werror -pedantic -O2
    assert lib.is_file() and os.access(harness, os.X_OK)
    # the controller is re-synthesised (another gamma recorded): the sources are now stale
    write_artifact(art, dataclasses.replace(artifact, gamma=artifact.gamma * 1.01))
    with pytest.raises(ConfigError) as err:
        cbuild.build(out)
    assert str(out / "savgs_fw_config.h") in str(err.value) and "controller.json" in str(err.value)
    assert "stale" in str(err.value)
    proc = subprocess.run([sys.executable, "-m", "firmware_model.cbuild", str(out)], capture_output=True, text=True,
                          cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, check=False)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "controller.json" in proc.stderr and "Traceback" not in proc.stderr


def test_stale_dbc_refused_naming_the_file(tmp_path):
    dbc = tmp_path / "savgs.dbc"
    shutil.copy(REPO / "dbc" / "savgs.dbc", dbc)
    out = tmp_path / "fw"
    write_files(out, csource.generate(dbc))
    assert cbuild.check_stamps(out) == 6
    dbc.write_text(dbc.read_text().replace("SAVGS HIL wire contract", "SAVGS HIL wire contract (edited)"))
    with pytest.raises(ConfigError, match=r"savgs_codec\.c: .*savgs\.dbc: stale generated source"):
        cbuild.check_stamps(out)


def test_codegen_refuses_a_corrupt_artifact_in_one_line(tmp_path):
    bad = tmp_path / "controller.json"
    bad.write_text("{not json")
    proc = subprocess.run([sys.executable, "-m", "firmware_model.codegen", "--out", str(tmp_path / "fw"),
                           "--artifact", str(bad)], capture_output=True, text=True, cwd=REPO,
                          env={**os.environ, "PYTHONPATH": str(REPO)}, check=False)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and str(bad) in proc.stderr
    assert not (tmp_path / "fw").exists()


# ------------------------------------------------------------------ C harness


def _write_inputs(path: Path, inputs: list[ControlInputs], exo: list[float], resets: set[int]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(HARNESS_COLUMNS)
        for k, (i, e) in enumerate(zip(inputs, exo, strict=True)):
            w.writerow([int(k in resets), repr(i.sprung_acc_m_s2), repr(i.unsprung_acc_m_s2), repr(i.deflection_m),
                        repr(i.sl_angle_rad), repr(e)])


def _python_outputs(law, inputs, exo, resets):
    out = []
    for k, (i, e) in enumerate(zip(inputs, exo, strict=True)):
        if k in resets:
            law.reset(i, e)
        out.append(law.step_detail(i, e))
    return out


@pytest.mark.parametrize("dtype", DTYPES)
def test_harness_reproduces_the_python_step_from_a_csv(tmp_path, artifact, artifact_path, rear, firmware_params,
                                                        ext_dir, dtype):
    out = _generate(tmp_path / "fw", artifact_path, dtype)
    _, harness = cbuild.build(out)
    n = 3000
    inputs = _drive_inputs(n, seed=3)
    exo = [math.radians(90.0 if k < n // 2 else 120.0) for k in range(n)]   # a step in the exogenous angle
    resets = {0, 2000}
    _write_inputs(tmp_path / "in.csv", inputs, exo, resets)
    subprocess.run([str(harness), str(tmp_path / "in.csv"), str(tmp_path / "out.csv")], check=True)
    with (tmp_path / "out.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == n
    c_cmd = np.array([float(r["sl_speed_cmd_rad_s"]) for r in rows])
    expected = _python_outputs(_python_law(artifact, rear, firmware_params, dtype), inputs, exo, resets)
    py_cmd = np.array([o.sl_speed_cmd_rad_s for o in expected])
    tol = DOUBLE_TOL_RAD_S if dtype == "float64" else WIRE_STEP_RAD_S
    assert np.max(np.abs(c_cmd - py_cmd)) <= tol
    assert np.ptp(py_cmd) > 1.0                     # the run exercised the controller
    assert [float(r["alpha_m_per_rad"]) for r in rows] == [o.alpha_m_per_rad for o in expected]
    assert [r["clamped"] == "1" for r in rows] == [o.clamped for o in expected]
    # the generated data and the extension's run-time model are the same controller, bit for bit
    law = _c_law(artifact, rear, firmware_params, dtype, ext_dir)
    ext_cmd = [o.sl_speed_cmd_rad_s for o in _python_outputs(law, inputs, exo, resets)]
    assert c_cmd.tolist() == ext_cmd


def test_harness_bad_line_exit_2_no_output(tmp_path, artifact_path):
    out = _generate(tmp_path / "fw", artifact_path, "float32")
    _, harness = cbuild.build(out)
    (tmp_path / "in.csv").write_text(",".join(HARNESS_COLUMNS) + "\n0,1,2,3,4,5\n0,1,x,3,4,5\n")
    proc = subprocess.run([str(harness), str(tmp_path / "in.csv"), str(tmp_path / "out.csv")], capture_output=True,
                          text=True, check=False)
    assert proc.returncode == 2 and "line 3" in proc.stderr and str(tmp_path / "in.csv") in proc.stderr
    assert not (tmp_path / "out.csv").exists()


# ------------------------------------------------------------------ cffi law against the Python step

_accel = st.floats(-50.0, 50.0, allow_nan=False)          # BODY_ACC range
_wheel = st.floats(-500.0, 500.0, allow_nan=False)        # WHEEL_NODE ranges
_travel = st.floats(-0.15, 0.15, allow_nan=False)
_angle = st.floats(0.0, 2 * math.pi, allow_nan=False, exclude_max=True)
_cycle = st.tuples(_accel, _wheel, _travel, _angle)


@pytest.mark.parametrize("dtype", DTYPES)
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cycles=st.lists(_cycle, min_size=1, max_size=300), exo=st.floats(0.0, math.pi), data=st.data())
def test_c_and_python_commands_agree_within_one_wire_step(artifact, rear, firmware_params, ext_dir, dtype, cycles,
                                                          exo, data):
    py = _python_law(artifact, rear, firmware_params, dtype)
    c = _c_law(artifact, rear, firmware_params, dtype, ext_dir)
    first = ControlInputs(*cycles[0])
    py.reset(first, exo)
    c.reset(first, exo)
    for k, cyc in enumerate(cycles):
        inputs = ControlInputs(*cyc)
        if k and data.draw(st.integers(0, 99), label="reset") == 0:   # resets now and then (SAFE -> ACTIVE)
            py.reset(inputs, exo)
            c.reset(inputs, exo)
        a, b = py.step_detail(inputs, exo), c.step_detail(inputs, exo)
        assert abs(a.sl_speed_cmd_rad_s - b.sl_speed_cmd_rad_s) <= WIRE_STEP_RAD_S
        assert a.alpha_m_per_rad == b.alpha_m_per_rad
        if dtype == "float64":
            assert abs(a.sl_speed_cmd_rad_s - b.sl_speed_cmd_rad_s) <= DOUBLE_TOL_RAD_S


def test_c_law_on_a_long_drive_and_its_copy(artifact, rear, firmware_params, ext_dir):
    """60 s of driving (float64, the configured precision): within 1e-9 rad/s throughout;
    a deep copy (replay checkpoints) continues exactly and independently."""
    py = _python_law(artifact, rear, firmware_params, "float64")
    c = _c_law(artifact, rear, firmware_params, "float64", ext_dir)
    inputs = _drive_inputs(60_000, seed=11)
    exo = math.radians(90.0)
    py.reset(inputs[0], exo)
    c.reset(inputs[0], exo)
    worst = max(abs(py.step(i, exo) - c.step(i, exo)) for i in inputs[:30_000])
    snapshot = copy.deepcopy(c)
    tail = inputs[30_000:]
    original = [c.step(i, exo) for i in tail]
    worst = max(worst, max(abs(py.step(i, exo) - o) for i, o in zip(tail, original, strict=True)))
    assert worst <= DOUBLE_TOL_RAD_S
    assert [snapshot.step(i, exo) for i in tail] == original


def test_reference_log_replays_with_zero_mismatches_on_the_c_law(artifact, rear, firmware_params, ext_dir):
    """tests/data/bump_sil.log, recorded with the Python step, replayed through EcuCore with the C step."""
    from dbc.codec import load_codec

    log_path = DATA / "bump_sil.log"
    meta, codec = read_meta(log_path), load_codec()
    cfg = load_daemon_config(CONFIG / "daemon.yaml")
    setup = ReplaySetup(cfg.ecu, cfg.rate_hz, cfg.max_frames_per_cycle, exo_angle_deg=meta["exo_angle_deg"],
                        cycle_latency_s=meta.get("cycle_latency_s", 0.0))
    result = lockstep(read_log(log_path, codec), codec, setup,
                      lambda: _c_law(artifact, rear, firmware_params, firmware_params.dtype, ext_dir))
    assert result.commands_compared > 3900
    assert result.mismatches == 0


# ------------------------------------------------------------------ loading through the daemon's config


def _laws(cfg, factory: str, **args):
    cfg = dataclasses.replace(cfg, control_law=dataclasses.replace(cfg.control_law, factory=factory, args=args))
    return make_control_laws(cfg, load_network(cfg)[1])


def test_daemon_loads_the_c_law_through_its_factory(artifact_path, ext_dir):
    cfg = load_daemon_config(CONFIG / "daemon.yaml")
    laws = _laws(cfg, "firmware_model.c_law:load_c_control_law", artifact=str(artifact_path),
                 extension_dir=str(ext_dir))
    references = _laws(cfg, "firmware_model.step:load_control_law", artifact=str(artifact_path))
    assert laws.keys() == references.keys() and laws
    exo = math.radians(100.0)
    inputs = _drive_inputs(200, seed=5)
    for corner, law in laws.items():
        assert isinstance(law, c_law.CFirmwareController) and law.rate_hz == cfg.rate_hz
        reference = references[corner]
        assert law.max_speed_rad_s == reference.max_speed_rad_s
        law.reset(inputs[0], exo)
        reference.reset(inputs[0], exo)
        cmds = [(law.step(i, exo), reference.step(i, exo)) for i in inputs]
        assert max(abs(a - b) for a, b in cmds) <= DOUBLE_TOL_RAD_S and max(abs(b) for _, b in cmds) > 0.1
    with pytest.raises(ConfigError, match="C firmware extension not built"):
        _laws(cfg, "firmware_model.c_law:load_c_control_law", artifact=str(artifact_path),
              extension_dir=str(artifact_path.parent))


def test_missing_compiler_and_stale_extension_are_clear_errors(tmp_path, ext_dir, monkeypatch):
    empty = tmp_path / "no_ext"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))   # no gcc anywhere
    monkeypatch.delenv("CC", raising=False)
    with pytest.raises(cbuild.BuildError, match="no C compiler"):
        c_law.build_extension("float64", tmp_path / "ext")
    with pytest.raises(ConfigError, match=r"not built; no C compiler: 'gcc' not found"):
        c_law.load_extension("float64", empty)
    monkeypatch.undo()
    # the step's sources change after the build: the built extension is refused, naming it
    changed = tmp_path / "csrc"
    shutil.copytree(codegen.SOURCE_DIR, changed)
    (changed / "savgs_fw.c").write_text((changed / "savgs_fw.c").read_text() + "/* edited */\n")
    monkeypatch.setattr(c_law, "SOURCE_DIR", changed)
    with pytest.raises(ConfigError, match=r"_savgs_fw_f64.*stale C firmware extension"):
        c_law.load_extension("float64", ext_dir)
