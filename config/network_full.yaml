# The full-car vehicle network (the paper's §4.3 car: four SAVGS corners) as the ECU and the
# simulator see it: which DBC and bus, and which frame and signal carries each corner's inputs
# and outputs (DESIGN.md §2: corners are data, not code; roles as in config/network.yaml).
# Read by dbc/contract.py and checked against the DBC (every frame and signal must exist).
#
# The network (dbc/savgs_fd.dbc, measured by `savgs busload --vehicle full`):
# - One CAN FD bus at 1 Mbit/s arbitration / 5 Mbit/s data with bit-rate switch (bus_full.yaml):
#   42.3 % worst case. An FD frame's arbitration phase, CRC delimiter, ACK, EOF and IFS (34 bits
#   worst case) run at the nominal rate whatever its length: 34 us at 1 Mbit/s, 68 us at
#   500 kbit/s. With one frame per node per 1 ms cycle that fixed cost decides. Worst-case loads
#   of the alternatives (dbc.busload.fd_frame_bits_worst_case, same frame contents, 4 SecOC bytes):
#     separate body, wheel and drive nodes, one bus:      68.5 % at 1/5 Mbit/s, 154 % at 0.5/2
#     the same, one bus per axle (body node on one):      41.0 % at 1/5 Mbit/s,  92 % at 0.5/2
#     corner units, one bus per axle:                     24.2 % at 1/5 Mbit/s,  55 % at 0.5/2
#     corner units, one bus, one command frame per axle:  47.8 % at 1/5 Mbit/s, 109 % at 0.5/2
#   so SAE J2284-4's 500 kbit/s / 2 Mbit/s carries none of them under 50 %. One bus, not two:
#   the ECU reads one bus (one receive path, one clock for every corner's inputs) and the margin
#   to 50 % is still 7.8 points.
# - One node per corner, the corner unit: the SAVGS drive is mounted on the body at its corner,
#   so its board carries the corner's sprung-mass accelerometer; the wheel-centre accelerometer
#   and the LVDT are wired to it; it reads its own encoder. One 20-byte frame per corner instead
#   of three (body, wheel, drive) saves 2 x 34 us of fixed cost per corner per cycle, and loses
#   no fault isolation the ECU uses: a corner with a silent drive is faulty whatever its sensors
#   say, so the unit of validity is the corner either way.
# - One command frame for all four corners (24 bytes): one fixed cost instead of two (one per
#   axle: 2 x 72.6 us against 89.6 us a cycle, 5.6 % of the bus), and the four commands of one
#   cycle arrive together. The cost: a lost command frame holds all four drives for a cycle
#   (their timeout and counter checks), not one axle.
# - Command and corner frames reserve 4 bytes for a SecOC-style authenticator (the DBC's
#   SecOCReserved* attributes): AUTOSAR SecOC profile 1, an 8-bit truncated freshness value and
#   a 24-bit truncated CMAC. Why that much: an 8-bit freshness value wraps every 256 ms at 1 kHz,
#   far longer than the few-ms timeout after which a receiver resynchronises anyway; a 24-bit
#   MAC makes a blind forgery succeed once in 2^24 tries, and every failed try is a frame the
#   ECU rejects and reacts to (SAFE within a few cycles), so online guessing is bounded by the
#   fault reaction, not by the MAC length. The corner frame's 2 padding bytes (FD length 20)
#   would let the MAC grow to 40 bits at no extra bus time; the command frame has none spare.
# - The status frame carries the vehicle state, each corner's state, each corner frame's
#   seven fault bits and the ECU's four own causes (10 ms, 16 bytes).

dbc: savgs_fd.dbc               # relative to the dbc package (dbc/savgs_fd.dbc)
bus: bus_full.yaml              # relative to the config package: CAN FD, 1 / 5 Mbit/s

# SecOC (dbc/secoc.py): SAVGS_CMD and the corner frames carry an 8-bit freshness value and a 24-bit
# AES-128-CMAC in their reserved bytes; the ECU never uses a corner frame, nor a drive a command,
# that fails it (counted, AuthFail bits in SAVGS_STATUS). Remove the section to send the reserved
# bytes as 0 and check nothing.
secoc:
  # One key for the network, shared by the ECU and every corner unit. Relative paths are under the
  # checkout. Development key: `make` creates it (`savgs keygen var/secoc_dev.key`, mode 0600) and
  # it is never committed; a real vehicle provisions its own. A key file readable by group or others
  # is refused.
  key_file: var/secoc_dev.key
  # Freshness value = the time base in ticks (DESIGN.md §6: one host clock in SIL/HIL). 1 ms = the
  # control period: the 8 bits wrap every 256 ms, as the E2E counter does.
  freshness_tick_s: 0.001
  # How far a frame's freshness may be from its bus time: above the simulator's late bursts (up
  # to ecu.validity.rate_burst_frames = 8 periods, config/daemon.yaml) and its scheduling delay,
  # far below the 128 ms the 8 bits can name. A frame delayed longer fails (it would be stale anyway: the inputs
  # time out after 3 ms).
  acceptance_window_s: 0.02

corners:
  FL:
    axle: front                 # design data of config/vehicle.yaml corners.front
    inputs:
      sprung_acc_m_s2: CORNER_FL.SprungAccZ_mps2
      unsprung_acc_m_s2: CORNER_FL.UnsprungAccZ_mps2
      deflection_m: CORNER_FL.SuspDeflection_m
      sl_angle_rad: CORNER_FL.SlAngle_rad
      drive_fault: CORNER_FL.DriveFault
    command:
      mode: SAVGS_CMD.ModeFL
      sl_speed_cmd_rad_s: SAVGS_CMD.SlSpeedCmdFL_radps
      sl_angle_cmd_rad: SAVGS_CMD.SlAngleCmdFL_rad
    drive_status:
      sl_speed_rad_s: CORNER_FL.SlSpeed_radps
      enabled: CORNER_FL.DriveEnabled
      torque_limited: CORNER_FL.TorqueLimited
      power_limited: CORNER_FL.PowerLimited
      speed_limited: CORNER_FL.SpeedLimited
      over_temp: CORNER_FL.OverTemp
  FR:
    axle: front
    inputs:
      sprung_acc_m_s2: CORNER_FR.SprungAccZ_mps2
      unsprung_acc_m_s2: CORNER_FR.UnsprungAccZ_mps2
      deflection_m: CORNER_FR.SuspDeflection_m
      sl_angle_rad: CORNER_FR.SlAngle_rad
      drive_fault: CORNER_FR.DriveFault
    command:
      mode: SAVGS_CMD.ModeFR
      sl_speed_cmd_rad_s: SAVGS_CMD.SlSpeedCmdFR_radps
      sl_angle_cmd_rad: SAVGS_CMD.SlAngleCmdFR_rad
    drive_status:
      sl_speed_rad_s: CORNER_FR.SlSpeed_radps
      enabled: CORNER_FR.DriveEnabled
      torque_limited: CORNER_FR.TorqueLimited
      power_limited: CORNER_FR.PowerLimited
      speed_limited: CORNER_FR.SpeedLimited
      over_temp: CORNER_FR.OverTemp
  RL:
    axle: rear                  # design data of config/vehicle.yaml corners.rear
    inputs:
      sprung_acc_m_s2: CORNER_RL.SprungAccZ_mps2
      unsprung_acc_m_s2: CORNER_RL.UnsprungAccZ_mps2
      deflection_m: CORNER_RL.SuspDeflection_m
      sl_angle_rad: CORNER_RL.SlAngle_rad
      drive_fault: CORNER_RL.DriveFault
    command:
      mode: SAVGS_CMD.ModeRL
      sl_speed_cmd_rad_s: SAVGS_CMD.SlSpeedCmdRL_radps
      sl_angle_cmd_rad: SAVGS_CMD.SlAngleCmdRL_rad
    drive_status:
      sl_speed_rad_s: CORNER_RL.SlSpeed_radps
      enabled: CORNER_RL.DriveEnabled
      torque_limited: CORNER_RL.TorqueLimited
      power_limited: CORNER_RL.PowerLimited
      speed_limited: CORNER_RL.SpeedLimited
      over_temp: CORNER_RL.OverTemp
  RR:
    axle: rear
    inputs:
      sprung_acc_m_s2: CORNER_RR.SprungAccZ_mps2
      unsprung_acc_m_s2: CORNER_RR.UnsprungAccZ_mps2
      deflection_m: CORNER_RR.SuspDeflection_m
      sl_angle_rad: CORNER_RR.SlAngle_rad
      drive_fault: CORNER_RR.DriveFault
    command:
      mode: SAVGS_CMD.ModeRR
      sl_speed_cmd_rad_s: SAVGS_CMD.SlSpeedCmdRR_radps
      sl_angle_cmd_rad: SAVGS_CMD.SlAngleCmdRR_rad
    drive_status:
      sl_speed_rad_s: CORNER_RR.SlSpeed_radps
      enabled: CORNER_RR.DriveEnabled
      torque_limited: CORNER_RR.TorqueLimited
      power_limited: CORNER_RR.PowerLimited
      speed_limited: CORNER_RR.SpeedLimited
      over_temp: CORNER_RR.OverTemp

status:
  frame: SAVGS_STATUS           # the ECU's heartbeat and diagnosis, 10 ms
  state: SAVGS_STATUS.State     # the vehicle: the worst of the four corners
  cmd_clamped: SAVGS_STATUS.CmdClamped
  corner_state:                 # each corner's state
    FL: SAVGS_STATUS.StateFL
    FR: SAVGS_STATUS.StateFR
    RL: SAVGS_STATUS.StateRL
    RR: SAVGS_STATUS.StateRR
  # Fault bits per input frame: <Timeout|CrcFail|CounterFail|RangeFail|FormatFail|RateFail|PlausFail>
  # <suffix>; the ECU's own causes DriveFault, Masquerade, Overrun, OwnStall: all in SAVGS_STATUS
  # (16 bytes; no diagnosis frame needed on FD).
  input_suffix:
    CORNER_FL: FL
    CORNER_FR: FR
    CORNER_RL: RL
    CORNER_RR: RR
