"""Master algorithms: fixed communication step, Jacobi or Gauss-Seidel (libcosim's "algorithm").

At a communication point t_k the values flow along the connections in dependency order: an FMU whose
connected outputs depend directly on its inputs (direct feedthrough in the model description, e.g. a
controller's v_a on q) has its inputs set before its outputs are read; an algebraic loop is an error.

- Jacobi: at t_k all inputs are set from the outputs at t_k (in that order), then every FMU steps
  t_k -> t_k + h. For plant + feedthrough controller this is the monolithic runner's coupling exactly.
- Jacobi, delayed (``jacobi-delayed``): at t_k every connected output is read before any input is set, so
  each input gets the value its source had right after the step to t_k; a direct-feedthrough output (v_a)
  then reaches its target one step late, computed from the inputs of t_(k-1). This is what OSP libcosim's
  fixed-step algorithm does (outputs cached after each step, inputs applied before the next), kept to
  compare with it (docs/harness.md, "SSP and libcosim").
- Gauss-Seidel: the FMUs step one after the other (plant first, i.e. FMUs without feedthrough first);
  each one's inputs are set from its sources' current outputs just before it steps, so the controller
  sees the plant's fresh outputs at t_k + h.

Inputs driven by time tables (``harness.cosim.tables.TableInputs``, a scenario's ``inputs``) are set at the
start of every communication point, before any connection is propagated.

Recording happens at every output interval after the inputs of t_k are set (so a recorded plant input is
the value held over [t_k, t_k + h)), and at the stop time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from harness.cosim.fmi import FMUInstance
from harness.cosim.system import _TYPE_CLASS, System
from harness.cosim.timing import whole_steps
from harness.errors import HarnessError

ALGORITHMS = ("jacobi", "gauss-seidel", "jacobi-delayed")
#: FMI 2.0 get/set function of a transfer's type class (the raw fast path of ``MasterAlgorithm.run``)
_RAW_NAMES = {"Real": ("fmi2GetReal", "fmi2SetReal"), "Integer": ("fmi2GetInteger", "fmi2SetInteger"),
              "Boolean": ("fmi2GetBoolean", "fmi2SetBoolean")}


@dataclass
class _Transfer:
    """One batch of values from one FMU to another: get into a buffer, set from the same buffer."""

    source: object
    target: object
    fmi_type: str
    src_vrs: object
    dst_vrs: object
    values: object

    def __post_init__(self):
        self.get = self.source.getter(self.src_vrs, self.values, self.fmi_type)
        self.set = self.target.setter(self.dst_vrs, self.values, self.fmi_type)

    def raw(self):
        """[(ctypes function, arguments, instance, FMI name)] of the get and the set (``FMUInstance.raw``), or
        None if either has no plain ctypes function."""
        if type(self.source) is not FMUInstance or type(self.target) is not FMUInstance:  # e.g. FMI 3.0
            return None
        get_name, set_name = _RAW_NAMES.get(self.fmi_type, (None, None))
        get = self.source.raw(get_name, self.src_vrs, len(self.src_vrs), self.values) if get_name else None
        put = self.target.raw(set_name, self.dst_vrs, len(self.dst_vrs), self.values) if set_name else None
        if get is None or put is None:
            return None
        return [(*get, self.source, get_name), (*put, self.target, set_name)]

    def run(self):
        self.get()
        self.set()


def _whole_steps(name: str, value: float, step: float) -> int:
    return whole_steps(name, value, step, HarnessError)


@dataclass
class MasterAlgorithm:
    """Fixed-step co-simulation of a ``System`` from ``start_time`` to ``stop_time``."""

    system: System
    step: float = 1e-3
    algorithm: str = "jacobi"
    start_time: float = 0.0
    order: list = field(default_factory=list)  # instances in dependency order (set by plan())
    tables: list = field(default_factory=list)  # TableInputs, applied at every communication point

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise HarnessError(f"master algorithm {self.algorithm!r} is not accepted; accepted: "
                               + ", ".join(ALGORITHMS))
        if not (isinstance(self.step, (int, float)) and math.isfinite(self.step) and self.step > 0):
            raise HarnessError(f"communication step = {self.step!r} is not accepted; accepted: a finite number > 0 s")
        self.plan()

    # -- planning -----------------------------------------------------------------------------------------
    def plan(self) -> None:
        sys_ = self.system
        inputs_of: dict[str, set] = {n: set() for n in sys_.instances}
        for c in sys_.connections:
            inputs_of[c.target].add(c.input)

        def feedthrough(name):
            inst = sys_.instances[name]
            used = {c.output for c in sys_.connections if c.source == name}
            for out in used:
                deps = inst.variables[out].feedthrough
                if deps is None or set(deps) & inputs_of[name]:
                    return True
            return False

        depends = {n: ({c.source for c in sys_.connections if c.target == n} if feedthrough(n) else set())
                   for n in sys_.instances}
        order, done = [], set()
        while len(order) < len(depends):
            ready = [n for n in depends if n not in done and depends[n] <= done | {n}]
            if not ready:
                raise HarnessError("algebraic loop: the direct-feedthrough FMUs "
                                   + ", ".join(sorted(set(depends) - done)) + " feed each other")
            for n in ready:
                order.append(n)
                done.add(n)
        self.order = order
        groups: dict[tuple, list] = {}
        for c in sys_.connections:
            t = sys_.instances[c.source].variables[c.output].type
            groups.setdefault((c.source, c.target, _TYPE_CLASS.get(t, t)), []).append(c)
        self.transfers: dict[tuple, _Transfer] = {}
        for (s, t, ftype), cs in groups.items():
            if ftype == "String":
                raise HarnessError(f"connection {s} -> {t}: String ports cannot be connected")
            src, dst = sys_.instances[s], sys_.instances[t]
            src_vrs, values = src.buffer([c.output for c in cs], ftype)
            dst_vrs, _ = dst.buffer([c.input for c in cs], ftype)
            self.transfers[(s, t, ftype)] = _Transfer(src, dst, ftype, src_vrs, dst_vrs, values)
        rank = {n: k for k, n in enumerate(order)}
        # Jacobi: by source in dependency order (a feedthrough FMU's inputs are set before it is read)
        self._jacobi = [tr for key, tr in sorted(self.transfers.items(), key=lambda kv: rank[kv[0][0]])]
        # Gauss-Seidel: per FMU in stepping order, the transfers into it
        self._into = {n: [tr for key, tr in self.transfers.items() if key[1] == n] for n in order}

    def exchange(self) -> None:
        """Propagate every connection at the current communication point (dependency order)."""
        for tr in self._jacobi:
            tr.run()

    # -- initialisation -----------------------------------------------------------------------------------
    def initialize(self, values: dict[str, dict], stop_time: float | None = None) -> None:
        """Setup experiment, start values and parameters, connected inputs propagated, exit initialisation."""
        for name in self.order:
            inst = self.system.instances[name]
            inst.setup_experiment(self.start_time, stop_time)
            inst.enter_initialization_mode()
            inst.set_values(values.get(name, {}))
        for table in self.tables:
            table.apply(self.start_time)
        self.exchange()
        for name in self.order:
            self.system.instances[name].exit_initialization_mode()
        self.exchange()  # outputs after initialisation (e.g. computed from the parameters)

    # -- the run ------------------------------------------------------------------------------------------
    def run(self, stop_time: float, recorder=None, output_interval: float | None = None, progress=None) -> None:
        """Step from start_time to stop_time; ``recorder.sample(t)`` at every output interval."""
        h, t0 = self.step, self.start_time
        n_steps = _whole_steps("stop time", stop_time - t0, h)
        every = 1 if output_interval is None else _whole_steps("output interval", output_interval, h)
        instances = [self.system.instances[n] for n in self.order]
        steppers = [inst.do_step for inst in instances]
        sample = recorder.sample if recorder is not None else None
        tick = max(1, n_steps // 200)
        jacobi = self.algorithm != "gauss-seidel"
        into = [[f for tr in self._into[n] for f in (tr.get, tr.set)] for n in self.order]
        if self.algorithm == "jacobi-delayed":  # every output read before any input is set
            exchange = [tr.get for tr in self._jacobi] + [tr.set for tr in self._jacobi]
        else:
            exchange = [f for tr in self._jacobi for f in (tr.get, tr.set)]
        for inst in instances:
            inst.time = t0
        tables = [table.apply for table in self.tables]
        if jacobi and not tables:
            fast = self._raw_calls(instances)
            if fast is not None:
                self._run_raw(*fast, n_steps, every, sample, tick, progress, recorder)
                return
        for k in range(n_steps + 1):
            t = t0 + k * h
            for apply in tables:
                apply(t)
            if jacobi or k == n_steps:
                for f in exchange:
                    f()
                if sample is not None and (k % every == 0 or k == n_steps):
                    sample(t)
                if k == n_steps:
                    break
                for do_step in steppers:
                    do_step(t, h)
            else:
                for j, (do_step, transfers) in enumerate(zip(steppers, into)):
                    for f in transfers:
                        f()
                    if j == 0 and sample is not None and k % every == 0:
                        sample(t)
                    do_step(t, h)
            if progress is not None and (k + 1) % tick == 0:
                progress.update(tick * h)
        for inst in instances:
            inst.time = t0 + n_steps * h

    def _raw_calls(self, instances):
        """(exchange calls, step calls) for ``_run_raw``, or None if any FMU has no plain ctypes functions."""
        transfers = [tr.raw() for tr in self._jacobi]
        steps = [inst.raw("fmi2DoStep") for inst in instances]
        if any(t is None for t in transfers) or any(s is None for s in steps):
            return None
        gets = [c[0] for c in transfers]
        sets = [c[1] for c in transfers]
        if self.algorithm == "jacobi-delayed":  # every output read before any input is set
            exchange = gets + sets
        else:
            exchange = [c for pair in transfers for c in pair]
        return exchange, [(fn, args[0], inst) for (fn, args), inst in zip(steps, instances)]

    def _run_raw(self, exchange, steps, n_steps, every, sample, tick, progress, recorder=None) -> None:
        """The Jacobi loop of ``run`` on the FMUs' ctypes functions: the same calls in the same order with the same
        arguments (the same results), without the Python frames of ``FMUInstance.bind`` around each; a nonzero
        status raises the same FMUCallError (``FMUInstance.failed``). For native FMUs without a progress bar the
        loop itself runs in C (``harness.cosim.cloop``), when a C compiler is there."""
        h, t0 = self.step, self.start_time
        instances = [inst for _, _, inst in steps]
        if self._c_loop(instances, progress, recorder, sample, exchange, steps, n_steps, every):
            return
        t = t0
        try:
            for k in range(n_steps + 1):
                t = t0 + k * h
                for fn, args, inst, name in exchange:
                    status = fn(*args)
                    if status:
                        inst.failed(name, status, t)
                if sample is not None and (k % every == 0 or k == n_steps):
                    sample(t)
                if k == n_steps:
                    break
                for fn, comp, inst in steps:
                    status = fn(comp, t, h, 1)
                    if status:
                        inst.failed("fmi2DoStep", status, t)
                if progress is not None and (k + 1) % tick == 0:
                    progress.update(tick * h)
        except HarnessError:
            raise
        except Exception as exc:  # a ctypes/argument problem: still name an FMU and the time
            for inst in instances:
                inst.time = t
            raise HarnessError(f"co-simulation step at t = {t:.6g} s: {type(exc).__name__}: {exc}") from None
        for inst in instances:
            inst.time = t0 + n_steps * h

    #: False: never the C loop (tests compare it with the Python loop)
    c_loop = True

    def _c_loop(self, instances, progress, recorder, sample, exchange, steps, n_steps, every) -> bool:
        """Run the loop in C if it can (True: done, or an FMUCallError raised as the Python loop raises it)."""
        from harness.cosim import cloop
        from harness.cosim.fmi import _native

        if not self.c_loop or (progress is not None and not getattr(progress, "disable", False)):
            return False
        if not all(_native(inst.md) for inst in instances):
            return False
        if sample is not None and (recorder is None or getattr(recorder, "sample", None) != sample
                                   or recorder.raw_sources() is None):
            return False
        lib = cloop.library()
        if lib is None:
            return False
        h, t0 = self.step, self.start_time
        failed = cloop.run(lib, exchange, steps, recorder if sample is not None else None, t0, h, n_steps, every)
        if failed is not None:
            status, kind, i, k = failed
            t = t0 + k * h
            if kind == "exchange":
                _, _, inst, name = exchange[i]
            elif kind == "step":
                inst, name = steps[i][2], "fmi2DoStep"
            else:
                inst, name = recorder.raw_sources()[i][2], "fmi2GetReal"
            inst.failed(name, status, t)
        for inst in instances:
            inst.time = t0 + n_steps * h
        return True
