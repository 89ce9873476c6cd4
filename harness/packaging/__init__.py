"""Building the FMUs (the exporting side's tooling): bundling the Python code, the model description and
documentation page, the FMI status shim (``native/fmi2_status_shim.c``), the SSP archive of the closed loop, and the
native (plain C) FMUs (``native_fmu``, ``native_plant``); ``command`` is ``pipe-cosim build``."""
