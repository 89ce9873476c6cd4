"""FMPy-based system-level harness: master algorithm, scenarios, recording, plots, sweeps, CLI."""
