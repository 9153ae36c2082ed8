"""Sensor node models: the four measured signals as the nodes put them on the wire.

One job: turn a true physical value into the value a sensor node would send, sample by
sample at the node's own rate. Signals (paper §3.3, noise levels §4.1): sprung-mass
accelerometer (σ = 0.15/3 m/s²), wheel-centre accelerometer (σ = 0.30/3 m/s²), LVDT
suspension deflection (σ = 0.001/3 m), SL encoder angle (σ = 0.01/3 rad); §4.1 takes the
datasheet figure as 3σ.

Chain per sample ``k`` (period ``T = 1 / sample_rate_hz``):

1. ``x = true + σ e[k]``, ``e`` standard normal from a seeded ``numpy.random.Generator``,
   drawn in blocks (or pre-drawn for a whole run with ``reserve``); the stream is the same
   whatever the block size.
2. First-order low-pass, 200 Hz (§4.1): ``y[k] = a y[k-1] + (1 - a) x[k]`` (DC gain 1, no
   extra sample of delay; the first sample primes the state, ``y[0] = x[0]``). ``a`` by
   ``discretisation``: ``cutoff_matched`` (default) solves ``|H(e^{jωT})| = 1/√2`` at
   ``ω = 2π f_c``: ``a = (2 − cos ωT) − sqrt((2 − cos ωT)² − 1)``; ``zoh`` maps the pole
   exactly, ``a = exp(−2π f_c T)`` (same time constant as the analogue filter, but at
   1 kHz its −3 dB point is 234 Hz). Output noise variance ``σ² (1 − a)/(1 + a)``.
3. Saturation at ``[range_min, range_max]`` (the DBC limits), or wrap into
   ``[range_min, range_max)`` for the single-turn encoder.
4. Quantisation to the wire resolution: code ``round(y / scale)`` with Python's ``round``,
   which rounds half to even exactly as ``numpy.round`` and cantools' encoder do. The value
   returned is ``code · scale`` rounded to the scale's decimal places, i.e. the double
   nearest the decimal the DBC would print (0.15, not 0.15000000000000002), so the range
   limits come back exactly as the DBC's min/max and cantools' strict range check accepts
   them; cantools encodes every returned value to the same raw code.

Accelerations are gravity-compensated: a node removes the 1 g offset it calibrated at
standstill, so callers pass kinematic acceleration. Sign conventions are the caller's (the
DBC's); the model is sign-agnostic. ``Sensor.sample`` is plain-float Python (≈1 µs); steps 2-4
are ``chain_step``, which the compiled MIL loop runs as it is.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from common.config import ConfigError, bounded, build, read_yaml

_GRID_ATOL = 1e-9  # range limits must sit on the wire grid to within this many codes
_MAX_DECIMALS = 15  # a wire scale must be a decimal with at most this many places (a double's precision)


@dataclasses.dataclass(frozen=True)
class SensorParams:
    """One sensor node: noise, rate, filter, range and wire resolution (DBC factor/min/max)."""

    unit: Literal["m/s^2", "m", "rad"]
    noise_sigma: float = bounded(ge=0.0)
    sample_rate_hz: float = bounded(gt=0.0, unit="Hz")
    phase_offset_s: float = bounded(ge=0.0, unit="s")
    cutoff_hz: float = bounded(gt=0.0, unit="Hz")
    discretisation: Literal["cutoff_matched", "zoh"]
    wire_scale: float = bounded(gt=0.0)
    range_min: float = bounded()
    range_max: float = bounded()
    out_of_range: Literal["saturate", "wrap"]
    seed: int = bounded(ge=0)
    noise_block: int = bounded(ge=1)

    def __post_init__(self) -> None:
        if self.range_min >= self.range_max:
            raise ValueError("range_min must be < range_max")
        if self.phase_offset_s >= 1.0 / self.sample_rate_hz:
            raise ValueError("phase_offset_s must be < one sample period")
        if self.cutoff_hz >= 0.5 * self.sample_rate_hz:
            raise ValueError("cutoff_hz must be below the node's Nyquist frequency")
        digits = wire_decimals(self.wire_scale)
        for name in ("range_min", "range_max") if self.out_of_range == "saturate" else ("range_min",):
            limit = getattr(self, name)
            codes = limit / self.wire_scale
            if abs(codes - round(codes)) > _GRID_ATOL * max(1.0, abs(codes)) or round(limit, digits) != limit:
                raise ValueError(f"{name} must be a whole number of wire_scale steps")

    @property
    def period_s(self) -> float:
        return 1.0 / self.sample_rate_hz


@dataclasses.dataclass(frozen=True)
class SensorsConfig:
    """The four measured signals of §3.3."""

    sprung_accel: SensorParams
    unsprung_accel: SensorParams
    lvdt: SensorParams
    encoder: SensorParams


# Which sensor model measures which input role of the wire contract (dbc/contract.py).
SENSOR_OF_ROLE = {"sprung_acc_m_s2": "sprung_accel", "unsprung_acc_m_s2": "unsprung_accel",
                  "deflection_m": "lvdt", "sl_angle_rad": "encoder"}


def load_sensors(path: str | Path, sample_rate_hz: float) -> SensorsConfig:
    """Read and validate ``config/sensors.yaml``; every node samples at ``sample_rate_hz``, the
    control rate the DBC sets (its frames' GenMsgCycleTime), which the file does not repeat."""
    source = str(path)
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(source, "", "must be a mapping")
    for name, params in data.items():
        if isinstance(params, dict):
            if "sample_rate_hz" in params:
                raise ConfigError(source, f"{name}.sample_rate_hz", "set by the DBC (the frame's GenMsgCycleTime), "
                                  "not here")
            data[name] = {**params, "sample_rate_hz": sample_rate_hz}
    return build(SensorsConfig, data, source)


def lowpass_pole(params: SensorParams) -> float:
    """Pole ``a`` of ``y[k] = a y[k-1] + (1 - a) x[k]`` for the configured discretisation."""
    omega_t = 2.0 * math.pi * params.cutoff_hz / params.sample_rate_hz
    if params.discretisation == "zoh":
        return math.exp(-omega_t)
    c = 2.0 - math.cos(omega_t)
    return c - math.sqrt(c * c - 1.0)


def lowpass_gain(params: SensorParams, frequency_hz: float) -> float:
    """Magnitude of the discrete low-pass at ``frequency_hz``."""
    a = lowpass_pole(params)
    omega_t = 2.0 * math.pi * frequency_hz / params.sample_rate_hz
    return (1.0 - a) / math.sqrt(1.0 - 2.0 * a * math.cos(omega_t) + a * a)


def wire_decimals(scale: float) -> int:
    """Decimal places of the wire scale (0.002 -> 3, 5e-6 -> 6): the grid's printed precision."""
    for ndigits in range(_MAX_DECIMALS + 1):
        if round(scale, ndigits) == scale:
            return ndigits
    raise ValueError(f"wire_scale {scale!r} is not a decimal with <= {_MAX_DECIMALS} places")


def filtered_noise_sigma(params: SensorParams) -> float:
    """Stationary standard deviation of the filtered white noise (before quantisation)."""
    a = lowpass_pole(params)
    return params.noise_sigma * math.sqrt((1.0 - a) / (1.0 + a))


def chain_step(y_prev: float, primed: bool, noisy: float, a: float, b: float, lo: float, hi: float, span: float,
               scale: float, digits: int, wrap: bool) -> tuple[float, float]:
    """Steps 2-4 of the chain for one noisy sample ``noisy`` (step 1's ``x``): (the value on the
    wire grid, the new low-pass state). Plain-float Python; ``savgs.compiled_mil`` compiles this
    same function with numba."""
    y = a * y_prev + b * noisy if primed else noisy
    if wrap:
        w = lo + (y - lo) % span
        code = round(w / scale)
        if code * scale >= hi:  # the top rounding bin is the bottom of the next turn
            code = round((code * scale - span) / scale)
        return round(code * scale, digits), y
    clipped = y
    if y > hi:
        clipped = hi
    elif y < lo:
        clipped = lo
    return round(round(clipped / scale) * scale, digits), y


class Sensor:
    """A sensor node's signal chain with state; ``sample`` once per node sample instant."""

    __slots__ = ("_a", "_b", "_digits", "_hi", "_i", "_lo", "_n", "_noise", "_primed", "_rng", "_scale",
                 "_span", "_wrap", "_y", "params")

    def __init__(self, params: SensorParams, run_seed: int | None = None) -> None:
        self.params = params
        self._a = lowpass_pole(params)
        self._b = 1.0 - self._a
        self._lo, self._hi = params.range_min, params.range_max
        self._span = params.range_max - params.range_min
        self._scale = params.wire_scale
        self._digits = wire_decimals(params.wire_scale)
        self._wrap = params.out_of_range == "wrap"
        entropy: int | Sequence[int] = params.seed if run_seed is None else (run_seed, params.seed)
        self._rng = np.random.default_rng(entropy)
        self._noise: list[float] = []
        self._i = self._n = 0
        self._y = 0.0
        self._primed = False

    def sample_time_s(self, index: int) -> float:
        """Instant of the node's sample ``index``: ``phase_offset_s + index / sample_rate_hz``."""
        return self.params.phase_offset_s + index * self.params.period_s

    def reserve(self, n_samples: int) -> None:
        """Pre-draw noise for the next ``n_samples`` samples (same stream as block refills)."""
        remaining = self._noise[self._i:self._n]
        extra = n_samples - len(remaining)
        if extra > 0:
            remaining += (self._rng.standard_normal(extra) * self.params.noise_sigma).tolist()
        self._noise, self._i, self._n = remaining, 0, len(remaining)

    def sample(self, true_value: float) -> float:
        """The value the node sends for this sample instant (physical units, on the wire grid)."""
        i = self._i
        if i >= self._n:
            self.reserve(self.params.noise_block)
            i = 0
        self._i = i + 1
        value, self._y = chain_step(self._y, self._primed, true_value + self._noise[i], self._a, self._b, self._lo,
                                    self._hi, self._span, self._scale, self._digits, self._wrap)
        self._primed = True
        return value

    def chain_constants(self) -> tuple[float, float, float, float, float, float, int, bool]:
        """``chain_step``'s constants of this node: (a, b, range_min, range_max, span, wire_scale,
        decimals, wrap), for a compiled loop that runs the same chain (``savgs.compiled_mil``)."""
        return self._a, self._b, self._lo, self._hi, self._span, self._scale, self._digits, self._wrap

    def take_noise(self, n_samples: int) -> np.ndarray:
        """The noise terms σ e[k] of the next ``n_samples`` samples, consumed from the stream as
        ``sample`` would consume them (for a compiled loop; give the filter back with ``resume``)."""
        self.reserve(n_samples)
        taken = np.array(self._noise[:n_samples])
        self._i = n_samples
        return taken

    def filter_state(self) -> tuple[float, bool]:
        """(low-pass state, primed): the chain's memory between samples."""
        return self._y, self._primed

    def resume(self, y: float, primed: bool) -> None:
        """Continue from the filter state a compiled loop ended with (after ``take_noise``)."""
        self._y, self._primed = float(y), bool(primed)

    def sample_array(self, true_values: np.ndarray) -> np.ndarray:
        """``sample`` over consecutive node instants (convenience for offline runs and tests)."""
        values = np.asarray(true_values, dtype=float).tolist()
        self.reserve(len(values))
        sample = self.sample
        return np.array([sample(v) for v in values])


def make_sensors(config: SensorsConfig, run_seed: int | None = None) -> dict[str, Sensor]:
    """One ``Sensor`` per configured signal, keyed by field name; ``run_seed`` re-seeds them all."""
    return {f.name: Sensor(getattr(config, f.name), run_seed) for f in dataclasses.fields(config)}


def corner_sensor_seed(stream: int, seed: int | None = None) -> int:
    """The run seed of one corner's sensors in a multi-corner car: the corner's own stream
    (``sensor_stream`` of config/full_car.yaml) mixed with the run seed, if any, so the corners'
    noise is independent and the same at every level."""
    parts = [stream] if seed is None else [seed, stream]
    return int(np.random.SeedSequence(parts).generate_state(1)[0])
