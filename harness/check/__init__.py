"""``pipe-cosim check FMU...``: load and exercise FMI 2.0 co-simulation FMUs, one PASS/FAIL/WARN line per check.

``fmpy.validation`` reads the model description only; this runs the binary. Each FMU is exercised in a
fresh child process (``python -m harness.check.exerciser --child ...``) through
``harness.cosim.fmi.FMUInstance`` (FMPy's ``FMU2Slave``), so a crash of the FMU (segfault, abort) or a hang
ends the child, not the checker: the parent reports the check that was running as failed with the signal
(a warning if it happened after a call forbidden to the importer), and starts a new child for the checks still
to do. The checks only use what the model description declares: inputs, outputs and parameters with their
start values, the DefaultExperiment and the capability flags; a check needing a capability the FMU does not
declare is reported as ``n/a (not declared: <flag>)``.

Checks (the ids are the ``--only`` names):

``sequence``   instantiate, setup, initialization (every parameter and input set to its start value or
               its ``--set`` value; inputs held),
               N steps, fmi2Reset, the same again, fmi2Terminate, fmi2Reset, the same again, fmi2Terminate,
               fmi2FreeInstance: every call returns fmi2OK.
``reset``      the runs after fmi2Reset (from Step Complete and from Terminated) repeat the first run
               bit for bit.
``determinism`` a second fresh instance, same inputs: outputs bit-identical at every communication point.
``wrong-*``    calls that the FMI 2.0 co-simulation state machine (FMI 2.0.4 section 4.2.4) forbids the importer
               (fmi2DoStep, fmi2SetupExperiment, fmi2Enter/ExitInitializationMode in the wrong state, fmi2Set* of
               a fixed parameter or an output while stepping, a step size <= 0), each in a fresh instance:
               expected fmi2Error (not fmi2OK, not fmi2Fatal, no crash), and fmi2Reset plus a normal start
               afterwards. The standard does not prescribe the FMU's answer, so any other is a warning.
``wrong-value-reference`` fmi2GetReal and fmi2SetReal of a value reference no variable has, and fmi2SetReal
               of a Real constant: fmi2Error is required (section 2.1.2), then fmi2Reset and a normal start.
``wrong-past-stop-time`` stopTime = t0 + 2 h defined, two steps to it, a third past it: fmi2Error is required
               (section 2.1.6), then fmi2Reset and a normal start.
``state``      fmi2GetFMUstate at t1, steps to t2, fmi2SetFMUstate, the same steps again: bit-identical.
``serialize``  the state at t1 serialized, deserialized into a fresh instance, stepped to t2: bit-identical
               to the original instance's continuation.
``variable-steps`` steps of 0.25 h to 2 h reaching the same end time as the uniform run: every call
               fmi2OK, outputs finite, and at the common points as close to the uniform run (relative to each
               output's largest magnitude in it) as uniform runs at 2 h and at h/4 are, plus ``--rtol``.
``finite``     every Real output finite at every communication point of every run above (not required by
               the standard: a warning).
``exit``       the child process ended normally after the checks (no crash at unload or at exit).

Grading (``catalog``): a finding of a check of what the standard requires of the FMU fails; the answer to a
call the standard forbids the importer, findings beyond the standard and fmi2Warning from a permitted call are
warnings, which ``--strict`` fails. Exit status: 0 no check failed (warnings allowed unless ``--strict``), 1 a
check failed, 2 bad arguments (a missing file, not an FMU, not FMI 2.0 co-simulation, a bad option value, a
``--set`` name no FMU can take).

Modules: ``catalog`` (the checks), ``exerciser`` (child side), ``runner`` (parent side), ``command``.
"""
