"""What runs on, or is flashed to, the ECU: design data, linear model, H-inf synthesis,
discretisation, alpha computation and the pure per-cycle controller step (DESIGN.md §2).
Imports nothing else of the project."""
