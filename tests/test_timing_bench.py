"""Issue 5 items 3-4, what tests/test_daemon_timing.py does not already cover: histogram
percentiles against numpy on random data, skip-and-count and the per-cycle trace under a
fake clock, the status frame carrying the summary of a run (real CycleTiming behind the
real EcuCore, decoded from the wire), phase alignment maths, cyclictest output parsing on a
canned sample, the bench's refusals before anything starts, the 2 kHz DBC copy, and one short
real ``savgs bench timing`` run producing a well-formed report. No wall-clock asserts."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from common.clock import grid_deadline_ns, grid_start_monotonic_s, realtime_offset_ns
from common.signals import StopFlag
from daemon.ecu import EcuCore
from daemon.main import DaemonError, check_phase, load_daemon_config
from daemon.scheduler import Scheduler
from daemon.timing import P99, TRACE_NONE, CycleTiming, Histogram, TimingConfig
from dbc.busload import LOAD_LIMIT, bus_load
from dbc.codec import load_codec
from dbc.contract import resolve_network, write_dbc_at_period
from dbc.e2e import next_counter
from firmware_model.step import ControlInputs
from savgs import cli
from savgs.bench.timing import BenchError, BenchRequest, baseline, measurement, parse_cyclictest, preflight
from savgs.bench.timing import report as bench_report
from savgs.bench.timing.interleave import interleaved_figures, window_labels
from tests.conftest import CONFIG, REPO

US = 1000                 # ns per µs
PERIOD_NS = 1_000_000
NS_PER_S = 1_000_000_000
T0_S = 1_700_000_000.0    # epoch-like wall time of the fake run
QUANTILES = (0.5, 0.99, 0.999)
DAEMON_YAML = CONFIG / "daemon.yaml"


def timing_config(**overrides: int | float) -> TimingConfig:
    params = {"histogram_max_us": 2000, "bin_us": 1, "miss_threshold_us": 500.0, "status_window_cycles": 100,
              "status_bin_us": 10, "status_max_us": 2550, **overrides}
    return TimingConfig(**params)


# ----------------------------------------------------------------------------- histogram maths


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_percentiles_match_numpy_nearest_rank_on_random_data(seed: int) -> None:
    rng = np.random.default_rng(seed)
    # heavy-tailed like wake-up lateness: lognormal around 25 µs, a few ms-long stalls
    values_ns = np.concatenate([rng.lognormal(math.log(25e3), 0.6, 20_000),
                                rng.uniform(0.5e6, 1.9e6, 40)]).astype(np.int64)
    rng.shuffle(values_ns)
    h = Histogram("x", bin_us=1, max_us=2000)
    for v in values_ns:
        h.record_ns(int(v))
    truncated_us = values_ns // US
    for q in QUANTILES:
        expected = np.percentile(truncated_us, 100 * q, method="inverted_cdf")
        assert h.percentile_us(q) == expected, q
    assert h.stats()["max"] == pytest.approx(values_ns.max() / US)
    assert h.stats()["mean"] == pytest.approx(values_ns.mean() / US)


def test_histogram_from_counts_gives_the_same_percentiles_as_recording() -> None:
    rng = np.random.default_rng(7)
    values_ns = rng.integers(0, 150_000, size=3000)
    recorded = Histogram("r", bin_us=1, max_us=100)          # a third of the samples overflow
    for v in values_ns:
        recorded.record_ns(int(v))
    rebuilt = Histogram.from_counts("c", 1, list(recorded.counts()), max_ns=recorded.max_ns)
    assert rebuilt.overflow == recorded.overflow > 0 and rebuilt.count == recorded.count
    for q in (*QUANTILES, 1.0):
        assert rebuilt.percentile_us(q) == recorded.percentile_us(q)
    with pytest.raises(ValueError, match="negative"):
        Histogram.from_counts("bad", 1, [1, -1, 0], max_ns=0)


# ----------------------------------------------------------------------------- scheduler under a fake clock


class FakeClock:
    def __init__(self) -> None:
        self.now_ns = 0

    def __call__(self) -> int:
        return self.now_ns


class RandomWaiter:
    """Wakes at the deadline plus a random lateness (never early)."""

    def __init__(self, clock: FakeClock, rng: np.random.Generator, stall_every: int = 97) -> None:
        self.clock, self.rng, self.deadlines, self.stall_every = clock, rng, [], stall_every

    def wait_until(self, deadline_ns: int) -> None:
        self.deadlines.append(deadline_ns)
        late = int(self.rng.integers(5 * US, 80 * US))
        if len(self.deadlines) % self.stall_every == 0:
            late += int(self.rng.integers(1, 5)) * PERIOD_NS      # a stall of several periods
        self.clock.now_ns = max(self.clock.now_ns, deadline_ns) + late

    def close(self) -> None:
        pass


def test_skip_and_count_under_random_stalls_keeps_the_grid_and_the_trace() -> None:
    clock, rng = FakeClock(), np.random.default_rng(3)
    waiter = RandomWaiter(clock, rng)
    timing = CycleTiming(timing_config(trace_cycles=10_000), ())
    calls: list[int] = []

    def body() -> None:
        calls.append(clock.now_ns)
        clock.now_ns += int(rng.integers(50 * US, 200 * US))

    end_ns = 2000 * PERIOD_NS
    n = Scheduler(PERIOD_NS, waiter, timing, clock_ns=clock).run(body, StopFlag(), end_ns=end_ns,
                                                                 first_deadline_ns=PERIOD_NS)
    deadlines = np.array(waiter.deadlines)
    assert n == len(calls) == len(deadlines) == timing.cycles
    assert np.all(deadlines % PERIOD_NS == 0) and np.all(np.diff(deadlines) >= PERIOD_NS)   # on the grid
    assert all(c >= d for c, d in zip(calls, deadlines, strict=True))                        # never early
    assert timing.skipped > 0 and timing.overruns > 0
    assert n + timing.skipped == deadlines[-1] // PERIOD_NS                                  # every deadline
    trace = timing.trace()
    assert (trace["first_deadline_ns"], trace["period_ns"]) == (deadlines[0], PERIOD_NS)   # the grid, to line up
    assert trace["deadline_index"] == [int(d // PERIOD_NS) - 1 for d in deadlines]
    assert trace["wake_late_ns"] == [c - d for c, d in zip(calls, deadlines, strict=True)]
    assert set(trace["sensor_to_command_ns"]) == {TRACE_NONE}                                # none recorded
    assert timing.misses == sum(1 for c, d in zip(calls, deadlines, strict=True) if c - d > 500 * US)


def test_trace_is_bounded_and_off_by_default() -> None:
    off = CycleTiming(timing_config(), ())
    on = CycleTiming(timing_config(trace_cycles=3), ())
    for t in (off, on):
        for k in range(5):
            t.record_wake(k * US)
            if k % 2:
                t.record_sensor_to_cmd(100 * US)
            t.end_cycle()
    assert off.trace() == {"first_deadline_ns": 0, "period_ns": 0, "deadline_index": [], "wake_late_ns": [],
                           "sensor_to_command_ns": []}
    assert "trace" not in off.to_json()
    assert on.trace() == {"first_deadline_ns": 0, "period_ns": 0, "deadline_index": [0, 1, 2],
                          "wake_late_ns": [0, US, 2 * US],
                          "sensor_to_command_ns": [TRACE_NONE, 100 * US, TRACE_NONE]}


# ----------------------------------------------------------------------------- status frame after a run


class HoldLaw:
    rate_hz = 1000.0
    max_speed_rad_s = 14.3466

    def reset(self, inputs: ControlInputs, exo_angle_rad: float) -> None:
        pass

    def step(self, inputs: ControlInputs, exo_angle_rad: float) -> float:
        return 0.5


SENSOR_VALUES = {
    "BODY_ACC": {"SprungAccZ_mps2": 0.1},
    "WHEEL_NODE": {"UnsprungAccZ_mps2": 0.2, "SuspDeflection_m": 0.001},
    "ACT_DRIVE": {"DriveEnabled": 1, "TorqueLimited": 0, "PowerLimited": 0, "SpeedLimited": 0, "SlAngle_rad": 1.5,
                  "SlSpeed_radps": 0.0, "OverTemp": 0, "DriveFault": 0},
}


def test_status_frame_carries_the_timing_summary_of_the_run() -> None:
    """Scheduler + CycleTiming (fake clock, random lateness) behind the real EcuCore: the
    SAVGS_STATUS frames on the wire carry the last completed window's p99/max/overruns."""
    codec = load_codec()
    config = load_daemon_config(DAEMON_YAML)
    window = 100
    timing = CycleTiming(timing_config(status_window_cycles=window), tuple(config.ecu.inputs))
    network = resolve_network(codec)
    core = EcuCore(config.ecu, codec, network, {c.name: HoldLaw() for c in network.corners}, rate_hz=1000.0,
                   timing=timing)
    clock, rng = FakeClock(), np.random.default_rng(11)
    counters = dict.fromkeys(SENSOR_VALUES, 0)
    statuses: list[tuple[int, dict]] = []
    published: list = []
    status_id = codec.frames["SAVGS_STATUS"].frame_id
    sensor_phase_ns = 300 * US

    def body() -> None:
        now_s = T0_S + clock.now_ns / 1e9
        frames = []
        for name, values in SENSOR_VALUES.items():      # sampled one period ago at the sensor phase
            frames.append(codec.encode(name, values, counters[name], now_s - (PERIOD_NS - sensor_phase_ns) / 1e9))
            counters[name] = next_counter(counters[name])
        out = core.cycle(now_s, frames)
        clock.now_ns += int(rng.integers(30 * US, 90 * US))       # compute and send
        if core.stepped:
            timing.record_command(core.newest_input_timestamp_s, T0_S + clock.now_ns / 1e9)
        for msg in out:
            if msg.arbitration_id == status_id:
                statuses.append((timing.cycles, codec.decode(msg).signals))
                published.append(timing.status)

    Scheduler(PERIOD_NS, RandomWaiter(clock, rng, stall_every=61), timing, clock_ns=clock).run(
        body, StopFlag(), end_ns=3 * window * PERIOD_NS + PERIOD_NS // 2, first_deadline_ns=PERIOD_NS)
    assert timing.cycles >= 2 * window and timing.overruns > 0
    message = codec.database.get_message_by_name("SAVGS_STATUS")
    scale = {s.name: s.scale for s in message.signals}
    later = [(st, pub) for (k, st), pub in zip(statuses, published, strict=True) if k >= 2 * window]
    assert later, "no status frame after the second window closed"
    for st, pub in later:
        assert pub.wake_late_p99_us > 0 and pub.sensor_to_cmd_p99_us > 0
        assert st["WakeLateP99_us"] == pytest.approx(pub.wake_late_p99_us, abs=scale["WakeLateP99_us"] / 2)
        assert st["WakeLateMax_us"] == pytest.approx(pub.wake_late_max_us, abs=scale["WakeLateMax_us"] / 2)
        assert st["SensorToCmdP99_us"] == pytest.approx(pub.sensor_to_cmd_p99_us, abs=scale["SensorToCmdP99_us"] / 2)
        assert st["OverrunCount"] == pub.overrun_count
    # sensors sampled 0.7 ms before the cycle plus 30-90 µs compute: the window p99 says so
    assert 700 <= later[-1][1].sensor_to_cmd_p99_us <= 800


# ----------------------------------------------------------------------------- phase alignment


@pytest.mark.parametrize("offset_ns", [0, 1_699_999_999_123_456_789, 7])
def test_grid_deadline_is_on_the_realtime_grid_at_the_phase(offset_ns: int) -> None:
    period, phase = PERIOD_NS, 300 * US
    for now in (0, 12_345, 999_999_999, 5 * period + phase - offset_ns % period):
        d = grid_deadline_ns(now, offset_ns, period, phase)
        assert d >= now and d - now < period
        assert (d + offset_ns) % period == phase


def test_phase_must_lie_within_the_period(tmp_path: Path) -> None:
    data = yaml.safe_load(DAEMON_YAML.read_text())
    data["scheduler"]["phase_us"] = 600.0
    path = tmp_path / "daemon.yaml"
    path.write_text(yaml.safe_dump(data))
    fast = dataclasses.replace(load_daemon_config(path), rate_hz=2000.0)   # as a 0.5 ms DBC would set it
    with pytest.raises(DaemonError, match="below the period 500 us"):
        check_phase(fast)
    assert check_phase(dataclasses.replace(fast, scheduler=dataclasses.replace(fast.scheduler, phase_us=None))) is None


def test_simulator_start_lands_on_the_wall_clock_grid() -> None:
    grid_s = 1e-3
    mono_s = 1234.5678901
    start = grid_start_monotonic_s(mono_s, grid_s)
    assert mono_s <= start < mono_s + grid_s + 1e-9
    wall_ns = round(start * 1e9) + realtime_offset_ns()
    residue_ns = wall_ns % round(grid_s * 1e9)
    assert min(residue_ns, round(grid_s * 1e9) - residue_ns) < 20 * US    # two clock-offset reads apart


# ----------------------------------------------------------------------------- cyclictest output

CANNED = """# /dev/cpu_dma_latency set to 0us
# Histogram
000000 000000
000001 000002
000002 000005
000003 000001
000004 000000
000005 000001
# Total: 000000009
# Min Latencies: 00001
# Avg Latencies: 00004
# Max Latencies: 00730
# Histogram Overflows: 00003
# Histogram Overflow at cycle number:
# Thread 0: 00004 00007 00011
"""


def test_cyclictest_histogram_is_parsed_with_its_overflow() -> None:
    ct = parse_cyclictest(CANNED)
    assert ct.cycles == 12 and ct.overflow == 3 and ct.total == 9 and ct.max_us == 730
    h = ct.histogram
    assert h.n_bins == 6 and h.count == 12
    assert h.percentile_us(0.5) == 2.0          # rank 6 of 12: bins 1 (2), 2 (5)
    assert h.percentile_us(0.75) == 5.0         # rank 9: the last regular sample
    assert h.percentile_us(0.99) == 730.0       # in the overflow: bounded by the exact max
    assert bench_report._misses_above(h, 3.0) == 4   # bin 5 and the overflow
    assert bench_report._misses_above(h, 0.0) == 12   # every sample >= 1 µs
    with pytest.raises(BenchError, match="must exceed the miss threshold"):
        bench_report._misses_above(h, 500.0)        # overflow samples could lie on either side


@pytest.mark.parametrize(("text", "match"), [
    ("", "no histogram"),
    (CANNED.replace("# Total: 000000009", "# Total: 000000010"), "sums to 9"),
    (CANNED.replace("000003 000001\n", ""), "gaps"),
    (CANNED.replace("# Histogram Overflows: 00003\n", ""), "Histogram Overflows"),
])
def test_malformed_cyclictest_output_is_refused(text: str, match: str) -> None:
    with pytest.raises(BenchError, match=match):
        parse_cyclictest(text)


def test_cyclictest_command_matches_the_daemon() -> None:
    cmd = baseline.cyclictest_command("/usr/bin/cyclictest", 2.5, 500.0, 80, 20000, (1,))
    assert cmd == ["/usr/bin/cyclictest", "-m", "-p", "80", "-i", "500", "-h", "20000", "-q", "-D", "3", "-a", "1"]


# ----------------------------------------------------------------------------- refusals and rates


@pytest.fixture
def nothing_may_start(monkeypatch: pytest.MonkeyPatch) -> None:
    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("a measurement started although the request must be refused first")

    for name in ("ensure_cyclictest", "run_cyclictest", "run_hil", "prepare_rate_files"):
        monkeypatch.setattr(measurement, name, forbidden)


@pytest.mark.parametrize(("argv", "match"), [
    (["--rate-hz", "3000"], "bus cannot carry"),
    (["--wait", "spin", "--rt-priority", "0"], "needs RT priority"),
    (["--rate-hz", "2000", "--phase-us", "600"], "below the period"),
    (["--duration", "400"], "road record"),
    (["--duration", "0"], "must be a finite number > 0"),
    (["--uds-pairs", "3"], "needs --uds-poll-hz"),
    (["--uds-poll-hz", "10", "--uds-pairs", "0"], "--uds-pairs must be >= 1"),
])
def test_bad_requests_are_one_line_and_exit_2_before_anything_starts(
        argv: list[str], match: str, nothing_may_start: None, capsys: pytest.CaptureFixture[str],
        tmp_path: Path) -> None:
    assert cli.main(["bench", "timing", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("savgs bench: error:") and match in err and "\n" not in err
    assert not any(tmp_path.iterdir())


def test_2khz_is_allowed_but_above_the_design_target() -> None:
    plan = preflight(BenchRequest(rate_hz=2000.0))
    assert LOAD_LIMIT < plan.bus_load <= 1.0
    # the load of the contract's frames at 2 kHz (the 1 ms frames twice as often, the 10 ms ones not)
    expected = bus_load(load_codec(REPO / "dbc" / "savgs.dbc").database, plan.bitrate_bps, 2000.0)
    assert plan.bus_load == pytest.approx(expected.load_worst_case)


def test_the_full_car_runs_the_python_build_only_and_says_why() -> None:
    """The C codec implements classic CAN only: on the FD network the same-run firmware comparison
    is skipped with the reason, and ``--firmware c`` is refused before anything starts."""
    full = {"full_car": True, "daemon_config": CONFIG / "daemon_full.yaml", "sim_config": CONFIG / "sim_full.yaml",
            "bus_config": CONFIG / "bus_full.yaml"}
    plan = preflight(BenchRequest(**full))
    assert plan.comparison_skipped is not None and "savgs_fd.dbc" in plan.comparison_skipped
    assert preflight(BenchRequest()).comparison_skipped is None      # the quarter car: both builds run
    with pytest.raises(BenchError, match=r"--firmware c: .*savgs_fd\.dbc: frame \w+: the C codec implements"):
        preflight(BenchRequest(**full, firmware="c"))


def test_rate_dbc_carries_half_millisecond_cycles(tmp_path: Path) -> None:
    src = REPO / "dbc" / "savgs.dbc"
    dst = write_dbc_at_period(src, tmp_path / "savgs.dbc", 1 / 2000.0)
    codec = load_codec(dst)
    cycles = {name: f.cycle_time_s for name, f in codec.frames.items()}
    assert cycles["SAVGS_CMD"] == cycles["BODY_ACC"] == pytest.approx(5e-4)
    assert cycles["SAVGS_STATUS"] == pytest.approx(1e-2)            # the heartbeat keeps its 10 ms
    assert bus_load(codec.database, 1_000_000).load_worst_case == pytest.approx(
        bus_load(load_codec(src).database, 1_000_000, 2000.0).load_worst_case)


# ----------------------------------------------------------------------------- one real short run


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare for the isolated bus")
def test_short_bench_run_gives_a_well_formed_report(tmp_path: Path, artifact_path: Path) -> None:
    req = BenchRequest(duration_s=3.0, out_dir=tmp_path, artifact=artifact_path)
    report = measurement.run_bench(req, log=lambda line: None)
    keys = ("rate_hz", "cycles", "wake_late_us", "miss_per_million", "sensor_to_command_us", "cpu_percent",
            "baseline", "ratio_p99")
    assert all(k in report for k in keys)
    pct = ("p50", "p99", "p999", "max")
    for figures in (report["wake_late_us"], report["sensor_to_command_us"], report["baseline"]["wake_late_us"]):
        assert list(figures) == list(pct)
        assert all(math.isfinite(figures[k]) and figures[k] >= 0 for k in pct)
        assert figures["p50"] <= figures["p99"] <= figures["p999"] <= figures["max"]
    assert report["rate_hz"] == report["baseline"]["rate_hz"] == 1000.0
    assert report["cycles"] > 0 and report["baseline"]["cycles"] > 0
    assert report["daemon"]["sensor_to_command_samples"] > 0
    assert 0 < report["cpu_percent"] < 100
    wake_p99, base_p99 = report["wake_late_us"]["p99"], report["baseline"]["wake_late_us"]["p99"]
    assert report["ratio_p99"] == pytest.approx(wake_p99 / base_p99)
    assert set(report["acceptance"]) == {"wake_late_p99_us", "miss_per_million", "sensor_to_command_p99_us",
                                         "cpu_percent"}
    written = json.loads((tmp_path / "timing_bench_1000hz.json").read_text())
    assert written["cycles"] == report["cycles"]
    for png in ("lateness_histograms_1000hz.png", "latency_over_time_1000hz.png"):
        assert (tmp_path / png).stat().st_size > 0


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare for the isolated bus")
def test_uds_tester_pairs_alternate_and_give_median_ratios(tmp_path: Path, artifact_path: Path) -> None:
    """The real tester (savgs.uds_tester, udsoncan over can-isotp) against the real daemon: the first
    pair is the bench's run and the tester run after it, the second runs the tester first; every
    ratio is the tester run's p99 over its own pair's run without it, and the medians are theirs."""
    req = BenchRequest(duration_s=3.0, out_dir=tmp_path, artifact=artifact_path, plots=False,
                       uds_poll_hz=10.0, uds_pairs=2)
    uds = measurement.run_bench(req, log=lambda line: None)["uds_poll"]
    # the tester is answered; a rare request lost in a run (udsoncan's P2 timeout: seen once in ~90
    # and once in ~280 on udp_multicast) is the tester's figure to report, not this test's subject
    assert uds["tester"]["responses"] > 10 * uds["tester"]["errors"]
    first, second = uds["pairs"]
    assert "tester_first" not in first and second["tester_first"] is True
    assert second["responses"] > 10 * second["errors"]
    for key in measurement.UDS_RATIO_KEYS:
        assert first[key] == uds[key]
        assert uds[f"median_{key}"] == pytest.approx((first[key] + second[key]) / 2)
    with_p99 = measurement._daemon_hist(json.loads((tmp_path / "daemon_timing_1000hz_uds2_with.json").read_text()),
                                        "sensor_to_command_us").percentile_us(P99)
    base_p99 = second["baseline_sensor_to_command_us_p99"]
    assert second["ratio_sensor_to_command_p99"] == pytest.approx(with_p99 / base_p99)


# ----------------------------------------------------------------------------- UDS tester in windows


def _windowed_trace(rng: np.random.Generator, effect: float, n_s: float = 40.0, window_s: float = 2.0,
                    flow_from_s: float = 1.0) -> tuple[dict, list[list[int]]]:
    """A 1 kHz trace whose lateness is ``effect`` times larger in the polling windows (from t = 0)."""
    period = PERIOD_NS
    n = round(n_s * NS_PER_S / period)
    first = 10 * NS_PER_S
    t_ns = first + np.arange(n) * period
    windows = [[first + k * round(2 * window_s * NS_PER_S), first + k * round(2 * window_s * NS_PER_S)
                + round(window_s * NS_PER_S)] for k in range(int(n_s / (2 * window_s)))]
    polling = np.zeros(n, dtype=bool)
    for start, end in windows:
        polling |= (t_ns >= start) & (t_ns < end)
    wake = rng.lognormal(np.log(20e3), 0.5, n) * np.where(polling, effect, 1.0)
    s2c = rng.lognormal(np.log(200e3), 0.3, n) * np.where(polling, effect, 1.0)
    s2c[: round(flow_from_s * NS_PER_S / period)] = TRACE_NONE        # the simulator not yet running
    trace = {"first_deadline_ns": first, "period_ns": period, "deadline_index": list(range(n)),
             "wake_late_ns": wake.astype(np.int64).tolist(), "sensor_to_command_ns": s2c.astype(np.int64).tolist()}
    return trace, windows


@pytest.mark.parametrize("effect", [1.0, 1.25])
def test_interleaved_windows_find_the_tester_effect(effect: float) -> None:
    trace, windows = _windowed_trace(np.random.default_rng(7), effect)
    f = interleaved_figures(trace, windows, guard_s=0.05, bootstrap=300)
    assert f["windows"] == 10 and f["pairs"] == 9
    # 9 pairs of 2 s windows, 50 ms guards, the first second without sensors
    assert f["silent_cycles"] == 9 * 1950 and f["polling_cycles"] == 9 * 1950 - 950
    for key in ("wake_late", "sensor_to_command"):
        low, high = f[f"ci95_{key}_p99"]
        assert f[f"ratio_{key}_p99"] == pytest.approx(effect, rel=0.08)
        assert low <= f[f"ratio_{key}_p99"] <= high
        assert (low <= 1.0 <= high) == (effect == 1.0)     # a 25 % effect is resolved, none is not invented


def test_window_labels_leave_out_guards_and_the_last_open_window() -> None:
    ms = 1_000_000
    deadlines = np.arange(0, 100 * ms, ms)
    labels = window_labels(deadlines, [[0, 20 * ms], [40 * ms, 60 * ms]], guard_ns=5 * ms)
    assert set(labels[0:5]) == {-1} and set(labels[5:20]) == {0}          # guard, then polling window 0
    assert set(labels[20:25]) == {-1} and set(labels[25:40]) == {1}       # guard, then the silent gap after it
    assert set(labels[45:60]) == {2} and set(labels[60:]) == {-1}         # the last window has no gap after it
    with pytest.raises(ValueError, match="at least two polling windows"):
        interleaved_figures({"first_deadline_ns": 0, "period_ns": ms, "deadline_index": [0],
                             "wake_late_ns": [0], "sensor_to_command_ns": [0]}, [[0, 1]], 0.0)


def test_uds_windows_request_is_checked() -> None:
    for kwargs, match in (({"uds_window_s": 1.0}, "needs --uds-poll-hz"),
                          ({"uds_window_s": 1.0, "uds_poll_hz": 10.0, "uds_pairs": 2}, "excludes --uds-pairs"),
                          ({"uds_window_s": 0.1, "uds_poll_hz": 10.0}, "between 0.5 s"),
                          ({"uds_window_s": 10.0, "uds_poll_hz": 10.0, "duration_s": 20.0}, "duration / 4")):
        with pytest.raises(BenchError, match=match):
            preflight(BenchRequest(**kwargs))


@pytest.mark.skipif(shutil.which("unshare") is None, reason="needs util-linux unshare for the isolated bus")
def test_uds_tester_in_windows_against_its_silent_windows(tmp_path: Path, artifact_path: Path) -> None:
    """The real tester polling in alternate 1 s windows of one real run: its windows line up with
    the daemon's trace (same CLOCK_MONOTONIC), both kinds of window hold cycles while the sensors
    flow, and the headline ratios are the polling p99 over the silent p99."""
    req = BenchRequest(duration_s=8.0, out_dir=tmp_path, artifact=artifact_path, plots=False,
                       uds_poll_hz=10.0, uds_window_s=1.0)
    uds = measurement.run_bench(req, log=lambda line: None)["uds_poll"]
    assert uds["mode"] == "windows" and uds["tester"]["responses"] > 10 * max(1, uds["tester"]["errors"])
    iv = uds["interleaved"]
    # the tester starts with the daemon, seconds before the simulator: only the windows of the 8 s
    # with sensors count (some hundred cycles in each kind at least, also on a slow machine)
    assert iv["pairs"] >= 2 and iv["polling_cycles"] > 100 and iv["silent_cycles"] > 100
    tester = json.loads((tmp_path / "uds_tester_1000hz_uds_windows.json").read_text())
    assert all(end - start <= 1.0e9 + 1 for start, end in tester["windows_ns"])
    for key in ("wake_late", "sensor_to_command"):
        assert uds[f"ratio_{key}_p99"] == pytest.approx(iv[key]["polling_p99_us"] / iv[key]["silent_p99_us"])
        assert uds[f"baseline_{key}_us_p99"] == iv[key]["silent_p99_us"]
        assert f"ratio_{key}_p99" in uds["separate_runs"]
