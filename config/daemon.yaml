# The ECU daemon (daemon/, `savgs daemon`): rate, scheduling, RT setup, input validity,
# state machine, command limits, telemetry. DESIGN.md §5-§6, issues 4 and 5.
# Read by daemon.main.load_daemon_config; every field is checked (file and field named on error).

max_frames_per_cycle: 64        # frames drained per cycle at most (bounds the cycle under a flood; the rest waits)
# The wire contract (frames and signals per corner, and the DBC): a path relative to this file, or
# null for the shipped config/network.yaml. The control rate is set there, once: the GenMsgCycleTime
# of the command frames (1 ms = 1 kHz in dbc/savgs.dbc); the controller artifact must match it.
network: null

# The firmware build the ECU runs (daemon/firmware.py): python = the Python step and the cantools codec
# (the reference; needs no compiler); c = the C step generated from the same artifact and the C codec from
# cantools generate_c_source, both built by `make venv` (cffi; gcc) and held equal to the Python ones by tests.
# Default python: it runs on every machine the project installs on, while c refuses to start where the
# extensions were not built (no compiler) or are stale; choose c for speed where they are built
# (replay, timing: bench/README.md).
firmware: python

control_law:
  # "module:function" called once per corner as function(axle=..., **args) -> object with
  # reset()/step()/max_speed_rad_s (daemon.corner.ControlLaw). null: the firmware build's own
  # (python: firmware_model.step:load_control_law, c: firmware_model.c_law:load_c_control_law).
  factory: null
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
  validity:                     # opendbc CANParser-style hysteresis (daemon/inputs.py)
    error_limit: 5              # faulty frames (CRC, counter, range, format, time, rate, rejected plausibility) that latch an input invalid
    error_recover_level: 0      # latched until clean cycles (one decrement each) bring the count back down to this
    max_delta_counter: 1        # alive-counter step accepted; 1 = any lost or repeated frame is a fault
    future_tolerance_s: 0.0005  # a frame may carry a timestamp this much after the cycle time
    # Rate budget per input ID (dbc.e2e.FrameRateCheck): one frame per GenMsgCycleTime refills the
    # bucket up to this many frames. 8: the simulator sends the frames it missed at once after a
    # late wake-up (sim_bridge/realtime.py); stalls up to 8 periods (p99.9 ~3 ms here, DESIGN §6)
    # are no rate fault, while a second sender at 3x drains the bucket in 3 cycles, at 10x in 1.
    rate_burst_frames: 8.0
  own_frames:                   # daemon/ownframes.py: SAVGS_CMD/STATUS/DIAG the ECU did not send = masquerade
    # Echoing buses (udp_multicast) only: echoes of one ID expected at most. The echo of a send comes
    # back before the next cycle's drain; 4 covers a drain that stopped at max_frames_per_cycle for 3
    # cycles, and lets a lost echo open the door for no more than 4 foreign frames.
    echo_window_frames: 4
  plausibility:                 # daemon/plausibility.py: per signal role of config/network.yaml, every corner
    sl_angle_rad:               # the encoder angle (Δθ_SL from θ_SL^(min))
      # vehicle.yaml sl_range_deg [20, 160] deg widened by 10 deg each side: the SD pushes the SL past
      # the operating range under the torque limit (to 12 deg on road C, README), not past 10 / 170.
      min: 0.17453292519943295  # 10 deg
      max: 2.9670597283903604   # 170 deg
      # The link cannot move faster than its drive: 137 rpm = 14.35 rad/s (actuator.yaml), x1.4 for the
      # speed overshoot (~3 %) and the 200 Hz sensor filter's lag; between two 1 ms frames 20 mrad.
      max_rate_per_s: 20.0
      # Per-frame noise allowance: the encoder's sigma is 3.3 mrad (sensors.yaml), the difference of two
      # samples 4.7 mrad: 35 mrad is 7.4 of those sigmas plus one 0.1 mrad code.
      rate_tolerance: 0.035
      reaction: reject
      reason: "an angle outside the SL's travel, or one the link cannot reach from the last, is a broken encoder or a forged frame: never used (0 rad drove the command to the clamp)"
    enabled:                    # ACT_DRIVE.DriveEnabled
      bad_value: 0.0
      reaction: degrade
      reason: "the power stage is off: the drive does not follow the command, so the corner holds (zero speed) until it is back"
    over_temp:                  # ACT_DRIVE.OverTemp
      bad_value: 1.0
      reaction: degrade
      reason: "the drive derates: zero speed lets it cool and the SL holds (the passive car) instead of a half-followed command"
  state:                        # daemon/state.py; cycles at rate_hz
    # Simulator dies: inputs time out after 3 ms, DEGRADED (zero speed) at the next cycle, SAFE
    # 4 cycles later: SAFE <= ~8 ms after the last frame, i.e. < 10 ms after the first missed deadline.
    # A faulty frame alone does not degrade: it is never used, the input keeps its last good value
    # until the timeout or until error_limit faults latch it (README, "Input faults").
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
    # The command's slew limit is the SL's acceleration at this limit set's torque (actuator.yaml):
    # 205 N m / (40^2 x 2e-4 + 0.002) kg m^2 = 637 rad/s^2, 0.64 rad/s per 1 ms cycle. Peak, not
    # continuous: the peak torque is what the drive can give for a short change; a faster change
    # of the command is one the drive cannot follow.
    slew_limit_set: peak
    actuator: null              # null: the shipped config/actuator.yaml

timing:                         # daemon/timing.py
  histogram_max_us: 20000       # 1 us bins up to 20 ms, then an overflow bin (max kept exactly)
  bin_us: 1
  miss_threshold_us: 500.0      # a wake-up later than this is a miss (issue 5: misses > 500 us per million)
  status_window_cycles: 1000    # SAVGS_STATUS timing figures cover the last completed 1 s window
  status_bin_us: 10             # = DBC scale of WakeLateP99_us / SensorToCmdP99_us
  status_max_us: 2550           # = DBC max of WakeLateP99_us / SensorToCmdP99_us
  trace_cycles: 0               # per-cycle trace of the first N cycles in the histogram file (bench); 0: off

diagnostics:                    # UDS server (ISO 14229-1) over ISO-TP (ISO 15765-2): daemon/diagnostics/, README "Diagnostics"
  enabled: true
  # auto: a child process (own interpreter lock: the frames it filters never delay the loop), a thread on the
  # in-process virtual bus (which a child cannot reach); thread | process force one.
  host: auto
  physical_request_id: 0x7E0    # tester -> ECU: the first ECU's physical request ID of ISO 15765-4 (OBD range)
  physical_response_id: 0x7E8   # ECU -> tester: request ID + 8 (ISO 15765-4)
  functional_request_id: 0x7DF  # tester -> all ECUs (ISO 15765-4 functional ID)
  publish_period_cycles: 10     # the loop hands its state to the server every 10 cycles (10 ms at 1 kHz): a tester
                                # polls at <= 10 Hz, and a calibration write waits at most this long for its cycle boundary
  dtc_eval_period_s: 0.05       # DTC tests over the last snapshot pair (cumulative counters: no event is missed)
  p2_server_ms: 50              # ISO 14229-2 default P2server
  p2_star_server_ms: 5000       # ISO 14229-2 default P2*server (after a 0x78 response pending)
  s3_server_s: 5.0              # ISO 14229-2 S3server: a non-default session ends 5 s after the last request
  apply_timeout_s: 2.0          # a calibration write not applied by the loop within this time gets NRC 0x22
  dtc_base: 0x5A00              # 2-byte DTC code base: chassis C1A00 (daemon/diagnostics/dtc.py numbering)
  isotp:                        # can-isotp TransportLayer parameters
    tx_padding: 0xCC            # classic CAN frames padded to 8 bytes (ISO 15765-4 requires DLC 8)
    blocksize: 0                # flow control: the tester may send all consecutive frames without waiting
    stmin: 0                    # no minimum separation between consecutive frames we receive
  identification:
    part_number: SAVGS-ECU-0001   # 0xF187 sparePartNumber
    serial_number: HIL-0001       # 0xF18C ECUSerialNumber: per unit
  dids:                         # ISO 14229-1 annex C numbers for identification, 0xFD00.. (vehicle manufacturer
    part_number: 0xF187         # specific range) for the project's own
    software_version: 0xF189
    serial_number: 0xF18C
    controller_sha256: 0xFD00
    config_sha256: 0xFD01
    ecu_state: 0xFD02
    timing_p99: 0xFD03
    fault_counters: 0xFD04
    cal_exo_angle: 0xFD10
    cal_safe_after_cycles: 0xFD11
    cal_degraded_recover_cycles: 0xFD12
    cal_recover_debounce_cycles: 0xFD13
    cal_init_debounce_cycles: 0xFD14
  security:                     # SecurityAccess level 1 guards every WriteDataByIdentifier
    key_file: null              # hex secret; null: config/diagnostics_dev.key (development only: replace per unit)
    seed_bytes: 4
    key_bytes: 4                # key = HMAC-SHA256(secret, seed)[:4]
    max_attempts: 3             # invalid keys in a row before the lockout
    lockout_s: 10.0             # ISO 14229-1 requiredTimeDelay after the attempts are exceeded
  calibration:
    exo_angle_min_deg: 20.0     # the SL operating range, 20..160 deg (config/vehicle.yaml sl_range_deg)
    exo_angle_max_deg: 160.0
    max_debounce_cycles: 10000  # 10 s at 1 kHz: longer debounces would leave a fault unseen too long
  store:                        # the ECU's non-volatile memory, written atomically (relative to the working directory)
    dtc_memory: out/diagnostics/dtc_memory.json
    calibration: out/diagnostics/calibration.json

paths:                          # written atomically on exit
  timing_histogram: out/daemon_timing.json
  summary: out/daemon_summary.json

service:                        # under systemd Type=notify (daemon/service.py, deploy/systemd/savgs-ecu.service)
  # WATCHDOG=1 from the loop every this fraction of WatchdogSec: sd_watchdog_enabled(3) asks for < 1/2;
  # 1/4 still holds after one dropped ping plus one long cycle.
  watchdog_ping_fraction: 0.25
