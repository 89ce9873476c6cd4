"""``pipe-cosim check FMU...``: load and exercise FMI 2.0 co-simulation FMUs, one pass/fail line per check.

``fmpy.validation`` reads the model description only; this runs the binary. Each FMU is exercised in a
fresh child process (``python -m harness.check.exerciser --child ...``) through
``harness.cosim.fmi.FMUInstance`` (FMPy's ``FMU2Slave``), so a crash of the FMU (segfault, abort) or a hang
ends the child, not the checker: the parent reports the check that was running as failed with the signal,
and starts a new child for the checks still to do. The checks only use what the model description declares: inputs, outputs and
parameters with their start values, the DefaultExperiment and the capability flags; a check needing a
capability the FMU does not declare is reported as ``n/a (not declared: <flag>)``.

Checks (the ids are the ``--only`` names):

``sequence``   instantiate, setup, initialization (every parameter and input set to its start value or
               its ``--set`` value; inputs held),
               N steps, fmi2Reset, the same again, fmi2Terminate, fmi2Reset, the same again, fmi2Terminate,
               fmi2FreeInstance: every call returns fmi2OK.
``reset``      the runs after fmi2Reset (from Step Complete and from Terminated) repeat the first run
               bit for bit.
``determinism`` a second fresh instance, same inputs: outputs bit-identical at every communication point.
``wrong-*``    calls that the FMI 2.0 co-simulation state machine (FMI 2.0.x section 4.2.4) or a variable's
               causality forbids (fmi2Set* of an output), each in a fresh instance: it must return fmi2Error
               (not fmi2OK, not fmi2Fatal, no crash), and fmi2Reset plus a normal start must work afterwards.
``state``      fmi2GetFMUstate at t1, steps to t2, fmi2SetFMUstate, the same steps again: bit-identical.
``serialize``  the state at t1 serialized, deserialized into a fresh instance, stepped to t2: bit-identical
               to the original instance's continuation.
``variable-steps`` steps of 0.25 h to 2 h reaching the same end time as the uniform run: every call
               fmi2OK, outputs finite, and at the common points as close to the uniform run (relative to each
               output's largest magnitude in it) as uniform runs at 2 h and at h/4 are, plus ``--rtol``.
``finite``     every Real output finite at every communication point of every run above.
``exit``       the child process ended normally after the checks (no crash at unload or at exit).

Exit status: 0 every check passed (or n/a), 1 a check failed, 2 bad arguments (a missing file, not an
FMU, not FMI 2.0 co-simulation, a bad option value, a ``--set`` name no FMU can take).

Modules: ``catalog`` (the checks), ``exerciser`` (child side), ``runner`` (parent side), ``command``.
"""
