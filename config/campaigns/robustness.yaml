# Robustness of the shipped H-inf design under vehicle parameter spread: 40 random vehicles drawn
# from the campaign seed, each run on the §4 scenarios with their own limit sets (bump: peak,
# load transfer, roads A-C: continuous, 60 s), 200 MIL runs. The controller and the firmware keep
# the nominal design (the ECU does not know the car changed). The report plots the distribution of
# every Table 1-2 ratio (robustness.png) and names the worst case found.
name: robustness
seed: 1821
corner: rear
runs:
  mode: sample
  samples: 40
  scenarios: [bump, load_transfer, road_a, road_b, road_c]
  levels: [mil]
  spread:
    sprung_mass: {min: 0.8, max: 1.2}          # ±20 % payload (the issue's spread)
    unsprung_mass: {min: 0.85, max: 1.15}      # ±15 %: wheel and brake options
    tyre_stiffness: {min: 0.9, max: 1.1}       # ±10 %: inflation pressure and tyre model
    damper_scale: {min: 0.8, max: 1.2}         # ±20 %: production spread and wear
    actuator_limits: {min: 0.9, max: 1.1}      # ±10 % drive torque/power: supply voltage, temperature
