"""The co-simulation engine, the importing side of FMI, in libcosim's roles:

- ``fmi``: ``FMUInstance``, one FMU through FMPy's ``FMU2Slave`` (the slave); the one place an FMI call is made
  and its status checked;
- ``fmi3``: ``FMU3Instance``, an FMI 3.0 FMU through FMPy's ``FMU3Slave`` behind the same interface (arrays seen as
  their FMI 2.0 element names), and ``open_fmu`` for either version;
- ``system``: instances and their connections by port name (the execution's wiring);
- ``master``: the master algorithms (Jacobi, Gauss-Seidel, jacobi-delayed) stepping a system;
- ``recorder``: the observer that samples variables and writes the time series;
- ``timing``: whole communication steps of a span;
- ``ssp``: reading an SSP 1.0 system description onto the above.

It imports none of the studies, sweeps, packaging or checker.
"""
