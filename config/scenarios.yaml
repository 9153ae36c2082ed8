# Disturbance scenarios of the paper's §4 (Arana, Evangelou, Dini), read by sim_bridge/scenarios.py.
# Sign convention of everything produced from this file: road height and external force are
# UP positive (the plant converts to its z-down frame). SI units unless the name says otherwise.

roads:
  # ISO 8608:1995 random roads (paper §2.1 Fig. 3, §3.1, §4.2.2).
  iso8608:
    n0_cycles_m: 0.1          # ISO reference spatial frequency
    waviness: 2.0             # ISO w: G_d(n) = G_d(n0) (n/n0)^-w
    band_min_cycles_m: 0.01   # paper §3.1: 0.01-10 cycles/m; sets the road RMS (sigma^2 ~ 1/n_min)
    band_max_cycles_m: 10.0   # at 100 km/h: 278 Hz (DESIGN.md §3: RK4 step <= 0.25 ms)
    length_m: 10000.0         # record length = period of the generated road; the paper's 10 km
                              # (fixes the frequency grid 1/L = 1e-4 cycles/m; every run uses a
                              # prefix of this one record, so the statistics never depend on duration)
    spacing_m: 0.01           # spatial grid: 1e6 nodes (16 MB), cubic Hermite in between
    fade_in_m: 20.0           # (1-cos)/2 fade over the first 20 m (0.72 s at 100 km/h): runs start
                              # at zero road height and slope, so a plant at rest sees no step
    class_gd_n0_m3:           # ISO 8608 Table 1, geometric mean of G_d(n0) per class, m^3
      A: 16.0e-6
      B: 64.0e-6
      C: 256.0e-6
      D: 1024.0e-6
      E: 4096.0e-6
      F: 16384.0e-6
      G: 65536.0e-6
      H: 262144.0e-6
  # The smooth speed bump of §4 / §4.2.1: sinusoidal (1-cos) profile, 5 cm high, 2 m long.
  bump:
    height_m: 0.05
    length_m: 2.0
    lead_in_m: 11.0           # flat before the bump: 1.98 s at 20 km/h for the run to settle
    lead_out_m: 20.0          # flat after it: 3.6 s at 20 km/h for the response to decay

scenarios:
  # theta_e_offset_deg: exogenous SL command theta_e - theta_min (paper §4.2.1: 120 deg for the
  # events, §4.2.2: 90 deg for the random roads). limits: actuator limit set (peak|continuous);
  # (the limit set carries its power limit: config/actuator.yaml, 1.5 kW peak / 500 W continuous)
  bump:
    road: bump
    speed_km_h: 20.0
    theta_e_offset_deg: 120.0
    limits: peak
    duration_s: 6.0           # covers lead-in + bump + lead-out (33 m at 5.56 m/s = 5.94 s)
  load_transfer:
    road: flat
    speed_km_h: 100.0
    theta_e_offset_deg: 120.0
    limits: continuous
    duration_s: 6.0
    load:
      # Paper §4.2.1: F = 2132 sin(2 pi 2.5 t) for t in [0, 0.4] s, one cycle, 50 % of the
      # nominal rear tyre load 4264 N (DESIGN.md §3). Applied here from start_s on.
      amplitude_n: 2132.0
      frequency_hz: 2.5
      cycles: 1.0             # 0.4 s at 2.5 Hz
      start_s: 2.0            # settle delay t0: the sprung mode (~1.3 Hz) and the SL move to its
                              # 120 deg command have died out by then
      direction: down         # the paper's F_zs is along its z axis, which points DOWN (§2.1): the
                              # first half-cycle loads the corner (pushes the sprung mass down)
  road_a:
    road: iso8608
    road_class: A
    seed: 8608001
    speed_km_h: 100.0
    theta_e_offset_deg: 90.0
    limits: continuous
    duration_s: 60.0          # the full 10 km is 360 s (--duration 360)
  road_b:
    road: iso8608
    road_class: B
    seed: 8608002
    speed_km_h: 100.0
    theta_e_offset_deg: 90.0
    limits: continuous
    duration_s: 60.0
  road_c:
    road: iso8608
    road_class: C
    seed: 8608003
    speed_km_h: 100.0
    theta_e_offset_deg: 90.0
    limits: continuous
    duration_s: 60.0
