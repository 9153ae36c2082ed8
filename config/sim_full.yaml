# Simulator bridge of the full car (sim_bridge/full_car_node.py, `savgs sim --sim-config
# config/sim_full.yaml`): the four-corner car of §4.3 behind the CAN FD vehicle network. Everything
# as config/sim.yaml (its reasons there) but the contract: the full car's network and its car.
base: sim.yaml                  # merge patch (RFC 7386) over sim.yaml: what is given here replaces it

files:
  network: network_full.yaml    # CAN FD, one corner unit frame per corner, one command frame for four
  full_car: full_car.yaml       # body, tracks, the corners' axles and sensor streams
