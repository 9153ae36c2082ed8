"""The ECU runtime: scheduler, bus I/O, validity, state machine, telemetry (DESIGN.md §2).
Imports only ``dbc`` and ``firmware_model``; meets the simulator only on the bus."""
