"""The rest of the vehicle: nonlinear plant, actuator, sensors, roads and scenarios, and the
bus node that plays the sensors (DESIGN.md §2). Imports ``dbc`` and ``firmware_model``
design data only."""
