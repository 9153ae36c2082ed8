"""The model-in-the-loop closed loop in one compiled call, quarter or full car (§4.1, §4.3; DESIGN §3).

One job: run what ``savgs.mil.run_savgs`` and ``savgs.full_car_mil.run_savgs`` run cycle by cycle
in Python (the plant's outputs at the sample instant, each corner's four sensor chains, each
corner's firmware step, then the plant over the cycle's RK4 steps with the commands held) as one
numba loop, when every corner runs the generated C step (``firmware_model.c_law``, ``firmware: c``).
The loop is written once for any number of corners; the two plants come in through
``CompiledPlant`` (``quarter_car_plant``, ``full_car_plant``).

Nothing here is a second model or a second controller:
- the plant is ``sim_bridge.full_car_plant``'s own compiled functions;
- the sensor chains are ``sim_bridge.sensors.chain_step``, compiled as it is, on the noise each
  ``Sensor`` draws from its own stream (``Sensor.take_noise``), so the samples are the ones
  ``Sensor.sample`` would return;
- each corner's step is the generated C that the Python loop calls through cffi, here called
  through its C ABI (``CFirmwareController.native``) on that controller's own state.
So the loop gives the Python loop's commands and outputs bit for bit (tests/test_compiled_mil.py);
it only removes the interpreter from the 1 kHz cycle (issues 11 and 15: MIL speed).

A loop is compiled once per pair of C entry points (the extension of one precision), at the
first run; the warm-up excludes that from ``wall_s`` as the plant's JIT is excluded.
"""

from __future__ import annotations

import ctypes
import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numba
import numpy as np

from common.units import TWO_PI
from firmware_model.c_law import CFirmwareController, NativeStep
from sim_bridge import full_car_plant as fc
from sim_bridge import plant
from sim_bridge.sensors import Sensor, chain_step

# ``corner_measurement``'s order: the firmware step's four inputs.
SENSOR_ORDER = ("sprung_accel", "unsprung_accel", "lvdt", "encoder")
(CH_A, CH_B, CH_LO, CH_HI, CH_SPAN, CH_SCALE) = range(6)
CHAIN_FLOATS = 6

_STEP_C = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_double,
                           ctypes.c_double, ctypes.c_double, ctypes.c_void_p)
_RESET_C = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_double)
_chain = numba.njit(cache=False)(chain_step)
_LOOPS: dict[tuple[int, int], Callable[..., None]] = {}


# The two plants behind one interface: ``outputs(x, k, args, now_c)`` fills ``now_c[corner]`` at
# step k's start, ``advance(x, k, steps, cmd, args)`` integrates with ``cmd[corner]`` held.
@numba.njit(cache=False)
def _full_car_outputs(x, k, args, now_c):
    _, h, hd, bv, jac, pv, lk, dv, _, _, now_b = args
    fc.outputs_now(x, h[2 * k], hd[2 * k], bv, jac, pv, lk, dv, now_c, now_b)


@numba.njit(cache=False)
def _full_car_advance(x, k, steps, cmd, args):
    dt_s, h, hd, bv, jac, pv, lk, dv, out_c, out_b, _ = args
    fc.rk4_run(x, k, steps, dt_s, h, hd, cmd, bv, jac, pv, lk, dv, out_c, out_b)


@numba.njit(cache=False)
def _quarter_car_outputs(x, k, args, now_c):
    _, h, hd, f, pv, lk, dv, _ = args
    plant.outputs_now(x, h[2 * k], hd[2 * k], f[2 * k], pv, lk, dv, now_c[0])


@numba.njit(cache=False)
def _quarter_car_advance(x, k, steps, cmd, args):
    dt_s, h, hd, f, pv, lk, dv, out = args
    plant.rk4_run(x, k, steps, dt_s, h, hd, f, cmd[0], pv, lk, dv, out)


@dataclasses.dataclass(frozen=True, eq=False)
class CompiledPlant:
    """A plant as the loop calls it: its two compiled functions, their arguments, and the
    per-corner output rows of the sample instant (``plant.OUT_*``)."""

    outputs: Callable[..., None]
    advance: Callable[..., None]
    args: tuple[Any, ...]
    now_c: np.ndarray      # (corners, plant.OUT_SIZE)


def full_car_plant(setup: fc.FullCarSetup, dt_s: float, height_m: np.ndarray, height_rate_m_s: np.ndarray,
                   out_c: np.ndarray, out_b: np.ndarray, now_c: np.ndarray, now_b: np.ndarray) -> CompiledPlant:
    """``sim_bridge.full_car_plant`` with its arrays (outputs written into ``out_c`` / ``out_b``)."""
    return CompiledPlant(_full_car_outputs, _full_car_advance,
                         (dt_s, height_m, height_rate_m_s, setup.bv, setup.jac, setup.pv, setup.lk, setup.dv, out_c,
                          out_b, now_b), now_c)


def quarter_car_plant(setup: plant.PlantSetup, dt_s: float, height_m: np.ndarray, height_rate_m_s: np.ndarray,
                      force_down_n: np.ndarray, out: np.ndarray) -> CompiledPlant:
    """``sim_bridge.plant`` with its arrays (outputs written into ``out``), as a one-corner vehicle."""
    return CompiledPlant(_quarter_car_outputs, _quarter_car_advance,
                         (dt_s, height_m, height_rate_m_s, force_down_n, setup.pv, setup.lk, setup.dv, out),
                         np.zeros((1, plant.OUT_SIZE)))


def _build_loop(step_address: int, reset_address: int) -> Callable[..., None]:
    step_c = _STEP_C(step_address)
    reset_c = _RESET_C(reset_address)
    n_sensors = len(SENSOR_ORDER)
    zs, zu, travel, th_sl = plant.OUT_ZS_ACC, plant.OUT_ZU_ACC, plant.OUT_TRAVEL, plant.OUT_TH_SL

    @numba.njit(cache=False)
    def loop(x, n, sub, outputs, advance, args, now_c, noise, chain_f, chain_i, filt, primed, theta_min0, exo_rad,
             states, details, clamped_word, commands, clamped):
        n_corners = now_c.shape[0]
        cmd = np.zeros(n_corners)
        meas = np.empty(n_sensors)
        truth = np.empty(n_sensors)
        row_bytes = details.shape[1] * details.itemsize
        base = details.ctypes.data
        for j in range(commands.shape[0]):
            k = j * sub
            outputs(x, k, args, now_c)
            for i in range(n_corners):
                truth[0] = now_c[i, zs]
                truth[1] = now_c[i, zu]
                truth[2] = now_c[i, travel]
                truth[3] = (now_c[i, th_sl] - theta_min0[i]) % TWO_PI
                for s in range(n_sensors):
                    c = chain_f[i, s]
                    meas[s], filt[i, s] = _chain(filt[i, s], primed[i, s], truth[s] + noise[i, s, j], c[CH_A], c[CH_B],
                                                 c[CH_LO], c[CH_HI], c[CH_SPAN], c[CH_SCALE], chain_i[i, s, 0],
                                                 chain_i[i, s, 1] != 0)
                    primed[i, s] = True
                if j == 0:
                    reset_c(states[i], meas[2])
                cmd[i] = step_c(states[i], meas[0], meas[1], meas[2], meas[3], exo_rad, base + i * row_bytes)
                if details[i, clamped_word] != 0:
                    clamped[i] += 1
            commands[j, :] = cmd
            advance(x, k, min(sub, n - k), cmd, args)

    return loop


def _compiled_loop(native: NativeStep) -> Callable[..., None]:
    """The compiled closed loop for the C step at ``native``'s entry points (built once)."""
    key = (native.step_address, native.reset_address)
    if key not in _LOOPS:
        _LOOPS[key] = _build_loop(*key)
    return _LOOPS[key]


def run_loop(natives: Sequence[NativeStep], sensors: Sequence[Mapping[str, Sensor]], vehicle: CompiledPlant,
             x: np.ndarray, n_steps: int, sub: int, exo_rad: float, theta_min0_rad: Sequence[float],
             commands: np.ndarray) -> tuple[float, list[int]]:
    """The closed loop over ``commands.shape[0]`` cycles of ``sub`` plant steps (``n_steps`` in all)
    from state ``x`` (advanced in place), each corner's commands into ``commands[:, corner]``:
    (wall time of the loop, clamped cycles per corner). Compiled before the clock starts."""
    loop = _compiled_loop(natives[0])
    bank = SensorBank(sensors, commands.shape[0])
    states = np.array([s.state_address for s in natives], dtype=np.int64)
    details = np.zeros((len(natives), -(-natives[0].output_size_bytes // 4)), dtype=np.int32)
    clamped = np.zeros(len(natives), dtype=np.int64)
    theta_min0 = np.array(theta_min0_rad, dtype=float)

    def call(cycles: np.ndarray) -> None:
        loop(x, n_steps, sub, vehicle.outputs, vehicle.advance, vehicle.args, vehicle.now_c, bank.noise, bank.chain_f,
             bank.chain_i, bank.filt, bank.primed, theta_min0, exo_rad, states, details,
             natives[0].clamped_offset_bytes // 4, cycles, clamped)

    call(commands[:0])   # compile before the clock starts (no cycle runs)
    t0 = time.perf_counter()
    call(commands)
    wall = time.perf_counter() - t0
    bank.give_back()
    return wall, clamped.tolist()


def natives(controllers: Sequence[object]) -> list[NativeStep] | None:
    """Each corner's ``NativeStep``, or None unless every corner runs the C step of one build."""
    if not all(isinstance(c, CFirmwareController) for c in controllers):
        return None
    steps = [c.native() for c in controllers]   # type: ignore[attr-defined]
    if len({(s.step_address, s.reset_address) for s in steps}) != 1:
        return None
    return steps


def loop_steps(controllers: Sequence[object], compiled: bool | None) -> list[NativeStep] | None:
    """The steps the compiled loop runs, or None for the Python loop: ``compiled`` None picks the
    compiled loop where every corner runs the C step of one build; True without that is a
    ``ValueError``."""
    steps = natives(controllers)
    if compiled is False or (compiled is None and steps is None):
        return None
    if steps is None:
        who = "the C firmware step" if len(controllers) == 1 else "every corner on the C firmware step of one build"
        raise ValueError(f"the compiled loop needs {who} (firmware: c)")
    return steps


class SensorBank:
    """The corners' sensor chains as the arrays the loop reads: constants, pre-drawn noise and
    filter state, taken from the ``Sensor`` objects and handed back to them by ``give_back``."""

    def __init__(self, sensors: Sequence[Mapping[str, Sensor]], n_samples: int) -> None:
        shape = (len(sensors), len(SENSOR_ORDER))
        self._sensors = [[corner[name] for name in SENSOR_ORDER] for corner in sensors]
        self.chain_f = np.zeros((*shape, CHAIN_FLOATS))
        self.chain_i = np.zeros((*shape, 2), dtype=np.int64)
        self.noise = np.zeros((*shape, n_samples))
        self.filt = np.zeros(shape)
        self.primed = np.zeros(shape, dtype=np.bool_)
        for i, corner in enumerate(self._sensors):
            for s, sensor in enumerate(corner):
                a, b, lo, hi, span, scale, digits, wrap = sensor.chain_constants()
                self.chain_f[i, s] = (a, b, lo, hi, span, scale)
                self.chain_i[i, s] = (digits, int(wrap))
                self.noise[i, s] = sensor.take_noise(n_samples)
                self.filt[i, s], self.primed[i, s] = sensor.filter_state()

    def give_back(self) -> None:
        """The filter states the loop ended with, back into the ``Sensor`` objects."""
        for i, corner in enumerate(self._sensors):
            for s, sensor in enumerate(corner):
                sensor.resume(self.filt[i, s], self.primed[i, s])
