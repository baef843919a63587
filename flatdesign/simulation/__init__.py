"""Stage 6: design files, references, simulation, metrics, sweeps and the minimum-time bound."""
