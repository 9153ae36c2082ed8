# When the run summary of `savgs simulate` / `savgs demo` says a figure measures the ECU's fail-safe
# rather than the control law (savgs/run_check.py). The ECU's states are counted over the commands the
# drive applied while the scenario ran (the Mode signal of each SAVGS_CMD, from the simulator's ground
# truth), so the daemon's wait for the simulator and its fall to SAFE after the simulator stopped do not
# count. A run over any limit is still reported; its text and JSON say why it is flagged.
# Read by savgs.run_check.load_run_check_limits; every field is checked (file and field named on error).

# DEGRADED commands zero speed with the controller frozen; it lasts at most safe_after_cycles - 1 = 4 cycles
# before ACTIVE (controller resumed, no reset) or SAFE. A HIL bump run here with 4 DEGRADED cycles in the
# scenario gave z_s RMS ratio 0.5015 against SIL's 0.5030: a few are the control with short gaps; more than
# two such episodes and the figure mixes in the fail-safe.
max_degraded_cycles: 8
max_safe_cycles: 0              # SAFE commands zero speed, latched >= 100 cycles: the car is the passive suspension
# INIT -> ACTIVE takes init_debounce_cycles = 10 valid cycles (config/daemon.yaml); twice that means the
# first inputs were late or invalid and the controller started after the scenario did.
max_init_cycles: 20
# Control cycles of the scenario for which the drive applied no command (the daemon stalled or skipped
# deadlines, or the command was lost): the drive held the previous speed. 1 % of a 6 s bump is 60 cycles,
# ten times the 6 that the HIL bump run above lost.
max_cycles_without_command_percent: 1.0
max_watchdog_trips: 0           # the drive's watchdog stopped the SL (commands stopped): the drive's fail-safe
# Daemon cycles that overran their period (each skips at least one deadline), per million cycles of the whole
# daemon run. 1 % as above; the HIL bump run above overran in 0.17 % of its cycles.
max_overruns_per_million: 10000.0
