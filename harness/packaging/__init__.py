"""Building the FMUs (the exporting side's tooling): bundling the Python code, the model description and
documentation page, the FMI status shim (``native/fmi2_status_shim.c``) and the SSP archive of the closed loop."""
