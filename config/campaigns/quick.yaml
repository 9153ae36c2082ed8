# A small campaign to try `savgs campaign` (about a minute on this 2-core machine with --workers 2
# and both cores free: ~80 CPU-s of runs): Table 1's two events and road A under a 3 x 2 x 2
# parameter spread (36 MIL runs) and the fleet replay of the reference SIL log. Read by
# savgs/campaign/spec.py; factors multiply the nominal values of config/vehicle.yaml (rear corner)
# and config/actuator.yaml.
name: quick
seed: 20261216                 # every sampled value and drawn seed derives from it
corner: rear
runs:
  mode: product
  scenarios: [bump, load_transfer, road_a]   # §4.2 at their own limit sets (bump peak, the others continuous)
  levels: [mil]
  spread:
    sprung_mass: {min: 0.8, max: 1.2, points: 3}       # the issue's ±20 % payload
    damper_scale: {min: 0.85, max: 1.15, points: 2}    # ±15 %: a new vs a worn damper
    actuator_limits: {min: 0.9, max: 1.1, points: 2}   # ±10 % drive torque/power: supply voltage, temperature
replay:
  logs: ../../tests/data       # every *.log there, against the daemon's own law (relative to this file)
