"""What one ``savgs bench timing`` run is asked (``BenchRequest``) and what the preflight resolves (``Plan``).

One job: every refusal before anything starts (one line each, ``BenchError``): a rate or duration
that is not a finite positive number, a rate whose worst-case bus load exceeds 100 % at the
configured bitrate (``daemon.main.check_bus_load``, frames sent every cycle at the daemon rate;
above the 50 % design target it is allowed and said so), a phase outside the period, a wait
strategy that needs RT priority (spin) where the daemon would not get it
(``daemon.scheduler.make_waiter``), a duration longer than the road record, and a missing or
stale C firmware build (both builds run at the shipped rate: ``savgs.bench.timing.measurement``;
on a network the C codec does not implement, the full car's FD one, only the Python build runs).
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from common.config import ConfigError, read_yaml
from daemon.firmware import firmware_codec
from daemon.main import DaemonConfig, DaemonError, check_bus_load, check_phase, load_daemon_config
from daemon.scheduler import SchedulerError, make_waiter
from dbc.bus import load_bus_config as load_daemon_bus_config
from dbc.codec import DbcError, load_codec
from dbc.contract import control_rate_hz, load_contract, network_dbc_path
from dbc.csource import check_supported
from firmware_model.c_law import load_extension
from firmware_model.step import load_firmware_params
from savgs.paths import (
    DEFAULT_BUS_CONFIG,
    DEFAULT_CONTROLLER_CONFIG,
    DEFAULT_DAEMON_CONFIG,
    DEFAULT_SIM_CONFIG,
    DEFAULT_VEHICLE_CONFIG,
)
from savgs.runners.setup import PLANT_STEP_S
from sim_bridge.node import load_sim_config
from sim_bridge.scenarios import load_scenario, scenario_inputs

DEFAULT_OUT_DIR = Path("out/bench")
DEFAULT_RATE_HZ = 1000.0
DEFAULT_DURATION_S = 60.0
CORNER = "rear"
# A random road whose run length is the --duration (up to its 10 km record: 360 s at 100 km/h);
# the controller works all the time, unlike on the bump's flat lead-in and lead-out.
SCENARIO = "road_a"
UDS_WINDOW_MIN_S = 0.5               # several tester requests and ~500 cycles per window at 1 kHz
UDS_MIN_WINDOWS = 4                  # two polling and two silent windows at least
TRACE_EXTRA_S = 60.0               # daemon cycles traced beyond the duration: it starts before the sim
RT_PROBE_TIMEOUT_S = 30.0
US_PER_S = 1e6

Log = Callable[[str], None]


class BenchError(RuntimeError):
    """The bench cannot run as asked, or a measurement failed; one line."""


def stderr_log(line: str) -> None:
    """The default progress log: one ``bench:`` line on stderr."""
    print(f"bench: {line}", file=sys.stderr, flush=True)


@dataclasses.dataclass(frozen=True)
class BenchRequest:
    """One ``savgs bench timing`` run (CLI options resolved against config/daemon.yaml)."""

    rate_hz: float = DEFAULT_RATE_HZ
    duration_s: float = DEFAULT_DURATION_S
    load: bool = False
    out_dir: Path = DEFAULT_OUT_DIR
    wait: str | None = None               # None: the daemon config's scheduler.wait
    rt_priority: int | None = None        # None: the daemon config's realtime.sched_fifo_priority
    phase_us: float | None = None         # with free_running False: None = the daemon config's
    free_running: bool = False            # no phase alignment on either side
    bus: str = "isolated"
    daemon_config: Path = DEFAULT_DAEMON_CONFIG
    sim_config: Path = DEFAULT_SIM_CONFIG
    bus_config: Path = DEFAULT_BUS_CONFIG
    controller_config: Path = DEFAULT_CONTROLLER_CONFIG
    vehicle: Path = DEFAULT_VEHICLE_CONFIG
    artifact: Path | None = None          # a current controller artifact at rate_hz; None: found/synthesised
    firmware: str | None = None           # the build measured (python | c); None: the daemon config's firmware
    plots: bool = True
    full_car: bool = False                # the four-corner car on the CAN FD network (daemon/sim/bus configs: full)
    uds_poll_hz: float | None = None      # also a HIL run with a UDS tester polling ReadDataByIdentifier at this rate
    uds_pairs: int = 1                    # runs without/with the tester, alternating order; the median ratio counts
    uds_window_s: float | None = None     # instead: one run, the tester polling in alternate windows of this length


@dataclasses.dataclass(frozen=True)
class Plan:
    """What the preflight checks resolved: the daemon config of the run and its figures."""

    daemon: DaemonConfig
    daemon_data: dict[str, Any]
    period_us: float
    bus_load: float
    bitrate_bps: int
    cyclictest_priority: int
    cpus: tuple[int, ...]
    phase_us: float | None
    comparison_skipped: str | None = None   # why no run with the other firmware build follows


def rt_priority_available(priority: int) -> bool:
    """Whether a process of ours may take SCHED_FIFO ``priority`` (tried in a child process)."""
    if priority <= 0:
        return False
    probe = "import os, sys; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[1])))"
    try:
        proc = subprocess.run([sys.executable, "-c", probe, str(priority)], capture_output=True,
                              timeout=RT_PROBE_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


def preflight(req: BenchRequest) -> Plan:
    """Every refusal, before anything starts (module docstring)."""
    if not (math.isfinite(req.rate_hz) and req.rate_hz > 0):
        raise BenchError(f"--rate-hz must be a finite number > 0, got {req.rate_hz}")
    if not (math.isfinite(req.duration_s) and req.duration_s > 0):
        raise BenchError(f"--duration must be a finite number > 0 s, got {req.duration_s}")
    if req.uds_poll_hz is not None and not (math.isfinite(req.uds_poll_hz) and req.uds_poll_hz > 0):
        raise BenchError(f"--uds-poll-hz must be a finite number > 0, got {req.uds_poll_hz}")
    if req.uds_pairs < 1 or (req.uds_pairs > 1 and req.uds_poll_hz is None):
        raise BenchError(f"--uds-pairs must be >= 1 and needs --uds-poll-hz, got {req.uds_pairs}")
    if req.uds_window_s is not None:
        if req.uds_poll_hz is None or req.uds_pairs > 1:
            raise BenchError("--uds-windows needs --uds-poll-hz and excludes --uds-pairs")
        if not (math.isfinite(req.uds_window_s) and UDS_WINDOW_MIN_S <= req.uds_window_s
                <= req.duration_s / UDS_MIN_WINDOWS):
            raise BenchError(f"--uds-windows must be between {UDS_WINDOW_MIN_S:g} s and the duration / "
                             f"{UDS_MIN_WINDOWS} ({req.duration_s / UDS_MIN_WINDOWS:g} s), got {req.uds_window_s}")
    data = read_yaml(req.daemon_config)   # a merge patch (daemon_full.yaml) resolved against its base
    if data.get("network") is not None:   # the run's copy lives elsewhere: the network by absolute path
        data["network"] = str((Path(req.daemon_config).resolve().parent / data["network"]).resolve())
    if req.full_car and not math.isclose(req.rate_hz, control_rate_hz(*load_contract(data["network"]))):
        raise BenchError(f"--vehicle full runs at its DBC's control rate only (dbc/savgs_fd.dbc), "
                         f"not {req.rate_hz:g} Hz")
    sched = data.setdefault("scheduler", {})
    if req.wait is not None:
        sched["wait"] = req.wait
    if req.free_running:
        sched["phase_us"] = None
    elif req.phase_us is not None:
        sched["phase_us"] = req.phase_us
    if req.rt_priority is not None:
        data.setdefault("realtime", {})["sched_fifo_priority"] = req.rt_priority
    if req.firmware is not None:
        data["firmware"] = req.firmware
    with tempfile.TemporaryDirectory(prefix="savgs-bench-check-") as tmp:
        probe_yaml = Path(tmp) / "daemon.yaml"
        probe_yaml.write_text(yaml.safe_dump(data, sort_keys=False))
        # the run itself gets a DBC at this rate (prepare_rate_files); the checks take the rate as given
        shipped = load_daemon_config(probe_yaml)
        config = dataclasses.replace(shipped, rate_hz=req.rate_hz)
    bus_config = load_daemon_bus_config(req.bus_config)
    codec = load_codec(network_dbc_path(config.network_path))
    comparison_skipped = None
    if not math.isclose(req.rate_hz, shipped.rate_hz):
        if config.firmware == "c":
            raise BenchError(f"--firmware c at {req.rate_hz:g} Hz: the C codec is built from the shipped DBC "
                             f"({shipped.rate_hz:g} Hz), the run's DBC is generated at this rate; "
                             "use --firmware python")
        comparison_skipped = "the run's DBC is generated at this rate; the C codec is built from the shipped one"
    else:
        try:
            check_supported(codec)
        except DbcError as exc:   # the FD network: Python firmware only, so nothing to compare with
            if config.firmware == "c":
                raise BenchError(f"--firmware c: {exc}") from None
            comparison_skipped = f"no C firmware build for this network: {exc}"
        else:
            try:   # both builds run (the other one as the same-run comparison): the C one must be built
                firmware_codec("c", codec, str(req.daemon_config))
                load_extension(load_firmware_params().dtype)
            except ConfigError as exc:
                raise BenchError(f"the C firmware is needed for the comparison: {exc}") from None
    try:
        load = check_bus_load(config, bus_config, codec.database, str(req.bus_config))
        check_phase(config)
    except DaemonError as exc:
        raise BenchError(str(exc)) from None
    priority = config.realtime.sched_fifo_priority
    try:
        make_waiter(config.scheduler, rt_priority=rt_priority_available(priority)).close()
    except SchedulerError as exc:
        raise BenchError(str(exc)) from None
    try:   # the road record must cover the run (else the simulator would fail after cyclictest)
        scenario_inputs(load_scenario(load_sim_config(req.sim_config).files.scenarios, SCENARIO), PLANT_STEP_S,
                        req.duration_s)
    except ValueError as exc:
        raise BenchError(f"--duration {req.duration_s:g} s: scenario {SCENARIO}: {exc}") from None
    return Plan(daemon=config, daemon_data=data, period_us=US_PER_S / req.rate_hz, bus_load=load,
                bitrate_bps=bus_config.bitrate, cyclictest_priority=priority, cpus=config.realtime.cpu_affinity,
                phase_us=config.scheduler.phase_us, comparison_skipped=comparison_skipped)

