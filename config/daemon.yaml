# The ECU daemon (daemon/, `savgs daemon`): rate, scheduling, RT setup, input validity,
# state machine, command limits, telemetry. DESIGN.md §5-§6, issues 4 and 5.
# Read by daemon.main.load_daemon_config; every field is checked (file and field named on error).

max_frames_per_cycle: 64        # frames drained per cycle at most (bounds the cycle under a flood; the rest waits)
# The wire contract (frames and signals per corner, and the DBC): a path relative to this file, or
# null for the shipped config/network.yaml. The control rate is set there, once: the GenMsgCycleTime
# of the command frames (1 ms = 1 kHz in dbc/savgs.dbc); the controller artifact must match it.
network: null

control_law:
  # "module:function" called once per corner as function(axle=..., **args) -> object with
  # reset()/step()/max_speed_rad_s (daemon.corner.ControlLaw). The firmware step: firmware_model/step.py.
  factory: firmware_model.step:load_control_law
  # Defaults: the axle's artifact (out/controller.json rear, out/controller_front.json front, relative to
  # the working directory, as `savgs synth` writes them), the shipped vehicle/actuator/controller/firmware
  # YAML. A stale artifact (config changed since synthesis) is refused.
  args: {}

scheduler:
  # sleep (time.sleep, 1 ns timer slack) | timerfd (CLOCK_MONOTONIC, absolute) | spin (needs RT priority).
  # Measured here (DESIGN §6): sleep p99 252 us, timerfd p99 110-160 us at ~3 % CPU,
  # FIFO+pinning+mlockall+gc off+spin p99 80 us at ~18 % CPU.
  wait: timerfd
  spin_margin_us: 200.0         # spin: sleep until this long before the deadline, then spin
  # Phase alignment (issue 5): deadlines at k * period + phase_us on the CLOCK_REALTIME grid from
  # the epoch; the simulator samples its sensors at phase 0 of the same grid (sim.yaml
  # pacing.align_to_grid). Free-running, the inputs were 0..1 period old at wake-up (sensor-to-command
  # p50 363-850 us, depending on the start). 130 us is before the simulator's frames reach the bus
  # (sample-to-bus p50 ~170-210 us here: wake-up, plant steps, encodes, sends) in most cycles, so the
  # daemon is already polling for them (input wait below). Measured, 1 kHz: phase 100 us polls longer
  # (CPU 24-26 %, over the 25 % budget in one run) for the same sensor-to-command (p99 247-325 us);
  # 130 us: CPU 20.6 %, p99 264-275 us; 150 us: p50 ~100 us, p99 293-330 us. null: free-running.
  phase_us: 130.0
  # Input wait (issue 5): after the drain at the deadline the daemon waits on the bus up to this many
  # periods (0.6 = 600 us at 1 kHz, 300 us at 2 kHz) for a frame of each input not yet heard from in this
  # period (stamped after the period's start on the grid), then runs with what it has. Without it (phase
  # 300, no wait) a simulator that sent late made the cycle run on last period's frames: sensor-to-command
  # p99 ~1.1 ms (README). phase + wait must stay below the period (checked); the cycle's compute time
  # includes the wait. 0: never wait.
  input_wait_periods: 0.6
  # The first part of the wait polls the bus (non-blocking receives) instead of sleeping in select():
  # the frames are used as they land, without a second wake-up latency (p99 ~70-100 us here). 150 us
  # covers the usual arrival for a few % of CPU; the rest of the wait blocks. Only with RT priority
  # (else a warning and 0: polling at normal priority would starve the simulator). 0: block at once.
  input_poll_us: 150.0

realtime:
  # Each item degrades to a warning where not permitted (no root / CAP_SYS_NICE / memlock limit).
  # 1..99 requests SCHED_FIFO at that priority (0 leaves the default scheduler). 80 as cyclictest
  # -p 80 (DESIGN §6); the simulator runs at 70 on the other CPU (config/sim.yaml).
  sched_fifo_priority: 80
  cpu_affinity: [1]             # pins the daemon to CPU 1; [] leaves the affinity alone
  mlockall: false               # MCL_CURRENT | MCL_FUTURE
  gc_freeze: true               # gc.freeze() after start-up: start-up objects never scanned again
  gc_disable: true              # no collector pauses in the loop (the cycle creates no reference cycles)

ecu:
  inputs:                       # exactly the frames the controller reads; timeout from the frame's bus timestamp
    BODY_ACC: {timeout_periods: 3.0}      # x GenMsgCycleTime (1 ms) = 3 ms
    WHEEL_NODE: {timeout_periods: 3.0}
    ACT_DRIVE: {timeout_periods: 3.0}
  validity:                     # opendbc CANParser-style hysteresis (daemon/validity.py)
    error_limit: 5              # faults (CRC, counter, range, format, time) that latch an input invalid
    error_recover_level: 0      # latched until clean frames bring the count back down to this
    max_delta_counter: 1        # alive-counter step accepted; 1 = any lost or repeated frame is a fault
    future_tolerance_s: 0.0005  # a frame may carry a timestamp this much after the cycle time
  state:                        # daemon/state.py; cycles at rate_hz
    # Simulator dies: inputs time out after 3 ms, DEGRADED (zero speed) at the next cycle, SAFE
    # 4 cycles later: SAFE <= ~8 ms after the last frame, i.e. < 10 ms after the first missed deadline.
    safe_after_cycles: 5        # N: the N-th cycle in DEGRADED without recovery enters SAFE (latched)
    degraded_recover_cycles: 2  # R: DEGRADED -> ACTIVE (controller resumed, no reset) after R valid cycles
    recover_debounce_cycles: 100   # M: SAFE -> ACTIVE (controller reset) after M valid cycles (100 ms)
    init_debounce_cycles: 10    # I: INIT -> ACTIVE (controller reset) after I valid cycles at start-up (10 ms)
  supervisor:                   # daemon/supervisor.py: who holds its SL with a corner whose inputs are invalid
    # corner | axle | vehicle. Measured (`bench/bench_fault_policy.py`: FL's corner frame silent from
    # 1.8 s on the bump, from 5 s on 20 s of road B, SIL): worst body angle beyond the passive car's,
    # vehicle 0.06 deg, axle 0.15 deg (road B pitch 0.55 vs 0.39 deg passive), corner 0.32 deg (road B
    # roll 0.32 deg, roll acceleration peak 2.4 rad/s^2 against 0.13 under vehicle); comfort is the
    # price: bump CM acceleration RMS ratio 1.02 (vehicle), 0.72 (axle), 0.59 (corner). vehicle: the
    # car falls back to the passive car as a whole, no roll or pitch it would not have without SAVGS.
    # A one-corner network (the quarter car) is the same under every policy.
    fault_domain: vehicle
  command:
    exo_angle_deg: 90.0         # exogenous SL angle command theta_SL^(e) sent in SlAngleCmd_rad
    drive_fault_is_invalid: true   # ACT_DRIVE.DriveFault = 1 makes the inputs invalid (zero speed, then SAFE)

timing:                         # daemon/timing.py
  histogram_max_us: 20000       # 1 us bins up to 20 ms, then an overflow bin (max kept exactly)
  bin_us: 1
  miss_threshold_us: 500.0      # a wake-up later than this is a miss (issue 5: misses > 500 us per million)
  status_window_cycles: 1000    # SAVGS_STATUS timing figures cover the last completed 1 s window
  status_bin_us: 10             # = DBC scale of WakeLateP99_us / SensorToCmdP99_us
  status_max_us: 2550           # = DBC max of WakeLateP99_us / SensorToCmdP99_us
  trace_cycles: 0               # per-cycle trace of the first N cycles in the histogram file (bench); 0: off

paths:                          # written atomically on exit
  timing_histogram: out/daemon_timing.json
  summary: out/daemon_summary.json

service:                        # under systemd Type=notify (daemon/service.py, deploy/systemd/savgs-ecu.service)
  # WATCHDOG=1 from the loop every this fraction of WatchdogSec: sd_watchdog_enabled(3) asks for < 1/2;
  # 1/4 still holds after one dropped ping plus one long cycle.
  watchdog_ping_fraction: 0.25
