"""``pipe-cosim sweep``: parameter studies of full co-simulations on Dask distributed (docs/sweep.md).

A *point* is one scenario run as ``pipe-cosim run`` runs it (plant + controller FMUs, and first its
uncontrolled twin with the same settings, for the dB reductions), with the point's parameter values applied
after the scenario's parameters and ``--set``. Points come from a grid (``--grid NAME=START:STOP:COUNT``,
the product of all axes) and/or Monte Carlo samples (``--samples N --uncertain NAME=P%``: the *plant's*
parameter NAME drawn uniformly from [x0 (1 - P/100), x0 (1 + P/100)] around its nominal x0, so the
controller keeps its nominal model; the draws of sample k depend only on --seed, k and NAME).

Everything is checked before the first point starts (names against the FMUs, values against
``fmu_plant.parameters.PARAMETER_SPECS`` and the variables' min/max). The points run as Dask tasks, in
worker processes with their own FMU instances (each unzipped into its own temporary folder); the client
writes one row per point to ``sweep.csv`` as results arrive (flushed), keyed by a deterministic point id, so
an interrupted sweep keeps its finished points, a rerun of the same command skips them, and a point rerun
after a worker died is written once.

Modules: ``plan`` (axes, uncertainties, points), ``execute`` (Dask), ``table`` (sweep.csv), ``figures``,
``stability`` (maps from the linearisation), ``command`` (the command line).
"""
