"""FMI 2.0 co-simulation adapters (pythonfmu) over the pure plant and control laws.

- ``ports``: the variable metadata (units, ranges, dependencies) the adapters and ``harness/build.py`` share;
- ``slave``: ``GuardedSlave``, the pythonfmu base that never raises into pythonfmu, checks every value and
  keeps the whole state as deep copies;
- ``plant``: ``RotatingPipeSlave``, the plant FMU;
- ``state``: the bytes form of a saved FMU state.

Nothing here is imported by ``fmu_plant`` itself: the physics stays free of FMI.
"""

#: Identifies this copy of the FMU code; every FMU reports it in its String variable ``fmu_code``.
CODE_MARKER = "pipe-cosim 0.1.0"
