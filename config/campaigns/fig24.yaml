# Fig. 24 as a campaign: the constant exogenous SL command Δθ_e swept on road A (60 s at 100 km/h,
# continuous limits), the grid of `savgs sweep` (30:150:7.5 deg). The report gives the optimum
# (paper: 52.5 deg) and the curves (exo_sweep_0.png). 17 MIL runs.
name: fig24
seed: 24
runs:
  scenarios: [road_a]          # §4.2.2, Fig. 24 is road A
  levels: [mil]
  exo_angles_deg: [30.0, 37.5, 45.0, 52.5, 60.0, 67.5, 75.0, 82.5, 90.0, 97.5, 105.0, 112.5, 120.0, 127.5, 135.0,
                   142.5, 150.0]
