"""The UDS tester's effect on the daemon's timing from one run with the tester switched on and off.

One job: split the daemon's per-cycle trace (``daemon.timing``: wake lateness and sensor-to-command
per cycle, the deadline of each) into the tester's polling windows and the silent windows between
them, and give the p99 of each and their ratios (issue 17: "wake p99 and sensor-to-command p99
within 10 % of the run without it, same run").

Why one run and not pairs of runs: on this shared VM the p99 of a run drifts by ±25-45 % between
runs minutes apart, so pairs of runs need ~40-80 pairs to resolve 10 %. Windows of a few seconds,
alternating in the same run, see the same machine; the drift cancels and one run resolves it.

Method (nearest rank as ``daemon.timing``):
- a cycle belongs to the window its deadline falls in; ``guard_s`` after each switch is left out
  (a request in flight when polling stops, the tester's wake-up when it starts);
- only cycles between the first and the last polling window count, and only while the sensors
  flow (from the first to the last cycle with a sensor-to-command sample);
- ``ratio_*_p99``: p99 over all polling-window cycles / p99 over all silent-window cycles;
- ``ci95_*``: the 2.5 and 97.5 percentiles of that ratio over ``bootstrap`` resamples of the
  (polling, following silent) window pairs, drawn with replacement with a fixed seed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from common.units import NS_PER_S, NS_PER_US
from daemon.timing import P50, P99, TRACE_NONE

CI_LOW, CI_HIGH = 2.5, 97.5


def _percentile_us(values_ns: np.ndarray, q: float) -> float | None:
    """Nearest-rank percentile ``q`` in µs (None for no samples)."""
    if values_ns.size == 0:
        return None
    rank = max(0, math.ceil(q * values_ns.size) - 1)
    return float(np.partition(values_ns, rank)[rank]) / NS_PER_US


def _p99_us(values_ns: np.ndarray) -> float | None:
    return _percentile_us(values_ns, P99)


def window_labels(deadlines_ns: np.ndarray, windows_ns: Sequence[Sequence[int]], guard_ns: int) -> np.ndarray:
    """Per cycle: the index k of window pair k (polling window k and the silent gap after it),
    times 2 for polling and 2k+1 for silent; -1 outside every pair or inside a guard."""
    labels = np.full(deadlines_ns.shape, -1, dtype=np.int64)
    starts = [int(w[0]) for w in windows_ns]
    ends = [int(w[1]) for w in windows_ns]
    for k, (start, end) in enumerate(zip(starts, ends, strict=True)):
        polling = (deadlines_ns >= start + guard_ns) & (deadlines_ns < end)
        labels[polling] = 2 * k
        if k + 1 < len(starts):
            silent = (deadlines_ns >= end + guard_ns) & (deadlines_ns < starts[k + 1])
            labels[silent] = 2 * k + 1
    return labels


def interleaved_figures(trace: dict[str, Any], windows_ns: Sequence[Sequence[int]], guard_s: float,
                        bootstrap: int = 1000, seed: int = 0) -> dict[str, Any]:
    """The module docstring's figures from a daemon trace (``first_deadline_ns``, ``period_ns``,
    ``deadline_index``, ``wake_late_ns``, ``sensor_to_command_ns``) and the tester's polling
    windows (monotonic ns, [start, end) each)."""
    if len(windows_ns) < 2:
        raise ValueError(f"need at least two polling windows, got {len(windows_ns)}")
    deadlines = trace["first_deadline_ns"] + np.asarray(trace["deadline_index"], dtype=np.int64) * trace["period_ns"]
    labels = window_labels(deadlines, windows_ns, round(guard_s * NS_PER_S))
    used = np.flatnonzero(np.asarray(trace["sensor_to_command_ns"], dtype=np.int64) != TRACE_NONE)
    if used.size:   # only while the sensors flow: the simulator starts after the tester and stops before it
        labels[:used[0]] = -1
        labels[used[-1] + 1:] = -1
    series = {"wake_late": np.asarray(trace["wake_late_ns"], dtype=np.int64),
              "sensor_to_command": np.asarray(trace["sensor_to_command_ns"], dtype=np.int64)}
    n_pairs = len(windows_ns) - 1     # the last polling window has no silent window after it
    polling_cycles = int(np.count_nonzero((labels >= 0) & (labels % 2 == 0) & (labels < 2 * n_pairs)))
    silent_cycles = int(np.count_nonzero((labels >= 0) & (labels % 2 == 1)))
    out: dict[str, Any] = {"windows": len(windows_ns), "pairs": n_pairs, "guard_s": guard_s,
                           "polling_cycles": polling_cycles, "silent_cycles": silent_cycles, "bootstrap": bootstrap}
    rng = np.random.default_rng(seed)
    draws = rng.integers(0, n_pairs, size=(bootstrap, n_pairs))
    for name, values in series.items():
        valid = values != TRACE_NONE
        per_pair_on = [values[valid & (labels == 2 * k)] for k in range(n_pairs)]
        per_pair_off = [values[valid & (labels == 2 * k + 1)] for k in range(n_pairs)]
        on, off = np.concatenate(per_pair_on), np.concatenate(per_pair_off)
        p_on, p_off = _p99_us(on), _p99_us(off)
        ratio = p_on / p_off if p_on is not None and p_off else None
        ratios = []
        for pick in draws:
            b_on = _p99_us(np.concatenate([per_pair_on[k] for k in pick]))
            b_off = _p99_us(np.concatenate([per_pair_off[k] for k in pick]))
            if b_on is not None and b_off:
                ratios.append(b_on / b_off)
        out[name] = {"polling_p99_us": p_on, "silent_p99_us": p_off,
                     "polling_p50_us": _percentile_us(on, P50), "silent_p50_us": _percentile_us(off, P50)}
        out[f"ratio_{name}_p99"] = ratio
        out[f"ci95_{name}_p99"] = ([float(np.percentile(ratios, CI_LOW)), float(np.percentile(ratios, CI_HIGH))]
                                   if ratios else None)
    return out
