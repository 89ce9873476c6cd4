"""The studies run on the engine: scenarios (data), ``pipe-cosim run``, metrics, figures, the report, and the
monolithic reference runner (no FMI; the only harness code that imports the plant and the laws directly)."""
