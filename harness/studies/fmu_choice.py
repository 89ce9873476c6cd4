"""Which FMUs a scenario runs on: the native set (dist/native/, plain C) by default, the Python FMUs (dist/) by
``pipe-cosim run --fmus python`` or where the native set cannot run the scenario.

The native FMUs agree with the Python FMUs to ~1e-14 of the peak (docs/interop.md) and cost a fraction of
them, so ``pipe-cosim run`` uses them when it can. Per scenario and per FMU (plant, controller; the twin's
controller is its own scenario), the native FMU is used when

- the model has a native implementation (``harness.packaging.native_fmu.MODEL_SOURCES``) that covers the
  scenario's settings (``NATIVE_ONLY``: values of an enumeration the native C does not implement yet), and
- ``dist/native/<Model>.fmu`` exists or can be built (a C compiler; without one no native FMU exists), and
- its parameters compiled in (min = max = start in its model description: geometry, materials, the patch, the
  controllers' nominal U) have the scenario's values; otherwise the variant with the scenario's values is built
  once (``pipe-cosim build --native --set NAME=VALUE``) into dist/native/variants/<Model>-<hash>/, and
- the native FMU accepts the scenario's parameters (an initialisation probe, milliseconds: a native FMU
  refuses a value it does not take with fmi2Error).

Otherwise that FMU falls back to the Python FMU, and the reason is kept (``Choice.notes``): printed on the
terminal and written into the report, never silent. An explicit ``--plant``/``--controller`` path or a
scenario naming a .fmu is used as given.
"""
from __future__ import annotations

import hashlib
import sys
from dataclasses import dataclass, field
from pathlib import Path

from harness.errors import HarnessError

CHOICES = ("native", "python")

#: Enumeration values a native FMU does not implement yet: {model: {parameter: (accepted values...)}}. The
#: native AdaptiveRobustController is the port of the seed's law only (law = seed); the default law
#: (feedforward) runs on the Python FMU until the native port lands (remove the entry then).
NATIVE_ONLY = {"AdaptiveRobustController": {"law": ("seed", 2, "2")}}
_DEFAULT_VALUES = {("AdaptiveRobustController", "law"): "feedforward"}


@dataclass
class Choice:
    """The FMU paths of one scenario and why any project FMU is not the native one."""
    plant: Path
    controller: Path
    notes: list[str] = field(default_factory=list)
    native: tuple = ()  # the roles ("plant", "controller") on native FMUs

    @property
    def label(self) -> str:
        """native, python or "native + python" (an FMU given as a path counts as python here)."""
        return {2: "native", 1: "native + python", 0: "python"}[len(set(self.native))]


def _setting(scenario, settings, role: str, name: str):
    """The value the run gives parameter ``name`` of instance ``role`` (last one wins), or None."""
    value = None
    for key, v in list(scenario.settings()) + list(settings):
        if key in (name, f"{role}.{name}"):
            value = v
    return value


def _unsupported(model: str, role: str, scenario, settings) -> str | None:
    for name, accepted in NATIVE_ONLY.get(model, {}).items():
        value = _setting(scenario, settings, role, name)
        if value is None:
            value = _DEFAULT_VALUES.get((model, name))
        if value not in accepted:
            return (f"{model}: {name} = {value} is not implemented by the native FMU yet (native: "
                    f"{name} = {accepted[0]} only)")
    return None


class FMUChooser:
    """Resolves a scenario's plant and controller to FMU paths (``fmu_path`` resolves and builds the Python ones)."""

    def __init__(self, fmu_dir: Path, mode: str, fmu_path):
        if mode not in CHOICES:
            raise HarnessError(f"--fmus {mode!r} is not accepted; accepted: {', '.join(CHOICES)}")
        self.fmu_dir, self.mode, self._python = Path(fmu_dir), mode, fmu_path
        self._native: dict = {}  # model or (model, compiled values) -> path, or the reason there is none
        self._python_paths: dict[str, Path] = {}

    def python(self, ref: str) -> Path:
        if ref not in self._python_paths:
            self._python_paths[ref] = self._python(ref, self.fmu_dir)
        return self._python_paths[ref]

    def native(self, model: str) -> Path | str:
        """dist/native/<model>.fmu (built when missing), or the reason it cannot be had."""
        if model in self._native:
            return self._native[model]
        from harness.packaging.native_fmu import MODEL_SOURCES

        path = self.fmu_dir / "native" / f"{model}.fmu"
        if model not in MODEL_SOURCES:
            self._native[model] = f"{model} has no native implementation yet"
        elif path.is_file():
            self._native[model] = path
        else:
            from harness.packaging.metadata import BuildError
            from harness.packaging.native_fmu import build_native_fmus

            print(f"pipe-cosim run: building {path} ...", file=sys.stderr)
            try:
                build_native_fmus(path.parent, 3, [model])
                self._native[model] = path
            except BuildError as exc:
                self._native[model] = f"no native {model} ({exc})"
        return self._native[model]

    def variant(self, model: str, compiled: dict) -> Path | str:
        """dist/native/variants/<Model>-<hash>/<Model>.fmu, the native FMU built with ``compiled`` (as
        ``pipe-cosim build --native --set NAME=VALUE ...``), built when missing; or the reason it cannot be."""
        key = (model, tuple(sorted(compiled.items())))
        if key in self._native:
            return self._native[key]
        digest = hashlib.sha1(repr(key).encode()).hexdigest()[:10]
        path = self.fmu_dir / "native" / "variants" / f"{model}-{digest}" / f"{model}.fmu"
        if not path.is_file():
            from harness.packaging.metadata import BuildError
            from harness.packaging.native_fmu import build_native_fmus

            sets = " ".join(f"--set {k}={v:g}" for k, v in sorted(compiled.items()))
            print(f"pipe-cosim run: building the native variant {path} ({sets}) ...", file=sys.stderr)
            try:
                build_native_fmus(path.parent, 3, [model], settings=dict(compiled))
            except BuildError as exc:
                self._native[key] = f"no native {model} variant with {sets} ({exc})"
                return self._native[key]
        self._native[key] = path
        return path

    @staticmethod
    def _compiled_in(scenario, role: str, path: Path, settings) -> dict:
        """{name: value} of the run's Real settings for this FMU that its native build compiled in at another
        value (declared by min = max = start in its model description)."""
        from harness.cosim.fmi3 import open_fmu
        from harness.cosim.system import System

        inst = open_fmu(path, role)
        try:
            values = System([inst], connections=[]).resolve_settings(list(scenario.settings()) + list(settings),
                                                                     strict=False)[role]
            described = {v.name: v for v in inst.md.modelVariables}
        finally:
            inst.close()
        out = {}
        for name, value in values.items():
            var = described.get(name)
            if var is None or var.type != "Real" or var.min is None or var.max is None:
                continue
            if float(var.min) == float(var.max) == float(var.start) and float(value) != float(var.start):
                out[name] = float(value)
        return out

    def choose(self, scenario, settings=()) -> Choice:
        refs = {"plant": scenario.plant, "controller": scenario.controller}
        paths = {role: self.python(ref) for role, ref in refs.items()}
        if self.mode == "python":
            return Choice(paths["plant"], paths["controller"])
        notes = []
        native = {}
        for role, ref in refs.items():
            if ref.endswith(".fmu"):
                continue  # a given FMU file is used as given
            found = self.native(ref)
            reason = found if isinstance(found, str) else _unsupported(ref, role, scenario, settings)
            if not reason:
                compiled = self._compiled_in(scenario, role, found, settings)
                if compiled:  # values compiled into the native FMU at other values: a variant built for them
                    found = self.variant(ref, compiled)
                    reason = found if isinstance(found, str) else None
            if reason:
                notes.append(f"{role} {ref}: Python FMU ({reason})")
            else:
                native[role] = found
        for role in list(native):
            reason = self._probe(scenario, role, native[role], settings)
            if reason:
                notes.append(f"{role} {refs[role]}: Python FMU (the native FMU refused: {reason})")
                del native[role]
        paths.update(native)
        return Choice(paths["plant"], paths["controller"], notes, tuple(native))

    @staticmethod
    def _probe(scenario, role: str, path: Path, settings) -> str | None:
        """None if the FMU alone initialises with the run's settings for it, else its refusal (milliseconds for
        a native FMU: no partner, no step)."""
        from harness.cosim.fmi3 import open_fmu
        from harness.cosim.system import System

        inst = None
        try:
            inst = open_fmu(path, role)
            values = System([inst], connections=[]).resolve_settings(list(scenario.settings()) + list(settings),
                                                                     strict=False)
            inst.setup_experiment(0.0, scenario.stop_time)
            inst.enter_initialization_mode()
            inst.set_values(values[role])
            inst.exit_initialization_mode()
        except HarnessError as exc:
            text = str(exc)
            refused = [line.split("]", 1)[-1].strip() for line in text.splitlines() if "not accepted" in line]
            return refused[0] if refused else text.splitlines()[0]
        finally:
            if inst is not None:
                inst.close()
        return None
