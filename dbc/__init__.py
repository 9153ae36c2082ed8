"""The wire contract: ``savgs.dbc``, the cantools codec, AUTOSAR E2E and the bus-load
calculator (DESIGN.md §5). Imports nothing else of the project."""
