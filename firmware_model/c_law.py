"""The generated C controller step as the daemon's control law, through cffi (API mode)
(paper §4.1, eq. 23–24; DESIGN.md §4–§5).

One job: build and load the compiled step (``csrc/savgs_fw.c``, the same C that
``firmware_model.codegen`` flashes) and wrap it in the daemon's ``ControlLaw`` interface
(``reset(inputs, exo)`` / ``step(inputs, exo) -> rad/s``, plus ``step_detail``, ``alpha``,
``rate_hz``, ``max_speed_rad_s`` as ``firmware_model.step.FirmwareController`` has them).

The extension holds the algorithm, not the data: one module per precision
(``_savgs_fw_f32``: float state space, ``_savgs_fw_f64``: double), built once by the
install step (``make venv``: ``python -m firmware_model.c_law build``). At load the model
struct is filled from ``FirmwareController.constants()`` of the Python step built from the
same files, so the C law and the Python reference share every constant, and the same
values the generator writes into ``savgs_fw_model.c`` (tests hold the harness built from
those sources bit-equal to this extension). The precision follows ``dtype`` in
firmware.yaml, like the Python step's.

Each extension carries the sha256 of the C it was compiled from; loading one built from
other sources, or one that was never built, is a ``ConfigError`` naming the file and the
command that rebuilds it (and saying so when the machine has no C compiler).

    python -m firmware_model.c_law build [--dir DIR]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib.machinery
import importlib.util
import shutil
import sys
import tempfile
from pathlib import Path
from types import ModuleType
from typing import Any

from common.ccompiler import BuildError, check_python_headers, find_compiler
from common.config import ConfigError
from firmware_model.codegen import C_REAL, SOURCE_DIR, config_header
from firmware_model.step import (
    DEFAULT_CONTROLLER_CONFIG,
    DEFAULT_FIRMWARE_PATH,
    ControlInputs,
    FirmwareController,
    StepOutput,
    load_control_law,
    load_firmware_params,
)
from firmware_model.vehicle import DEFAULT_ACTUATOR_PATH, DEFAULT_VEHICLE_PATH

DEFAULT_EXTENSION_DIR = Path(__file__).resolve().parent
MODULE_NAMES = {"float32": "_savgs_fw_f32", "float64": "_savgs_fw_f64"}
# Room in the run-time state struct: the paper's controller has 12 states (DESIGN §4).
MAX_STATES = 64
COMPILED_SOURCES = ("savgs_fw.h", "savgs_fw.c", "savgs_fw_config.h.in")
# The flashed build's standard and optimisation (same arithmetic, no fast-math); the warning flags
# stay with firmware_model.cbuild, which compiles the same savgs_fw.c strictly: cffi's own wrapper
# code is not -pedantic clean.
EXT_FLAGS = ("-std=c99", "-O2")
REBUILD = "python -m firmware_model.c_law build (make venv does it)"
# The firmware builds: the Python step (the reference) and this compiled twin of it.
FIRMWARES = ("python", "c")

_CDEF = """
typedef %(real)s savgs_fw_real;
typedef struct {
    int n_states;
    const savgs_fw_real *stacked;
    double deriv_a;
    double deriv_b_per_s;
    double error_scale_m_per_rad;
    double alpha_min_m_per_rad;
    double speed_max_rad_s;
    double theta_sl_min0_rad;
    double angle_lo_rad;
    double angle_hi_rad;
    int alpha_n_travel;
    int alpha_n_theta;
    const double *alpha_m_per_rad;
    double alpha_travel0_m;
    double alpha_per_travel_1_m;
    double alpha_theta0_rad;
    double alpha_per_theta_1_rad;
} savgs_fw_model;
typedef struct { const savgs_fw_model *model; double last_deflection_m; double deflection_rate_m_s; ...; }
    savgs_fw_state;
typedef struct { double sl_speed_cmd_rad_s; double zlin_speed_cmd_m_s; double alpha_m_per_rad; int clamped; }
    savgs_fw_output;
int savgs_fw_init(savgs_fw_state *state, const savgs_fw_model *model);
void savgs_fw_reset(savgs_fw_state *state, double deflection_m);
double savgs_fw_alpha(const savgs_fw_model *model, double deflection_m, double sl_angle_rad);
double savgs_fw_step(savgs_fw_state *state, double sprung_acc_m_s2, double unsprung_acc_m_s2,
                     double deflection_m, double sl_angle_rad, double exo_angle_rad, savgs_fw_output *out);
const char *savgs_fw_ext_source_sha256(void);
"""


def source_sha256(dtype: str) -> str:
    """Hash of everything an extension of this precision is compiled from."""
    h = hashlib.sha256()
    for name in COMPILED_SOURCES:
        h.update((SOURCE_DIR / name).read_bytes())
    h.update(f"{dtype}:{MAX_STATES}:{' '.join(EXT_FLAGS)}:{_CDEF}".encode())
    return h.hexdigest()


def build_extension(dtype: str, out_dir: str | Path = DEFAULT_EXTENSION_DIR) -> Path:
    """Compile the step for ``dtype`` into ``out_dir``; returns the extension's path.
    ``BuildError`` if there is no compiler, no Python headers, or the compile fails."""
    import cffi  # build-time only

    if dtype not in MODULE_NAMES:
        raise ValueError(f"dtype: must be one of {', '.join(MODULE_NAMES)}, got {dtype!r}")
    find_compiler()
    check_python_headers()
    name = MODULE_NAMES[dtype]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=f".{name}.", dir=out) as tmp:
        (Path(tmp) / "savgs_fw_config.h").write_text(config_header(dtype, MAX_STATES))
        ffi = cffi.FFI()
        ffi.cdef(_CDEF % {"real": C_REAL[dtype]})
        preamble = ('#include "savgs_fw.h"\n'
                    f'static const char *savgs_fw_ext_source_sha256(void) {{ return "{source_sha256(dtype)}"; }}\n')
        ffi.set_source(name, preamble, sources=[str(SOURCE_DIR / "savgs_fw.c")], include_dirs=[tmp, str(SOURCE_DIR)],
                       extra_compile_args=[*EXT_FLAGS], libraries=["m"])
        try:
            built = Path(ffi.compile(tmpdir=tmp))
        except Exception as exc:   # setuptools' CompileError/LinkError and friends
            raise BuildError(f"{SOURCE_DIR / 'savgs_fw.c'}: cffi build failed: {exc}") from None
        target = out / built.name
        shutil.move(str(built), target)   # same directory: an atomic rename
    return target


def _extension_path(dtype: str, ext_dir: Path) -> Path | None:
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    path = ext_dir / (MODULE_NAMES[dtype] + suffix)
    return path if path.is_file() else None


def load_extension(dtype: str, ext_dir: str | Path = DEFAULT_EXTENSION_DIR) -> ModuleType:
    """The compiled step for ``dtype``; ``ConfigError`` naming the file if missing or stale."""
    directory = Path(ext_dir)
    path = _extension_path(dtype, directory)
    expected = directory / (MODULE_NAMES[dtype] + importlib.machinery.EXTENSION_SUFFIXES[0])
    if path is None:
        try:
            find_compiler()
            how = f"build it: {REBUILD}"
        except BuildError as exc:
            how = f"{exc}"
        raise ConfigError(str(expected), "", f"C firmware extension not built; {how}")
    spec = importlib.util.spec_from_file_location(MODULE_NAMES[dtype], path)
    if spec is None or spec.loader is None:
        raise ConfigError(str(path), "", "cannot load the C firmware extension")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    built_from = module.ffi.string(module.lib.savgs_fw_ext_source_sha256()).decode()
    if built_from != source_sha256(dtype):
        raise ConfigError(str(path), "source_sha256", f"stale C firmware extension: built from sources "
                          f"{built_from[:12]}…, the sources are now {source_sha256(dtype)[:12]}…; rebuild: {REBUILD}")
    return module


@dataclasses.dataclass(frozen=True)
class NativeStep:
    """The C ABI of one compiled controller, for a caller that is itself compiled
    (``savgs.compiled_mil``): function and state addresses, valid while the controller lives."""

    step_address: int       # double savgs_fw_step(state *, 5 x double, savgs_fw_output *)
    reset_address: int      # void savgs_fw_reset(state *, double)
    state_address: int      # this controller's savgs_fw_state
    output_size_bytes: int  # sizeof(savgs_fw_output)
    clamped_offset_bytes: int  # offsetof(savgs_fw_output, clamped), an int


class CFirmwareController:
    """The compiled step with ``FirmwareController``'s interface (module docstring)."""

    def __init__(self, reference: FirmwareController, extension: ModuleType | None = None) -> None:
        """The compiled twin of ``reference`` (same constants, same precision), in its reset state."""
        k = reference.constants()
        dtype = k.stacked.dtype.name   # "float32" or "float64", as FirmwareParams.dtype
        ext = extension if extension is not None else load_extension(dtype)
        if ext.ffi.sizeof("savgs_fw_real") != k.stacked.dtype.itemsize:
            raise ValueError(f"extension {ext.__name__} is not the {dtype} step")
        ffi, lib = ext.ffi, ext.lib
        amap = k.alpha_map
        travel0, per_travel, theta0, per_theta = amap._grid   # what AlphaMap.lookup computes with
        self._ffi, self._lib = ffi, lib
        self._rate_hz = reference.rate_hz
        self._speed_max = reference.max_speed_rad_s
        self._stacked = ffi.new("savgs_fw_real[]", k.stacked.ravel().tolist())
        self._table = ffi.new("double[]", amap.alpha_m_per_rad.ravel().tolist())
        model = ffi.new("savgs_fw_model *")
        model.n_states = k.n_states
        model.stacked = self._stacked
        model.deriv_a, model.deriv_b_per_s = k.deriv_a, k.deriv_b_per_s
        model.error_scale_m_per_rad, model.alpha_min_m_per_rad = k.error_scale_m_per_rad, k.alpha_min_m_per_rad
        model.speed_max_rad_s, model.theta_sl_min0_rad = k.speed_max_rad_s, k.theta_sl_min0_rad
        model.angle_lo_rad, model.angle_hi_rad = k.angle_lo_rad, k.angle_hi_rad
        model.alpha_n_travel, model.alpha_n_theta = amap.alpha_m_per_rad.shape
        model.alpha_m_per_rad = self._table
        model.alpha_travel0_m, model.alpha_per_travel_1_m = travel0, per_travel
        model.alpha_theta0_rad, model.alpha_per_theta_1_rad = theta0, per_theta
        self._model = model
        self._state = ffi.new("savgs_fw_state *")
        if lib.savgs_fw_init(self._state, model) != 0:
            raise ValueError(f"controller order {k.n_states} exceeds the C step's room ({MAX_STATES} states)")
        self._detail = ffi.new("savgs_fw_output *")
        self._bind()

    def _bind(self) -> None:
        self._step = self._lib.savgs_fw_step
        self._null = self._ffi.NULL

    @property
    def rate_hz(self) -> float:
        return self._rate_hz

    @property
    def max_speed_rad_s(self) -> float:
        return self._speed_max

    def reset(self, inputs: ControlInputs, exo_angle_rad: float) -> None:
        """Zero the controller state and prime the differentiator with the current reading."""
        self._lib.savgs_fw_reset(self._state, inputs.deflection_m)

    def alpha(self, deflection_m: float, sl_angle_rad: float) -> float:
        """α (eq. 5) from measured travel and encoder angle, clamped at alpha_min (§4.1)."""
        return self._lib.savgs_fw_alpha(self._model, deflection_m, sl_angle_rad)

    def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float:
        """SL speed command for this cycle, rad/s, within the actuator's limits."""
        return self._step(self._state, inputs[0], inputs[1], inputs[2], inputs[3], exo_angle_rad, self._null)

    def step_detail(self, inputs: ControlInputs, exo_angle_rad: float) -> StepOutput:
        d = self._detail
        self._step(self._state, inputs[0], inputs[1], inputs[2], inputs[3], exo_angle_rad, d)
        return StepOutput(d.sl_speed_cmd_rad_s, d.zlin_speed_cmd_m_s, d.alpha_m_per_rad, bool(d.clamped))

    def native(self) -> NativeStep:
        """This controller's step as C addresses (``NativeStep``)."""
        ffi, lib = self._ffi, self._lib

        def address(cdata: Any) -> int:
            return int(ffi.cast("uintptr_t", cdata))

        return NativeStep(address(ffi.addressof(lib, "savgs_fw_step")), address(ffi.addressof(lib, "savgs_fw_reset")),
                          address(self._state), ffi.sizeof("savgs_fw_output"),
                          ffi.offsetof("savgs_fw_output", "clamped"))

    def __deepcopy__(self, memo: dict[int, Any]) -> CFirmwareController:
        """A copy with its own state; the read-only model and tables are shared (replay snapshots)."""
        new = object.__new__(CFirmwareController)
        new.__dict__.update(self.__dict__)
        ffi = self._ffi
        new._state = ffi.new("savgs_fw_state *")
        ffi.memmove(new._state, self._state, ffi.sizeof("savgs_fw_state"))
        new._detail = ffi.new("savgs_fw_output *")
        new._bind()
        return new


def load_c_control_law(axle: str = "rear", artifact: str | None = None, vehicle: str = str(DEFAULT_VEHICLE_PATH),
                       firmware: str = str(DEFAULT_FIRMWARE_PATH), actuator: str = str(DEFAULT_ACTUATOR_PATH),
                       controller_config: str = str(DEFAULT_CONTROLLER_CONFIG),
                       extension_dir: str = str(DEFAULT_EXTENSION_DIR)) -> CFirmwareController:
    """``firmware_model.step:load_control_law`` with the compiled step: the same arguments,
    files and refusals (corrupt or stale artifact), plus ``ConfigError`` if the extension
    in ``extension_dir`` is missing or stale. For the daemon's config:
    ``control_law.factory: firmware_model.c_law:load_c_control_law``."""
    extension = load_extension(load_firmware_params(firmware, actuator).dtype, extension_dir)   # fail fast
    reference = load_control_law(axle, artifact, vehicle, firmware, actuator, controller_config)
    return CFirmwareController(reference, extension)


def as_firmware(controller: FirmwareController | CFirmwareController, firmware: str
                ) -> FirmwareController | CFirmwareController:
    """The step as build ``firmware`` runs it: ``controller`` itself (python), or its compiled twin
    (c; a ``CFirmwareController`` is kept as it is). ``ValueError`` for another name; the
    extension's ``ConfigError`` (missing or stale build, file named) passes through."""
    if firmware not in FIRMWARES:
        raise ValueError(f"firmware must be one of {', '.join(FIRMWARES)}, got {firmware!r}")
    if firmware == "python" or isinstance(controller, CFirmwareController):
        return controller
    return CFirmwareController(controller)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m firmware_model.c_law", description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=["build"])
    ap.add_argument("--dir", default=str(DEFAULT_EXTENSION_DIR), help="where the extensions go")
    ap.add_argument("--dtype", choices=sorted(MODULE_NAMES), action="append",
                    help="precision(s) to build (default: both)")
    args = ap.parse_args(argv)
    try:
        for dtype in args.dtype or sorted(MODULE_NAMES):
            print(f"built {build_extension(dtype, args.dir)}")
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
