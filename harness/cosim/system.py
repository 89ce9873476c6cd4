"""The system: FMU instances and the connections between their ports (libcosim's "execution" minus the clock).

Connections are made by port name: an input of one FMU is fed by the output of the same name of another.
``System.check`` runs before time zero: every input is connected or deliberately left at its start value,
every connection joins an output to an input of the same type, an input has at most one source, and two
connected FMUs that both declare their generalised coordinates (constants ``basis`` and ``n_modes``: the
plant, and a full-state controller for its gains) declare the same. A mismatch raises
``ConnectionMismatchError`` listing the unmatched ports of each FMU.
"""
from __future__ import annotations

from dataclasses import dataclass

from harness.cosim.fmi import FMUInstance
from harness.errors import ConnectionMismatchError, HarnessError

_TYPE_CLASS = {"Enumeration": "Integer"}  # FMI 2.0 accesses enumerations as Integer


@dataclass(frozen=True)
class Connection:
    source: str  # instance name
    output: str
    target: str
    input: str


class System:
    """Named FMU instances (in stepping order) and connections between them."""

    def __init__(self, instances: list[FMUInstance], connections: list[Connection] | None = None,
                 unconnected: dict[str, list[str]] | None = None):
        self.instances = {inst.name: inst for inst in instances}
        if len(self.instances) != len(instances):
            raise HarnessError("two FMU instances have the same name")
        self.connections = list(connections) if connections is not None else connect_by_name(instances)
        self.unconnected = {k: set(v) for k, v in (unconnected or {}).items()}

    def __getitem__(self, name) -> FMUInstance:
        return self.instances[name]

    # -- check before time zero -----------------------------------------------------------------------
    def check(self) -> None:
        problems, unmatched = [], {}
        fed: dict[tuple[str, str], list[Connection]] = {}
        used_outputs: set[tuple[str, str]] = set()
        for c in self.connections:
            for inst, port, causality in ((c.source, c.output, "output"), (c.target, c.input, "input")):
                if inst not in self.instances:
                    problems.append(f"connection {c.source}.{c.output} -> {c.target}.{c.input}: no FMU '{inst}'")
                    break
                var = self.instances[inst].variables.get(port)
                if var is None or var.causality != causality:
                    problems.append(f"connection {c.source}.{c.output} -> {c.target}.{c.input}: "
                                    f"{inst}.{port} is not an {causality}")
                    break
            else:
                a = self.instances[c.source].variables[c.output]
                b = self.instances[c.target].variables[c.input]
                if _TYPE_CLASS.get(a.type, a.type) != _TYPE_CLASS.get(b.type, b.type):
                    problems.append(f"connection {c.source}.{c.output} ({a.type}) -> {c.target}.{c.input} "
                                    f"({b.type}): types differ")
                fed.setdefault((c.target, c.input), []).append(c)
                used_outputs.add((c.source, c.output))
        problems += self._coordinate_mismatches()
        for key, cs in fed.items():
            if len(cs) > 1:
                problems.append(f"input {key[0]}.{key[1]} has {len(cs)} sources: "
                                + ", ".join(f"{c.source}.{c.output}" for c in cs))
        for name, inst in self.instances.items():
            left = self.unconnected.get(name, set())
            for port in sorted(left - set(inst.names("input"))):
                problems.append(f"{name}.{port} is listed as deliberately unconnected but is not an input of "
                                f"{name} ({inst.model_name})")
            missing = [p for p in inst.names("input") if (name, p) not in fed and p not in left]
            spare = [p for p in inst.names("output") if (name, p) not in used_outputs]
            unmatched[name] = (missing, spare)
        if any(m for m, _ in unmatched.values()) or problems:
            lines = ["the FMUs' ports do not match:"] + [f"  {p}" for p in problems]
            for name, (missing, spare) in unmatched.items():
                inst = self.instances[name]
                lines.append(f"  FMU '{name}' ({inst.model_name}, {inst.path.name}):")
                lines.append("    inputs with no output of the same name: " + (", ".join(missing) or "none"))
                lines.append("    outputs that feed no input: " + (", ".join(spare) or "none"))
            lines.append("  (an input may be left at its start value on purpose: list it under 'unconnected' "
                         "in the scenario)")
            raise ConnectionMismatchError("\n".join(lines))

    def _coordinate_mismatches(self) -> list[str]:
        """Connected FMUs that both declare the generalised coordinates (constants ``basis`` and ``n_modes``:
        the plant, and a full-state controller for the coordinates its gains are for) must agree."""
        out, seen = [], set()
        for c in self.connections:
            pair = tuple(sorted((c.source, c.target)))
            if pair in seen or not all(n in self.instances for n in pair):
                continue
            seen.add(pair)
            (a, ca), (b, cb) = ((n, _coordinates(self.instances[n])) for n in pair)
            if ca is None or cb is None or ca == cb:
                continue
            out.append(f"FMU '{a}' ({self.instances[a].model_name}) declares the generalised coordinates of basis "
                       f"{ca[0]!r} with n_modes = {ca[1]}, FMU '{b}' ({self.instances[b].model_name}) those of basis "
                       f"{cb[0]!r} with n_modes = {cb[1]}: a full-state controller's gains act on the plant's "
                       f"coordinates; build a consistent set (pipe-cosim build --basis NAME --modes N)")
        return out

    # -- parameters -------------------------------------------------------------------------------------
    def resolve_settings(self, settings: list[tuple[str, object]], strict: bool = True) -> dict[str, dict[str, object]]:
        """``[(NAME or INSTANCE.NAME, value)]`` -> {instance: {variable: value}}; unknown names rejected.

        ``NAME`` goes to every FMU that has a parameter or input of that name; ``INSTANCE.NAME`` to one.
        With ``strict=False`` a name no FMU has is skipped (an uncontrolled twin run with the settings meant
        for the controlled case).
        """
        out: dict[str, dict[str, object]] = {name: {} for name in self.instances}
        for key, value in settings:
            head, _, rest = key.partition(".")
            targets = [head] if rest and head in self.instances else list(self.instances)
            name = rest if rest and head in self.instances else key
            hits = [t for t in targets if name in self.instances[t].variables]
            if not hits and not strict:
                continue
            if not hits:
                where = f"FMU '{head}'" if len(targets) == 1 else "any FMU (" + ", ".join(
                    f"{n}: {i.model_name}" for n, i in self.instances.items()) + ")"
                raise HarnessError(f"--set {key}: no variable {name!r} in {where}")
            for t in hits:
                inst = self.instances[t]
                var = inst.variables[name]
                if var.causality not in ("parameter", "input") or var.variability == "constant":
                    raise HarnessError(f"--set {key}: {t}.{name} has causality {var.causality!r} "
                                       f"(variability {var.variability!r}); only parameters and inputs can be set")
                out[t][name] = inst.convert(name, value)
        return out


def _coordinates(inst: FMUInstance) -> tuple[str, int] | None:
    """(basis, n_modes) an FMU declares as constants, or None if it declares no basis."""
    b, n = inst.variables.get("basis"), inst.variables.get("n_modes")
    if b is None or n is None or b.variability != "constant" or n.variability != "constant":
        return None
    return str(b.start), int(float(n.start))


def connect_by_name(instances: list[FMUInstance]) -> list[Connection]:
    """Every input fed by the output of the same name of another FMU (unique sources only; check() reports)."""
    connections = []
    for target in instances:
        for port in target.names("input"):
            for source in instances:
                if source is not target and source.variables.get(port) is not None and \
                        source.variables[port].causality == "output":
                    connections.append(Connection(source.name, port, target.name, port))
    return connections
