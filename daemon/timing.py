"""Per-cycle timing of the daemon, measured the way cyclictest measures a kernel.

One job: record, without allocating containers in the loop, how late each cycle woke
against its absolute deadline, how long it computed, how old each input was when it was
used and how long sensor-to-command took, in histograms of fixed-width bins (1 µs by
default, cyclictest style) with an overflow bin; derive p50/p99/p99.9/max from the
histograms, misses per million and overrun/skip counts; keep a compact summary of the
last completed window for the SAVGS_STATUS frame; dump everything to JSON (atomically) on
exit. DESIGN.md §6.

Conventions:
- Every value is recorded in integer nanoseconds; bin ``i`` holds values in
  ``[i, i + 1) * bin_us`` µs; negative values (cannot happen with absolute waits, kept
  for safety) fall in bin 0; values at or above ``n_bins * bin_us`` go to the overflow bin.
- A percentile is nearest-rank: the lower edge of the bin holding the ``ceil(q * n)``-th
  smallest sample (for 1 µs bins the value truncated to whole µs, as cyclictest reports),
  never more than the exact maximum; if that sample is in the overflow bin the exact
  maximum is returned (an upper bound, and the ``overflow`` count says so).
- Sensor-to-command latency is per sensor sample: from the newest input frame's bus
  timestamp to the send time of the first command computed from it. A cycle that steps the
  controller on no newer input than the previous command's (the inputs did not arrive in
  time) is counted in ``reused_input_cycles`` instead; how stale its inputs were is in the
  input-age histograms.
- A *miss* is a wake-up later than ``miss_threshold_us``; ``miss_per_million`` is misses
  per million wake-ups. Skipped deadlines (the scheduler skips after an overrun, never
  catches up) are counted separately in ``skipped``.
- Optional per-cycle trace (``trace_cycles`` > 0, for ``savgs bench timing``'s latency-over-time
  plot): the first ``trace_cycles`` cycles' deadline index (cycles + skipped deadlines before
  it), wake lateness and sensor-to-command latency (``TRACE_NONE`` where the controller did not
  run), in arrays preallocated at start; a store per cycle, nothing grows.
"""

from __future__ import annotations

import json
import math
from array import array
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from common.atomic import write_text
from common.config import bounded

NS_PER_US = 1000
NS_PER_S = 1_000_000_000
US_PER_S = 1e6
PER_MILLION = 1e6
# Percentiles reported everywhere (DESIGN.md §8 keys p50, p99, p999, max).
P50, P99, P999 = 0.50, 0.99, 0.999
# array typecode of a 64-bit unsigned counter.
COUNT_TYPECODE = "Q"
# array typecode of a signed 64-bit trace value (ns, or TRACE_NONE).
TRACE_TYPECODE = "q"
TRACE_NONE = -1   # trace value of a cycle that recorded no sensor-to-command latency


@dataclass(frozen=True)
class TimingConfig:
    """``timing:`` section of config/daemon.yaml."""

    histogram_max_us: int = bounded(gt=0, unit="us")        # 1 µs bins up to here, then overflow
    bin_us: int = bounded(gt=0, unit="us", default=1)        # width of the full histograms' bins
    miss_threshold_us: float = bounded(gt=0, unit="us", default=500.0)
    status_window_cycles: int = bounded(gt=0, default=1000)  # cycles per status-summary window
    status_bin_us: int = bounded(gt=0, unit="us", default=10)     # window histogram bin (DBC scale)
    status_max_us: int = bounded(gt=0, unit="us", default=2550)   # window histogram range (DBC max)
    trace_cycles: int = bounded(ge=0, default=0)   # per-cycle trace of the first N cycles; 0: off

    def __post_init__(self) -> None:
        if self.histogram_max_us % self.bin_us:
            raise ValueError(f"histogram_max_us {self.histogram_max_us} must be a multiple of bin_us {self.bin_us}")
        if self.status_max_us % self.status_bin_us:
            raise ValueError(f"status_max_us {self.status_max_us} must be a multiple of "
                             f"status_bin_us {self.status_bin_us}")


class Histogram:
    """Fixed-width-bin histogram of nanosecond values with an overflow bin.

    ``record_ns`` does integer arithmetic and one array store: no container grows."""

    __slots__ = ("_bin_ns", "_counts", "_n_bins", "_zeros", "bin_us", "count", "max_ns", "min_ns",
                 "name", "overflow", "sum_ns")

    def __init__(self, name: str, bin_us: int, max_us: int) -> None:
        if bin_us <= 0 or max_us <= 0 or max_us % bin_us:
            raise ValueError(f"histogram {name}: need 0 < bin_us | max_us, got {bin_us}, {max_us}")
        self.name = name
        self.bin_us = bin_us
        self._bin_ns = bin_us * NS_PER_US
        self._n_bins = max_us // bin_us
        self._counts = array(COUNT_TYPECODE, bytes(array(COUNT_TYPECODE).itemsize * (self._n_bins + 1)))
        self._zeros = array(COUNT_TYPECODE, bytes(self._counts.itemsize * len(self._counts)))
        self.count = 0
        self.overflow = 0
        self.sum_ns = 0
        self.max_ns = 0
        self.min_ns = 0

    @classmethod
    def from_counts(cls, name: str, bin_us: int, counts: Sequence[int], *, max_ns: int, min_ns: int = 0,
                    sum_ns: int = 0) -> Histogram:
        """A histogram from counts taken elsewhere (e.g. cyclictest's ``-h`` output): ``counts``
        are the regular bins followed by the overflow bin, ``max_ns`` the exact maximum; the
        percentiles are then computed exactly as for recorded samples."""
        if len(counts) < 2:
            raise ValueError(f"histogram {name}: need at least one bin and the overflow bin")
        h = cls(name, bin_us, (len(counts) - 1) * bin_us)
        for idx, n in enumerate(counts):
            if n < 0:
                raise ValueError(f"histogram {name}: negative count {n} in bin {idx}")
            h._counts[idx] = n
        h.count = sum(counts)
        h.overflow = counts[-1]
        h.max_ns, h.min_ns, h.sum_ns = max_ns, min_ns, sum_ns
        return h

    @property
    def n_bins(self) -> int:
        """Number of regular bins (the overflow bin not included)."""
        return self._n_bins

    @property
    def max_us(self) -> int:
        """Upper edge of the last regular bin."""
        return self._n_bins * self.bin_us

    def record_ns(self, value_ns: int) -> None:
        """Add one sample (integer nanoseconds)."""
        idx = value_ns // self._bin_ns
        if idx < 0:
            idx = 0
        elif idx >= self._n_bins:
            idx = self._n_bins
            self.overflow += 1
        self._counts[idx] += 1
        if self.count == 0 or value_ns > self.max_ns:
            self.max_ns = value_ns
        if self.count == 0 or value_ns < self.min_ns:
            self.min_ns = value_ns
        self.count += 1
        self.sum_ns += value_ns

    def reset(self) -> None:
        """Forget every sample (in place, no allocation)."""
        self._counts[:] = self._zeros
        self.count = self.overflow = self.sum_ns = self.max_ns = self.min_ns = 0

    def percentile_us(self, q: float) -> float:
        """Nearest-rank percentile ``q`` in (0, 1] in µs (see the module docstring); 0 if empty."""
        if not 0.0 < q <= 1.0:
            raise ValueError(f"percentile must be in (0, 1], got {q}")
        if self.count == 0:
            return 0.0
        rank = max(1, math.ceil(q * self.count))
        max_us = self.max_ns / NS_PER_US
        cumulative = 0
        counts = self._counts
        for idx in range(self._n_bins):
            cumulative += counts[idx]
            if cumulative >= rank:
                return min(float(idx * self.bin_us), max_us)
        return max_us  # the rank-th sample is in the overflow bin: the exact max bounds it

    def counts(self) -> Sequence[int]:
        """Read-only view of the regular bins followed by the overflow bin."""
        return memoryview(self._counts).toreadonly()

    def stats(self) -> dict[str, float | int]:
        """``{count, p50, p99, p999, max, min, mean, overflow}`` in µs (counts as integers)."""
        mean = self.sum_ns / self.count / NS_PER_US if self.count else 0.0
        return {"count": self.count, "p50": self.percentile_us(P50), "p99": self.percentile_us(P99),
                "p999": self.percentile_us(P999), "max": self.max_ns / NS_PER_US,
                "min": self.min_ns / NS_PER_US, "mean": mean, "overflow": self.overflow}

    def to_json(self) -> dict[str, Any]:
        """Full dump: statistics plus the non-empty bins as ``[lower_edge_us, count]`` pairs."""
        counts = self._counts
        bins = [[idx * self.bin_us, counts[idx]] for idx in range(self._n_bins) if counts[idx]]
        return {**self.stats(), "bin_us": self.bin_us, "range_us": self.max_us, "bins": bins}


class StatusTiming(NamedTuple):
    """The compact timing summary the SAVGS_STATUS frame carries (last completed window)."""

    wake_late_p99_us: float
    wake_late_max_us: float
    sensor_to_cmd_p99_us: float
    overrun_count: int


NO_STATUS_TIMING = StatusTiming(0.0, 0.0, 0.0, 0)


class CycleTiming:
    """All timing figures of one daemon run.

    The scheduler calls ``record_wake``, ``record_compute``, ``record_overrun`` and
    ``end_cycle``; the cycle body calls ``record_command`` and ``record_input_age``.
    ``status`` is the summary of the last completed window of ``status_window_cycles``.
    """

    def __init__(self, config: TimingConfig, input_names: Sequence[str] = ()) -> None:
        self.config = config
        full = (config.bin_us, config.histogram_max_us)
        self.wake_late = Histogram("wake_late_us", *full)
        self.compute = Histogram("compute_us", *full)
        self.sensor_to_cmd = Histogram("sensor_to_command_us", *full)
        self.input_age = tuple(Histogram(f"input_age_us.{name}", *full) for name in input_names)
        window = (config.status_bin_us, config.status_max_us)
        self._win_wake = Histogram("window_wake_late_us", *window)
        self._win_s2c = Histogram("window_sensor_to_command_us", *window)
        self._miss_threshold_ns = round(config.miss_threshold_us * NS_PER_US)
        self._window_cycles = config.status_window_cycles
        self._window_left = config.status_window_cycles
        self.cycles = 0
        self.misses = 0
        self.overruns = 0
        self.skipped = 0
        self.reused_input_cycles = 0
        self._last_sample_s = -math.inf
        self.status = NO_STATUS_TIMING
        self._trace_n = config.trace_cycles
        self._trace_deadline = array(TRACE_TYPECODE, bytes(array(TRACE_TYPECODE).itemsize * self._trace_n))
        self._trace_wake = array(TRACE_TYPECODE, bytes(array(TRACE_TYPECODE).itemsize * self._trace_n))
        self._trace_s2c = array(TRACE_TYPECODE, [TRACE_NONE]) * self._trace_n
        self.corner_s2c: tuple[tuple[str, tuple[int, ...], Histogram], ...] = ()
        self._corner_last_s: list[float] = []
        self._first_deadline_ns = 0
        self._period_ns = 0

    def start(self, first_deadline_ns: int, period_ns: int) -> None:
        """The scheduler's grid (monotonic ns): the trace's deadline index k is at
        ``first_deadline_ns + k * period_ns`` (to line the trace up with other processes' clocks)."""
        self._first_deadline_ns, self._period_ns = first_deadline_ns, period_ns

    def track_corners(self, corner_inputs: Mapping[str, Sequence[int]]) -> None:
        """Also count sensor-to-command per corner: from the newest frame of the corner's inputs
        (indices into the inputs) to the command, once per sample of that corner (a vehicle's
        command frame carries every corner's command, so each corner's latency is its own)."""
        full = (self.config.bin_us, self.config.histogram_max_us)
        self.corner_s2c = tuple((name, tuple(idx), Histogram(f"sensor_to_command_us.{name}", *full))
                                for name, idx in corner_inputs.items())
        self._corner_last_s = [-math.inf] * len(self.corner_s2c)

    def record_corner_commands(self, inputs: Sequence[Any], sent_s: float) -> None:
        """Per tracked corner: its newest input timestamp (``inputs[i].timestamp_s``) to ``sent_s``,
        if that sample has no command yet."""
        last = self._corner_last_s
        for k, (_, idx, hist) in enumerate(self.corner_s2c):
            newest = max(inputs[i].timestamp_s for i in idx)
            if newest > last[k] and math.isfinite(newest):
                last[k] = newest
                hist.record_ns(int((sent_s - newest) * NS_PER_S))

    def record_wake(self, lateness_ns: int) -> None:
        """Wake-up time minus the absolute deadline it waited for."""
        i = self.cycles
        if i < self._trace_n:
            self._trace_deadline[i] = i + self.skipped
            self._trace_wake[i] = lateness_ns
        self.wake_late.record_ns(lateness_ns)
        self._win_wake.record_ns(lateness_ns)
        if lateness_ns > self._miss_threshold_ns:
            self.misses += 1

    def record_compute(self, compute_ns: int) -> None:
        """Wake-up to the end of the cycle's work (commands sent)."""
        self.compute.record_ns(compute_ns)

    def record_sensor_to_cmd(self, latency_ns: int) -> None:
        """Newest used sensor frame's bus timestamp to the command send time."""
        if self.cycles < self._trace_n:
            self._trace_s2c[self.cycles] = latency_ns
        self.sensor_to_cmd.record_ns(latency_ns)
        self._win_s2c.record_ns(latency_ns)

    def record_command(self, newest_input_s: float, sent_s: float) -> None:
        """A command sent at ``sent_s`` from inputs whose newest bus timestamp is
        ``newest_input_s`` (same timebase): the sample's sensor-to-command latency if it had no
        command yet, else one more reused-input cycle (module docstring)."""
        if not math.isfinite(newest_input_s):
            return
        if newest_input_s <= self._last_sample_s:
            self.reused_input_cycles += 1
            return
        self._last_sample_s = newest_input_s
        self.record_sensor_to_cmd(int((sent_s - newest_input_s) * NS_PER_S))

    def record_input_age(self, index: int, age_ns: int) -> None:
        """Age of input ``index`` (bus timestamp to the cycle time) when the cycle used it."""
        self.input_age[index].record_ns(age_ns)

    def record_overrun(self, skipped: int) -> None:
        """One overrun: the next ``skipped`` deadlines passed before the cycle ended."""
        self.overruns += 1
        self.skipped += skipped

    def end_cycle(self) -> None:
        """Count the cycle; close the status window every ``status_window_cycles``."""
        self.cycles += 1
        self._window_left -= 1
        if self._window_left <= 0:
            self.close_window()

    def close_window(self) -> None:
        """Publish the window summary to ``status`` and start a new window."""
        self.status = StatusTiming(self._win_wake.percentile_us(P99), self._win_wake.max_ns / NS_PER_US,
                                   self._win_s2c.percentile_us(P99), self.overruns)
        self._win_wake.reset()
        self._win_s2c.reset()
        self._window_left = self._window_cycles

    @property
    def miss_per_million(self) -> float:
        """Wake-ups later than ``miss_threshold_us`` per million wake-ups."""
        n = self.wake_late.count
        return self.misses * PER_MILLION / n if n else 0.0

    def summary(self) -> dict[str, Any]:
        """Compact figures (µs): the run summary and ``savgs bench timing`` read these."""
        def pick(h: Histogram) -> dict[str, float]:
            s = h.stats()
            return {k: s[k] for k in ("p50", "p99", "p999", "max")}
        return {
            "cycles": self.cycles,
            "wake_late_us": pick(self.wake_late),
            "compute_us": pick(self.compute),
            "sensor_to_command_us": pick(self.sensor_to_cmd),
            "input_age_us": {h.name.split(".", 1)[1]: pick(h) for h in self.input_age},
            "miss_threshold_us": self.config.miss_threshold_us,
            "misses": self.misses,
            "miss_per_million": self.miss_per_million,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "reused_input_cycles": self.reused_input_cycles,
            **({"sensor_to_command_us_per_corner": {name: pick(h) for name, _, h in self.corner_s2c}}
               if self.corner_s2c else {}),
        }

    def trace(self) -> dict[str, Any]:
        """The per-cycle trace so far (empty lists when ``trace_cycles`` is 0): ``deadline_index``
        (deadlines since the first, skipped ones counted), ``wake_late_ns``,
        ``sensor_to_command_ns`` (``TRACE_NONE`` where the controller did not run), and the grid
        (``first_deadline_ns``, ``period_ns``: CLOCK_MONOTONIC, see ``start``)."""
        n = min(self.cycles, self._trace_n)
        return {"first_deadline_ns": self._first_deadline_ns, "period_ns": self._period_ns,
                "deadline_index": self._trace_deadline[:n].tolist(), "wake_late_ns": self._trace_wake[:n].tolist(),
                "sensor_to_command_ns": self._trace_s2c[:n].tolist()}

    def to_json(self) -> dict[str, Any]:
        """Everything: the summary plus every full histogram (and the trace, if kept)."""
        hists = (self.wake_late, self.compute, self.sensor_to_cmd, *self.input_age, *(h for *_, h in self.corner_s2c))
        out = {**self.summary(), "histograms": {h.name: h.to_json() for h in hists}}
        if self._trace_n:
            out["trace"] = self.trace()
        return out

    def dump(self, path: str | Path) -> None:
        """Write ``to_json()`` atomically (common.atomic)."""
        write_text(path, json.dumps(self.to_json(), indent=1) + "\n")
