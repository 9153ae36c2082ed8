# SAVGS motor-gearbox actuator at the SL pivot (paper §3.4, Table A.4; Arana et al. 2015).
# Output-side quantities unless the name says motor. Values the paper does not give are
# choices; the reason is on the line.

gear_ratio: 40.0                     # Table A.4, epicyclic
rotor_inertia_kg_m2: 2.0e-4          # typical 1.5 kW PMSM rotor; x 40^2 = 0.32 kg m^2 at the SL
link_inertia_kg_m2: 0.002            # SL + gearbox output stage (small beside the rotor)
gearbox_viscous_n_m_s_rad: 0.2       # output-side viscous loss of the epicyclic stage
torque_constant_n_m_a: 0.128         # motor side; 205 Nm / 40 = 5.1 Nm at 40 A peak
# Equivalent winding resistance (copper loss = R i^2). 0.19 ohm: ~300 W of copper loss at peak
# torque and ~40 W holding the nominal 73 N m SD load at 90 deg, which is where the paper's
# 89-141 W average road powers start from.
winding_resistance_ohm: 0.19
max_output_speed_rpm: 137.0          # Table A.4: no-load speed set by the DC-bus voltage
# Limit sets (§4.2): "peak" = short-time capability, "continuous" = conservative.
limit_sets:
  peak:
    torque_n_m: 205.0                # Table A.4
    power_w: 1500.0                  # §4.2.1, Fig. 19 (P_max = 1.5 kW)
  continuous:
    # Not given. Half the peak torque, the usual PMSM continuous/peak ratio; it holds the
    # nominal static SD load (73 N m at 90 deg) with a small margin, so that on rough roads the
    # SL can be pushed back as §4.2.2 describes.
    torque_n_m: 100.0
    power_w: 500.0                   # §4.2.1 (conservative 500 W)
# Inner loops (drive firmware): position P loop on the integrated speed command, PI speed loop.
# The position gain sets the small-signal corner of eq. 17 (17.8 Hz); the speed loop is ~8x
# faster so it barely shifts it. The larger-amplitude roll-off of Fig. 12 comes from the
# torque, speed and power limits, not from any filter.
speed_loop_bandwidth_hz: 150.0
speed_loop_integral_ratio: 0.2       # PI zero at 0.2 x bandwidth
position_loop_gain_1_s: 100.0        # tuned in test_actuator.py to a -3 dB corner at 17.8 Hz
max_following_error_rad: 0.35        # reference clamped to within 20 deg of the SL (anti-windup)
# The speed loop's reference is limited below the 137 rpm no-load speed so that the speed
# overshoot of a torque-limited loop (measured ~3 % with peak limits) stays under it.
speed_reference_fraction: 0.95
# §4.2.1 presents regeneration as a potential of the SAVGS, not a feature of the actuator
# studied: braking energy goes to the drive's brake chopper, the battery supplies only the
# positive electrical power. true = credit regenerated energy to the battery.
regenerative: false
