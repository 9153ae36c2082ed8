# H-infinity controller of the SAVGS rear corner (paper §3, Fig. 13) and its discretisation.
# Read by firmware_model.hinf.HinfConfig (section "hinf") and firmware_model.discretise
# .DiscretisationConfig (section "discretisation"); the corner itself comes from config/vehicle.yaml.

hinf:
  input_weights:                     # W_w, eq. 20: maximum expected exogenous inputs
    zlin_command_m: 0.02             # W_w1: exogenous z_lin^e command
    road_velocity_m_s: 0.25          # W_w2: road velocity ż_r
    load_force_n: 1000.0             # W_w3: load-transfer force F_zs
  output_weights:                    # W_z, eq. 22: 1/DC gain = maximum expected output
    tracking_gain_per_s: 285.7142857142857   # W_z1 = (1/0.0035)/s; integrator shared with M
    sprung_acceleration: {gain: 1.1111111111111112, pole_hz: 10.0}   # W_z2 = (1/0.9)/(s/(2π10)+1)
    tyre_deflection: {gain: 200.0, pole_hz: 5.0}                     # W_z3 = (1/0.005)/(s/(2π5)+1)
    actuator_displacement: {gain: 1.0}                               # W_z4 = 1, on z_lin
    actuator_command: {gain: 10.0, zero_hz: 15.0, pole_hz: 100.0}    # W_z5 on u (DESIGN §4): 10 → ~67 (§3.6.2)
  tracking_weight_realisation: lag_after_m   # W_z1 = g/(s/ω_M+1)·M: 11-state plant, K 12 states (paper §3.6.2);
                                   # shared_integrator (z1 = g·x_M) gives K 11 states, same gamma and K(jω)
  reading:                           # how §3 is read where the print admits more than one reading
    # (savgs readings measures each alternative on Table 1 and against the §3.6.2 SVD statements;
    # the printed reading is the only one that agrees with all of them, so it is the one shipped)
    input_weight_targets: [zlin_command, road_velocity, load_force]   # W_w1..3 in eq. 12's order
    load_force_scale: 1.0            # W_w3 in N of eq. 7's F_zs (per corner, as the 2132 N event)
    load_force_entry: sprung_mass    # eq. 7's F_zs column: 1/m_s on the body only (inertial load)
    tyre_damping_n_s_m: null         # null: the vehicle's c_f (config/vehicle.yaml) in the synthesis model
  in_loop_zero_hz: 1.0               # M = (s/(2π·1)+1)/s, eq. 21
  actuator_bandwidth_hz: 17.8        # P_IL = 1/(s/(2π·17.8)+1), eq. 17 (small-amplitude fit, Fig. 12)
  regularisation:                    # not in the paper: makes D21 full row rank and z_lin reachable from w
    # Sensor-noise inputs at the §4.1 σ (spec/3), the measurement errors §3.1 says the paper's
    # first syntheses carried. Their size sets the slowest closed-loop poles (-0.0054 rad/s at 1 %
    # of spec, -0.18 here): at 1 % the controller integrates the accelerometers down to 1e-3 rad/s
    # and the SL stays ~5 deg off its command after the bump. gamma hardly moves (3.64 -> 3.71).
    fraction: 0.3333333333333333
    # Actuator input disturbance: 0.2 of the maximum equivalent speed, Fig. 12's largest amplitude
    # A_3 = 0.2, up to which the paper shows the real inner loop departing from eq. 17 (the mismatch
    # this input stands for). Measured (savgs readings, rear; 1 % / 6 % (A_2) / 20 % / 33 %): SL back
    # within 1 deg after the bump in 7.2 / 3.6 / 1.6 / 1.5 s; Table 1 bump 0.467 / 0.474 / 0.489 /
    # 0.503; Table 2 z̈_s RMS road B 0.854 / 0.855 / 0.858 / 0.861, road C 0.849 / 0.859 / 0.857 /
    # 0.859 (1 % on both inputs, the former default: B 0.850, C 0.852, the SL never back).
    actuator_fraction: 0.2
    zs_acc_spec_m_s2: 0.15           # §4.1 sprung accelerometer spec (3 sigma)
    zu_acc_spec_m_s2: 0.30           # §4.1 unsprung accelerometer spec (3 sigma)
    lvdt_spec_m: 0.001               # §4.1 displacement spec (3 sigma); Δl̇_s is its derivative ...
    lvdt_derivative_bandwidth_hz: 200.0   # ... taken over the 200 Hz measurement filter bandwidth (§4.1)
    max_equivalent_speed_m_s: 0.28   # 137 rpm (Table A.4) = 14.3 rad/s × alpha 19.6 mm/rad (DESIGN §3)
  bisection:                         # DESIGN §4: own bisection with sb10fd, never control.hinfsyn
    gamma_start: 10.0                # first trial; grown by growth_factor until accepted
    gamma_max: 10000.0               # give up above this
    growth_factor: 2.0               # bracket growth/shrink per step
    rel_tol: 0.001                   # stop when gamma_hi/gamma_lo - 1 <= rel_tol
    max_trials: 80                   # hard cap on sb10fd calls
    synthesis_factor: 1.07           # final controller at 1.07 × best accepted gamma (DESIGN §4: 1.05–1.1)
    call_timeout_s: 30.0             # per sb10fd call; a singular plant can spin > 10 min
    slycot_tol: 1.0e-8               # sb10fd rcond tolerance (its default is sqrt(eps) ≈ 1.5e-8)
  norm_check:                        # independent closed-loop check before a gamma is accepted
    omega_min_rad_s: 1.0e-3
    omega_max_rad_s: 1.0e+5          # well past the fastest closed-loop pole (~440 Hz)
    grid_points: 3000                # dense log grid (plus ω = 0 and ω = ∞)
    refine_peaks: 4                  # local maxima refined
    refine_points: 60                # points per refinement round between the grid neighbours
    refine_rounds: 3
    stability_margin_rad_s: 1.0e-9   # closed-loop poles must satisfy Re < -margin
  rank_check:                        # solvability assumptions checked before calling slycot
    omega_min_rad_s: 1.0e-3
    omega_max_rad_s: 1.0e+5
    grid_points: 400                 # plus ω = 0
    rel_tol: 1.0e-12                 # σ_min/σ_max below this = rank deficient: exact (structural) loss
                                     # shows as ~1e-16; fraction 1e-4 regularisation still gives ~1e-9
  analysis:                          # frequency grid of the SVD (Fig. 14–16) and Bode (Fig. 17–18) data
    freq_min_hz: 0.01
    freq_max_hz: 1000.0
    points: 500
    attenuation_check_hz: 2.0        # road→sprung acceleration check near the sprung-mass resonance (§3.6.2)

discretisation:
  # The rate is the DBC's control rate (dbc/savgs.dbc: 1 ms command frames = 1 kHz), set there once.
  # Tustin is 5 % off at 100 Hz at 1 kHz, 19 % at 500 Hz (DESIGN §4).
  check_frequency_hz: 100.0          # where the Tustin vs continuous response error is reported
