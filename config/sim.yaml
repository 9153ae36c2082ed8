# Simulator bridge (sim_bridge/node.py, `savgs sim`): the rest of the vehicle as a bus node
# (DESIGN.md §1, §5, §6; issue 4 item 3). Sensor rates, phases and models are in sensors.yaml,
# the frames and cycle times in the DBC, the bus in bus.yaml.

# RK4 step of the plant, s. DESIGN §3: random roads at 100 km/h carry content to ~280 Hz, so
# <= 0.25 ms (4 kHz); the loader refuses a longer step.
plant_step_s: 2.5e-4

# Relative to this file.
files:
  vehicle: vehicle.yaml
  actuator: actuator.yaml
  sensors: sensors.yaml
  scenarios: scenarios.yaml
  network: network.yaml        # the wire contract: the DBC, the corners (their axles) and their signals

# The SL drive's command side.
drive:
  # No valid SAVGS_CMD for this long (from the last valid frame's bus timestamp) -> zero speed,
  # the SAVGS fail-safe (the SL holds its angle). 20 command periods of 1 ms: rides out the
  # 10-15 ms stalls of these VMs (DESIGN §6) without reacting to single lost frames.
  watchdog_timeout_s: 0.02
  # E2E profile 2 receiver: accept an alive-counter step of 1..N (N-1 lost frames in between);
  # a repeated counter is stale, a larger jump is a wrong sequence (rejected, re-synchronised).
  max_delta_counter: 3
  # Modes (DBC SAVGS_CMD.Mode value table) in which the drive follows SlSpeedCmd_radps; in the
  # others it holds its angle (zero speed): the DBC's "holds its angle unless ACTIVE or DEGRADED".
  follow_modes: [ACTIVE, DEGRADED]
  # Spoofed commands (sim_bridge/drive_link.py): more SAVGS_CMD frames than one per 1 ms (the DBC's
  # GenMsgCycleTime) beyond this burst is a second sender. 8: the ECU sends the cycles it owes at
  # once after a stall of up to 8 ms; a second sender at 3x drains it in 3 cycles, at 10x in 1.
  rate_burst_frames: 8.0
  # After a counter or rate fault the drive holds until this many consecutive clean commands: as the
  # ECU's input hysteresis (config/daemon.yaml error_limit 5), an interleaving sender keeps it holding.
  recover_commands: 5

# RT setup of `savgs sim` (HIL; common/rt.py).
realtime:
  # prctl(PR_SET_TIMERSLACK): time.sleep p99 1.5 ms with the default 50 us slack, 252 us with
  # 1 ns on these VMs (DESIGN §6). 0 leaves the default.
  timer_slack_ns: 1
  # gc.freeze() after setup: the collector then never walks the plant's and codec's objects.
  gc_freeze: true
  gc_disable: false             # the node allocates its frames and ground truth: keep the collector
  mlockall: false
  # SCHED_FIFO just below the daemon's (80) and pinned apart from it: on these shared 2-core VMs
  # the default scheduler lets either process stall for several ms, which the daemon rightly
  # treats as a dead sensor (measured: 41 input timeouts in a 6 s bump without, see README).
  # Degrades to a warning where not permitted.
  sched_fifo_priority: 70
  cpu_affinity: [0]

# Wall-clock pacing of `savgs sim`.
pacing:
  # Phase alignment: virtual time 0, and so every sensor sample instant of a node with phase_offset_s
  # 0, on a multiple of the sample period (the DBC's cycle time) on CLOCK_REALTIME from the epoch. The
  # daemon wakes scheduler.phase_us after it (daemon.yaml), as a time-triggered ECU schedule.
  # false starts at once (an arbitrary phase against the daemon).
  align_to_grid: true
