"""The plant's FMI 2.0 co-simulation adapter (pythonfmu) over the pure model: ``plant.RotatingPipeSlave``.

It builds on the machinery all our FMUs share (``fmu_common``: ``GuardedSlave``, ``Port``, the FMU state bytes).
Nothing here is imported by ``fmu_plant`` itself: the physics stays free of FMI.
"""
