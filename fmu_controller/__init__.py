"""Control laws (pure numpy) and their controller FMUs."""
