# The vehicle network as the ECU and the simulator see it: which DBC, and which frame and
# signal carries each corner's inputs and outputs (DESIGN.md §2: corners are data, not code).
# Read by dbc/contract.py and checked against the DBC (every frame and signal must exist).
# A reference is "FRAME.Signal". Roles are the firmware's I/O (firmware_model/step.py):
#   inputs:  sprung_acc_m_s2, unsprung_acc_m_s2 (z down, gravity-compensated), deflection_m
#            (LVDT, extension positive), sl_angle_rad (encoder, θ_SL − θ_SL^(min)), drive_fault
#   command: mode (the ECU state of the corner), sl_speed_cmd_rad_s, sl_angle_cmd_rad
#   drive_status (sent by the drive node, read by nobody in the ECU's control path):
#            sl_speed_rad_s, enabled, torque_limited, power_limited, speed_limited, over_temp

dbc: savgs.dbc                  # relative to the dbc package (dbc/savgs.dbc), or an absolute path

corners:
  # The quarter car of the paper is one corner: its main case, the rear (DESIGN.md §3).
  RL:
    axle: rear                  # design data of config/vehicle.yaml corners.rear
    inputs:
      sprung_acc_m_s2: BODY_ACC.SprungAccZ_mps2
      unsprung_acc_m_s2: WHEEL_NODE.UnsprungAccZ_mps2
      deflection_m: WHEEL_NODE.SuspDeflection_m
      sl_angle_rad: ACT_DRIVE.SlAngle_rad
      drive_fault: ACT_DRIVE.DriveFault
    command:
      mode: SAVGS_CMD.Mode
      sl_speed_cmd_rad_s: SAVGS_CMD.SlSpeedCmd_radps
      sl_angle_cmd_rad: SAVGS_CMD.SlAngleCmd_rad
    drive_status:
      sl_speed_rad_s: ACT_DRIVE.SlSpeed_radps
      enabled: ACT_DRIVE.DriveEnabled
      torque_limited: ACT_DRIVE.TorqueLimited
      power_limited: ACT_DRIVE.PowerLimited
      speed_limited: ACT_DRIVE.SpeedLimited
      over_temp: ACT_DRIVE.OverTemp

status:
  frame: SAVGS_STATUS           # the ECU's heartbeat and diagnosis
  state: SAVGS_STATUS.State
  cmd_clamped: SAVGS_STATUS.CmdClamped
  # SAVGS_STATUS has 3 spare bits, the causes below need 13: they go in a second 10 ms frame sent
  # right after it (+0.95 % bus load, 47.3 % worst case).
  diag_frame: SAVGS_DIAG
  # Fault bits per input frame: <Timeout|CrcFail|CounterFail|RangeFail><suffix> in SAVGS_STATUS,
  # <FormatFail|RateFail|PlausFail><suffix> in SAVGS_DIAG; the ECU's own causes (DriveFault,
  # Masquerade, Overrun, OwnStall) in SAVGS_DIAG.
  input_suffix:
    BODY_ACC: BodyAcc
    WHEEL_NODE: Wheel
    ACT_DRIVE: ActDrive
