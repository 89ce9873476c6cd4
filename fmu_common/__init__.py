"""FMU-side machinery shared by every pipe-cosim FMU (the exporting side; the importing side is ``harness``).

- ``ports``: the variable metadata (units, ranges, dependencies) the adapters and the packaging share;
- ``slave``: ``GuardedSlave``, the pythonfmu base that never raises into pythonfmu, checks every value and
  keeps the whole state as deep copies;
- ``state``: the bytes form of a saved FMU state.

The plant's adapter (``fmu_plant.fmi``) and the controllers' (``fmu_controller.fmu``) build on it; it imports
neither the physics nor the control laws.
"""

#: Identifies this copy of the FMU code; every FMU reports it in its String variable ``fmu_code``.
CODE_MARKER = "pipe-cosim 0.1.0"
