# Grand Tourer of the paper (Table A.4) with the SAVGS single link, one entry per axle corner.
# Frame: the paper's chassis frame (§2.1): y' lateral towards the wheel, z DOWN, metres.
# Every value the paper does not give is a choice; its reason is on the line.

gravity_m_s2: 9.81
total_mass_kg: 1525.0            # Table A.4
sprung_mass_kg: 1325.0           # Table A.4
linear_damping_n_s_m: 9940.0     # §2.2.1: best linear fit of the nonlinear damper, AT THE DAMPER (DESIGN §3)

corners:
  rear:
    axle_weight_fraction: 0.57   # Table A.4 (43/57)
    # Unsprung mass is not given. (1525 - 1325) kg split 43/57 like the weights gives 57 kg per
    # rear corner, and then the nominal tyre load is exactly 1525*9.81*0.57/2 = 4264 N, the load
    # the paper's 2132 N load transfer is 50 % of (§4.2.1).
    unsprung_mass_kg: 57.0
    spring_stiffness_n_m: 158000.0     # Table A.4, at the spring (R^2 k gives the 1.8 Hz body mode)
    tyre_stiffness_n_m: 275000.0       # Table A.4
    # Not given. 150 N s/m is a typical radial damping of a car tyre; DESIGN §4: gamma ~3.6-3.8
    # needs 100-200 N s/m (0 sends it to ~18).
    tyre_damping_n_s_m: 150.0
    sl_length_m: 0.011                 # Table A.4
    nominal_offset_deg: 90.0           # §2.2.3: Δθ_SL^(ne) = 90 deg; passive car = SL locked here
    # SL operating range from θ_SL^(min) (§2.3: 0-30 deg margins; Fig. 19 saturates at ~160 deg).
    sl_range_deg: [20.0, 160.0]
    max_travel_m: 0.10                 # kinematics must close over ±this wheel travel (validated)
    # Hardpoints, nominal equilibrium (not given by the paper). Chosen as a plain GT rear double
    # wishbone, with E and G placed so that R_SD = 0.56 (Table A.4) and dR_SD/dz_H ≈ +0.43 /m,
    # which gives the ~4 % alpha band over ±50 mm of Fig. 9 and a k_eq 5 % below k R^2.
    hardpoints:
      lower_inner_a: [0.30, 0.10]
      lower_outer_b: [0.72, 0.12]
      upper_inner_c: [0.40, -0.20]
      upper_outer_d: [0.70, -0.19]
      wheel_centre_w: [0.78, 0.0]
      sd_lower_e: [0.5393, 0.1114]     # on the lower wishbone
      sl_pivot_g: [0.6178, -0.2808]    # SD ~0.40 m long, leaning ~11 deg outwards
    # Nonlinear damper, force at the damper (compression positive) against compression speed.
    # §2.2.1 gives only the low-speed compression slope 24240 N s/m (rebound low-speed taken
    # equal). The knees and high-speed slopes are chosen (digressive valves, rebound firmer than
    # bump at speed, as usual) so that the PSD fit of §2.2.1 gives ~9900 N s/m (paper: 9940,
    # test_damper_fit.py), which also keeps the passive bump peak at 7.1 m/s² (paper: 7.4).
    damper:
      compression_low_n_s_m: 24240.0
      compression_knee_m_s: 0.02
      compression_high_n_s_m: 3000.0
      rebound_low_n_s_m: 24240.0
      rebound_knee_m_s: 0.02
      rebound_high_n_s_m: 6000.0
  front:
    axle_weight_fraction: 0.43
    unsprung_mass_kg: 43.0             # same 43/57 split of the 200 kg
    spring_stiffness_n_m: 92000.0      # Table A.4
    tyre_stiffness_n_m: 275000.0
    tyre_damping_n_s_m: 150.0
    sl_length_m: 0.015                 # Table A.4
    nominal_offset_deg: 90.0
    sl_range_deg: [20.0, 160.0]
    max_travel_m: 0.10
    # Same topology as the rear, E moved outwards so that R_SD = 0.60 (Table A.4).
    hardpoints:
      lower_inner_a: [0.30, 0.10]
      lower_outer_b: [0.72, 0.12]
      upper_inner_c: [0.40, -0.20]
      upper_outer_d: [0.70, -0.19]
      wheel_centre_w: [0.78, 0.0]
      sd_lower_e: [0.5569, 0.1122]
      sl_pivot_g: [0.6354, -0.2800]
    # Front damper (not given: §2.2.1 gives the rear's only). The rear map scaled by 0.615, the
    # factor that gives the front body mode the rear's damping ratio at every slope of the map
    # (c R_SD^2 / 2 sqrt(k_eq m_s): 0.371 with the 9940 N s/m fit), the usual rule of equal
    # front/rear ride damping ratios. The rear map unscaled at the front's larger R_SD (0.60) on the
    # lighter corner (285 kg) gives 0.603, an over-damped front on which the SAVGS gains far less
    # than at the rear (front quarter-car bump z̈_s RMS ratio 0.613 with the rear map, 0.460 with this
    # one; README, The full car), where §4.3 reports similar front and rear gains (Fig. 25).
    damper:
      compression_low_n_s_m: 14912.0
      compression_knee_m_s: 0.02
      compression_high_n_s_m: 1845.5
      rebound_low_n_s_m: 14912.0
      rebound_knee_m_s: 0.02
      rebound_high_n_s_m: 3691.0
    # §2.2.1's best linear fit of this front map (savgs.damper_fit, roads A-C, 60 s: 5369 N s/m; the
    # same fit of the rear map gives 9855 against the paper's 9940). The fit does not scale with the
    # map (knees fixed), so the linear front is damped at 0.33 against the rear's 0.37.
    linear_damping_n_s_m: 5369.0
