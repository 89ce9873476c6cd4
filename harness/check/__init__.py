"""``pipe-cosim check``: runtime checks of any FMI 2.0 co-simulation FMU, each run in a child process."""
