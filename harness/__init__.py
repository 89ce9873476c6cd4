"""The importing side: the FMPy co-simulation harness and its command line (``pipe-cosim``).

- ``cosim``: the engine (FMU instance, system, master algorithms, recorder, SSP reading);
- ``studies``: scenarios, ``pipe-cosim run``, metrics, figures, report, monolithic reference;
- ``sweep``: ``pipe-cosim sweep`` on Dask;
- ``packaging``: ``pipe-cosim build`` (FMUs, model descriptions, documentation, the shim, the SSP archive);
- ``check``: ``pipe-cosim check``;
- ``interop``: other tools' engines (libcosim);
- ``cli``, ``errors``: the command line and the error types shared by all of them.
"""
