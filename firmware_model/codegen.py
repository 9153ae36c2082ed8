"""Generate the flashed controller as C99 from the controller artifact (paper §3.6.2 "real
time implementation (in discrete time)", §4.1 eq. 23–24; DESIGN.md §4–§5).

One job: write the C twin of ``firmware_model.step`` for one artifact. The step's
algorithm is fixed C in ``csrc/`` (``savgs_fw.h``, ``savgs_fw.c``: conditioning, the
stacked [A B; C D] product with u = C x + D y before x is updated, the bilinear α map
lookup clamped to ≥ α_min, eq. 24, the speed and angle-range limits); what depends on the
artifact and the configuration is generated from templates:

- ``savgs_fw_config.h``: the real type of the state space (``float`` for ``float32``,
  ``double`` for ``float64``) and the state struct's room;
- ``savgs_fw_model.h`` / ``savgs_fw_model.c``: the ``savgs_fw_model_data`` constant — the
  discrete stacked matrix cast to that type, the α table and every constant of the step,
  taken from ``FirmwareController.constants()`` of the Python step built from the same
  files, written as C99 hexadecimal floating constants (exact, no decimal round trip).

Every generated file names its inputs and their sha256 (``savgs-input: PATH sha256=HEX``:
the artifact, firmware.yaml, actuator.yaml — the SL speed limit —, vehicle.yaml,
controller.yaml), so ``firmware_model.cbuild`` refuses to compile sources that are stale
against a changed input. Output is a pure function of the input files and options: no date,
no absolute path of the checkout when the inputs lie under it (paths relative to the folder
holding ``config/``, whatever the working directory), so regenerating gives the same bytes.

    python -m firmware_model.codegen --out out/firmware [--artifact out/controller.json]
        [--dtype float32|float64] [--corner rear] [--firmware F] [--actuator A] [--vehicle V]
        [--controller-config C]

Bad input (missing, corrupt or stale artifact, bad YAML): one line naming the file, exit 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from string import Template

import numpy as np

from common.atomic import write_files
from common.config import ConfigError, file_sha256
from common.paths import portable_path
from firmware_model.artifact import controller_config_hash, load_artifact
from firmware_model.step import (
    DEFAULT_ARTIFACT,
    DEFAULT_CONTROLLER_CONFIG,
    DEFAULT_FIRMWARE_PATH,
    FirmwareController,
    StepConstants,
    load_firmware_params,
)
from firmware_model.vehicle import DEFAULT_ACTUATOR_PATH, DEFAULT_VEHICLE_PATH, corner_design, load_vehicle

SOURCE_DIR = Path(__file__).resolve().with_name("csrc")
# Copied verbatim: the step's algorithm, its header and the CSV harness.
STATIC_SOURCES = ("savgs_fw.h", "savgs_fw.c", "savgs_fw_harness.c")
HARNESS_SOURCE = "savgs_fw_harness.c"
C_REAL = {"float32": "float", "float64": "double"}
STAMP_PREFIX = "savgs-input:"
EXIT_BAD_INPUT = 2
# Values per line in the generated tables (readability only).
VALUES_PER_LINE = 4


@dataclass(frozen=True)
class Input:
    """One file a generated source was made from."""

    path: str      # as recorded: common.paths.portable_path (relative to the folder holding config/)
    sha256: str


def input_of(path: str | Path) -> Input:
    """The stamp of ``path``: its bytes' sha256 and a location that depends on neither the checkout
    nor the working directory (``common.paths.portable_path``)."""
    try:
        return Input(portable_path(path), file_sha256(Path(path)))
    except OSError as exc:
        raise ConfigError(str(path), "", f"cannot read: {exc.strerror}") from None


def stamp_lines(inputs: Iterable[Input], prefix: str = " * ") -> str:
    """Comment lines naming each input and its sha256 (parsed by firmware_model.cbuild)."""
    return "".join(f"{prefix}{STAMP_PREFIX} {i.path} sha256={i.sha256}\n" for i in inputs)


def c_double(value: float) -> str:
    """An exact C99 constant for a finite double."""
    if not math.isfinite(value):
        raise ValueError(f"non-finite constant {value!r} cannot be flashed")
    return float(value).hex()


def c_real(value: float, dtype: str) -> str:
    """An exact C99 constant of the state-space type (``f`` suffix for float)."""
    if dtype == "float32":
        return c_double(float(np.float32(value))) + "f"
    return c_double(value)


def _table(values: Iterable[str]) -> str:
    items = list(values)
    rows = [", ".join(items[k:k + VALUES_PER_LINE]) for k in range(0, len(items), VALUES_PER_LINE)]
    return ",\n".join("    " + r for r in rows)


def _template(name: str) -> Template:
    return Template((SOURCE_DIR / name).read_text())


def config_header(dtype: str, max_states: int, inputs: Iterable[Input] = ()) -> str:
    """``savgs_fw_config.h``: the state-space real type and the state struct's room."""
    if dtype not in C_REAL:
        raise ValueError(f"dtype: must be one of {', '.join(C_REAL)}, got {dtype!r}")
    return _template("savgs_fw_config.h.in").substitute(
        stamps=stamp_lines(inputs), real=C_REAL[dtype], dtype=dtype,
        real_is_double=int(dtype == "float64"), max_states=max_states)


def model_sources(constants: StepConstants, dtype: str, *, rate_hz: float, corner: str, config_sha256: str,
                  artifact_sha256: str, inputs: Iterable[Input]) -> dict[str, str]:
    """``savgs_fw_model.h`` and ``savgs_fw_model.c`` for one controller."""
    inputs = tuple(inputs)
    k = constants
    amap = k.alpha_map
    n_travel, n_theta = amap.alpha_m_per_rad.shape
    travel0, per_travel, theta0, per_theta = amap._grid   # exactly what AlphaMap.lookup computes with
    common = {"stamps": stamp_lines(inputs), "rate_hz": repr(float(rate_hz)), "corner": corner,
              "real_is_double": int(dtype == "float64")}
    header = _template("savgs_fw_model.h.in").substitute(common, artifact_sha256=artifact_sha256,
                                                         config_sha256=config_sha256)
    source = _template("savgs_fw_model.c.in").substitute(
        common, n_states=k.n_states, n_stacked=k.stacked.size,
        stacked=_table(c_real(float(v), dtype) for v in k.stacked.ravel()),
        n_alpha=amap.alpha_m_per_rad.size, alpha=_table(c_double(float(v)) for v in amap.alpha_m_per_rad.ravel()),
        deriv_a=c_double(k.deriv_a), deriv_b_per_s=c_double(k.deriv_b_per_s),
        error_scale_m_per_rad=c_double(k.error_scale_m_per_rad), alpha_min_m_per_rad=c_double(k.alpha_min_m_per_rad),
        speed_max_rad_s=c_double(k.speed_max_rad_s), theta_sl_min0_rad=c_double(k.theta_sl_min0_rad),
        angle_lo_rad=c_double(k.angle_lo_rad), angle_hi_rad=c_double(k.angle_hi_rad),
        alpha_n_travel=n_travel, alpha_n_theta=n_theta, alpha_travel0_m=c_double(travel0),
        alpha_per_travel_1_m=c_double(per_travel), alpha_theta0_rad=c_double(theta0),
        alpha_per_theta_1_rad=c_double(per_theta))
    return {"savgs_fw_model.h": header, "savgs_fw_model.c": source}


def static_sources() -> dict[str, str]:
    """The artifact-independent step, header and harness, as shipped in ``csrc/``."""
    return {name: (SOURCE_DIR / name).read_text() for name in STATIC_SOURCES}


def generate(artifact: str | Path = DEFAULT_ARTIFACT, *, dtype: str | None = None, corner: str = "rear",
             firmware: str | Path = DEFAULT_FIRMWARE_PATH, actuator: str | Path = DEFAULT_ACTUATOR_PATH,
             vehicle: str | Path = DEFAULT_VEHICLE_PATH,
             controller_config: str | Path = DEFAULT_CONTROLLER_CONFIG) -> dict[str, str]:
    """Every C source of the flashed controller, by file name. ``dtype`` None: firmware.yaml's.

    The artifact is refused (``ConfigError`` naming it) if corrupt or stale against the
    controller and vehicle YAML, exactly as the daemon refuses it."""
    art = load_artifact(artifact, controller_config_hash(controller_config, vehicle, corner))
    params = load_firmware_params(firmware, actuator)
    if dtype is not None:
        params = dataclasses.replace(params, dtype=dtype)
    ctrl = FirmwareController(art, corner_design(load_vehicle(vehicle), corner), params)
    inputs = (input_of(artifact), input_of(firmware), input_of(actuator), input_of(vehicle),
              input_of(controller_config))
    files = static_sources()
    files["savgs_fw_config.h"] = config_header(params.dtype, ctrl.constants().n_states, inputs)
    files.update(model_sources(ctrl.constants(), params.dtype, rate_hz=art.rate_hz, corner=corner,
                               config_sha256=art.config_sha256, artifact_sha256=inputs[0].sha256,
                               inputs=inputs))
    return files


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m firmware_model.codegen", description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="directory for the C sources (e.g. out/firmware)")
    ap.add_argument("--artifact", default=DEFAULT_ARTIFACT)
    ap.add_argument("--dtype", choices=sorted(C_REAL), default=None, help="state-space precision (default: "
                    "firmware.yaml's dtype)")
    ap.add_argument("--corner", default="rear")
    ap.add_argument("--firmware", default=str(DEFAULT_FIRMWARE_PATH))
    ap.add_argument("--actuator", default=str(DEFAULT_ACTUATOR_PATH))
    ap.add_argument("--vehicle", default=str(DEFAULT_VEHICLE_PATH))
    ap.add_argument("--controller-config", default=str(DEFAULT_CONTROLLER_CONFIG))
    args = ap.parse_args(argv)
    try:
        files = generate(args.artifact, dtype=args.dtype, corner=args.corner, firmware=args.firmware,
                         actuator=args.actuator, vehicle=args.vehicle, controller_config=args.controller_config)
        paths = write_files(args.out, files)
    except (ConfigError, ValueError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"wrote {len(paths)} controller sources to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
