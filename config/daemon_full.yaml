# The ECU daemon for the full car (`savgs daemon --daemon-config config/daemon_full.yaml`): one
# daemon, all four corners in one cycle, on the CAN FD vehicle network. A merge patch (RFC 7386)
# over config/daemon.yaml: everything not given here (scheduler, RT setup, validity, state machine,
# supervisor, timing) is daemon.yaml's, with its reasons there.
base: daemon.yaml

network: network_full.yaml      # four corners, their corner-unit frames and the one SAVGS_CMD (dbc/savgs_fd.dbc)

# The control laws: control_law.factory of daemon.yaml, called once per corner with that corner's
# axle: out/controller_front.json for FL/FR, out/controller.json for RL/RR (firmware_model.step
# DEFAULT_ARTIFACTS), each refused if stale.

ecu:
  inputs:                       # exactly the frames the ECU reads: one corner unit per corner
    BODY_ACC: null              # (the quarter car's frames of daemon.yaml removed)
    WHEEL_NODE: null
    ACT_DRIVE: null
    CORNER_FL: {timeout_periods: 3.0}     # x GenMsgCycleTime (1 ms) = 3 ms, as the quarter car's
    CORNER_FR: {timeout_periods: 3.0}
    CORNER_RL: {timeout_periods: 3.0}
    CORNER_RR: {timeout_periods: 3.0}
  command:
    drive_fault_is_invalid: true   # CORNER_xx.DriveFault = 1 makes that corner's inputs invalid

paths:
  timing_histogram: out/daemon_full_timing.json
  summary: out/daemon_full_summary.json
