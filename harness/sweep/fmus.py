"""Which FMUs a sweep point runs on (``pipe-cosim sweep --fmus native|python``, docs/sweep.md section 2).

The base scenario and its twin are resolved once in the client as ``pipe-cosim run`` resolves them
(``harness.studies.fmu_choice.FMUChooser``: the native set by default, the Python FMUs with ``--fmus python`` or
where the native set cannot run the base, with the reason). A native FMU compiles in the parameters that enter
the shape functions and the integrals (EI, rho_fluid, m_tip, the geometry, the patch), so a point that gives one
of them another value (a Monte Carlo sample of EI, a grid over m_tip) runs on a native *variant* built for exactly
its values: ``FMURef`` names it (model, compiled-in values, where it goes), and the worker that runs the point
builds it (``resolve``; ``harness.packaging.variants.ensure_variant``: a cache keyed by the values under
``<native dir>/variants/``, shared with ``pipe-cosim run``, safe when two workers want the same variant at once).
The same values give the same variant, so Monte Carlo sample k runs on the same plant for every controller and
for the uncontrolled twin. A variant that cannot be built falls back to the Python FMU with the reason, in the
point's row (``fmus``, ``fmu_notes``) and on the terminal.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from harness.errors import HarnessError
from harness.packaging.variants import VARIANTS, compiled_in, mismatches, pick_variant, variant_path

ROLES = ("plant", "controller", "twin_plant", "twin_controller")


@dataclass(frozen=True)
class FMURef:
    """One FMU of a point: ``path`` as it is (``model`` empty), or a native variant of ``model`` with the
    ``compiled`` values, at ``path`` once built (``fallback``: the Python FMU if it cannot be built)."""

    path: str
    kind: str  # "native" or "python"
    model: str = ""
    compiled: tuple = ()  # ((name, value), ...) sorted
    native_dir: str = ""
    fresh_after: float = 0.0  # a variant older than this (its sources' newest mtime) is rebuilt
    fallback: str = ""
    note: str = ""  # why this FMU is the Python one (the base's choice), "" otherwise


def _settings_for(scenario, settings, role: str) -> dict:
    from harness.studies.fmu_choice import _parameters

    return _parameters(scenario, settings, role)


class SweepFMUs:
    """The FMU choice of a sweep: the base's (``FMUChooser``) and, per point, ``refs``."""

    def __init__(self, base, twin, settings, fmu_dir: Path, mode: str, fmu_path):
        from harness.studies.fmu_choice import FMUChooser, sources_mtime

        self.mode = mode
        self.settings = list(settings)
        self.chooser = FMUChooser(Path(fmu_dir), mode, fmu_path)
        self.runs = {"": (base, self.chooser.choose(base, settings))}
        if twin is not None:
            self.runs["twin_"] = (twin, self.chooser.choose(twin, settings))
        self.notes = [f"{'twin ' if k else ''}{n}" for k, (_, c) in self.runs.items() for n in c.notes]
        self._fresh = sources_mtime
        self._mtimes: dict[str, float] = {}

    def describe(self) -> dict:
        """What sweep.json records of the choice (the base's FMUs; the points' variants are in sweep.csv)."""
        out = {"mode": self.mode}
        for prefix, (_, c) in self.runs.items():
            out[f"{prefix}plant"] = str(c.plant)
            out[f"{prefix}controller"] = str(c.controller)
        return out

    def refs(self, point_settings=()) -> tuple:
        """((role, FMURef), ...) of a point whose settings (after the scenario's and --set) are
        ``point_settings``."""
        settings = self.settings + list(point_settings)
        out = []
        for prefix, (scenario, choice) in self.runs.items():
            for role in ("plant", "controller"):
                out.append((prefix + role, self._ref(scenario, choice, role, settings)))
        return tuple(out)

    def _ref(self, scenario, choice, role: str, settings) -> FMURef:
        ref = getattr(scenario, role)
        wanted = _settings_for(scenario, settings, role)
        if ref.endswith(".fmu"):  # a given FMU file: used as given, or a variant of it that has the point's values
            path = pick_variant(Path(ref), wanted)
            return FMURef(str(path), "native" if compiled_in(path) else "python")
        if role not in choice.native:
            note = next((n for n in choice.notes if n.startswith(f"{role} ")), "")
            return FMURef(str(getattr(choice, role)), "python", note=note)
        python = self.chooser.python(ref)
        if compiled_in(python):  # the FMU folder holds native FMUs (--fmu-dir dist/native): no Python fallback
            default, fallback = python, ""
        else:
            default, fallback = self.chooser.native(ref), str(python)
        wrong = mismatches(default, wanted)
        if not wrong:
            return FMURef(str(default), "native")
        compiled = {k: _number(v) for k, v, _ in wrong}
        for name in VARIANTS:  # a variant pipe-cosim build wrote (dist/native/layers-1m/) with these values
            candidate = default.parent / name / default.name
            if candidate.is_file() and compiled_in(candidate) and not mismatches(candidate, wanted):
                return FMURef(str(candidate), "native")
        model = default.stem
        if fallback and model not in self._mtimes:  # a project build: a variant older than its sources is rebuilt
            self._mtimes[model] = self._fresh(model)
        return FMURef(str(variant_path(default.parent, model, compiled)), "native", model,
                      tuple(sorted(compiled.items())), str(default.parent), self._mtimes.get(model, 0.0) if fallback
                      else 0.0, fallback)


def _number(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def resolve(role: str, ref: FMURef) -> tuple[str, str, str, float]:
    """In the worker: (path, kind, note, seconds spent building) of one FMU of a point; a variant is built when
    missing (linux64 only: it runs here), or the Python FMU with the reason if it cannot be; HarnessError if
    there is no Python FMU to fall back to (``--fmu-dir`` of native FMUs)."""
    if not ref.model:
        return ref.path, ref.kind, ref.note, 0.0
    from harness.packaging.metadata import BuildError
    from harness.packaging.native_fmu import variant_builder
    from harness.packaging.variants import ensure_variant

    try:
        path, seconds = ensure_variant(ref.native_dir, ref.model, dict(ref.compiled), variant_builder(ref.model),
                                       win64=False, fresh_after=ref.fresh_after)
        return str(path), "native", "", seconds
    except BuildError as exc:
        sets = " ".join(f"--set {k}={v:g}" if isinstance(v, float) else f"--set {k}={v}" for k, v in ref.compiled)
        reason = f"no native {ref.model} variant with {sets} ({exc})"
        if not ref.fallback:
            raise HarnessError(f"{role}: {reason}") from None
        return ref.fallback, "python", f"{role} {ref.model}: Python FMU ({reason})", 0.0


def label(kinds) -> str:
    """native, python or "native + python" of the FMUs a point ran on."""
    kinds = set(kinds)
    return "native + python" if len(kinds) > 1 else (next(iter(kinds)) if kinds else "")
