"""Which FMUs a scenario runs on: the native set (dist/native/, plain C) by default, the Python FMUs (dist/) by
``pipe-cosim run --fmus python`` or where the native set cannot run the scenario.

The native FMUs agree with the Python FMUs to ~1e-14 of the peak (docs/interop.md) and cost a fraction of
them, so ``pipe-cosim run`` uses them when it can. Per scenario and per FMU (plant, controller; the twin's
controller is its own scenario), the native FMU is used when

- the model has a native implementation (``harness.packaging.native_fmu.MODEL_SOURCES``), and
- ``dist/native/<Model>.fmu`` exists or can be built (a C compiler; without one no native FMU exists), and
- its parameters compiled in (geometry, materials, the patch: ``harness.packaging.variants.compiled_in``) have
  the scenario's values, or a variant below dist/native/ has them (``pipe-cosim build`` writes
  dist/native/layers-1m/; ``variants.pick_variant``); otherwise the variant is built once
  (``pipe-cosim build --native --set NAME=VALUE``) into dist/native/variants/<Model>-<hash>/, and
- the native FMU accepts the scenario's parameters (an initialisation probe, milliseconds: a native FMU
  refuses a value it does not take with fmi2Error).

Otherwise that FMU falls back to the Python FMU, and the reason is kept (``Choice.notes``): printed on the
terminal and written into the report, never silent. An explicit ``--plant``/``--controller`` path or a
scenario naming a .fmu is used as given.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from harness.errors import HarnessError, ScenarioError
from harness.packaging.variants import compiled_in, mismatches, pick_variant

CHOICES = ("native", "python")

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


def _parameters(scenario, settings, role: str) -> dict:
    """{name: value} the run gives instance ``role``: the scenario's parameters, its own ones and --set."""
    out = {**scenario.parameters, **(scenario.plant_parameters if role == "plant" else scenario.controller_parameters)}
    for key, value in settings:
        head, _, rest = key.partition(".")
        if not rest:
            out[key] = value
        elif head == role:
            out[rest] = value
    return out


def sources_mtime(model: str) -> float:
    """The newest modification time of the sources a native FMU of ``model`` is built from: its C files and
    headers, and the Python packages whose data it compiles in (the kernel tensors, the nominal actuator matrix);
    0 for an installed copy without its sources (nothing to compare with)."""
    from harness.packaging.build import MODELS, default_source_root
    from harness.packaging.native_fmu import _headers, model_sources

    try:
        root = default_source_root()
    except Exception:
        return 0.0
    files = model_sources(model, root) + _headers(root)
    files += [f for pkg in MODELS[model].packages for f in (root / pkg).rglob("*")
              if f.suffix in (".py", ".json") and "__pycache__" not in f.parts]
    return max((f.stat().st_mtime for f in files if f.is_file()), default=0.0)


def _stale(model: str, path: Path) -> bool:
    """True if a native FMU is older than the sources it is built from (``sources_mtime``)."""
    return sources_mtime(model) > path.stat().st_mtime


class FMUChooser:
    """Resolves a scenario's plant and controller to FMU paths (``fmu_path`` resolves and builds the Python ones)."""

    def __init__(self, fmu_dir: Path, mode: str, fmu_path):
        if mode not in CHOICES:
            raise HarnessError(f"--fmus {mode!r} is not accepted; accepted: {', '.join(CHOICES)}")
        self.fmu_dir, self.mode, self._python = Path(fmu_dir), mode, fmu_path
        self._native: dict = {}  # model or (model, compiled values) -> path, or the reason there is none
        self._python_paths: dict[str, Path] = {}
        self._probed: dict = {}  # (path, stop time, values set) -> the probe's answer (None: accepted)
        self._described: dict = {}  # path -> a closed instance of it: its variables, to resolve the settings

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
        elif path.is_file() and not _stale(model, path):
            self._native[model] = path
        else:
            from harness.packaging.metadata import BuildError
            from harness.packaging.native_fmu import build_native_fmus

            print(f"pipe-cosim run: {'rebuilding' if path.is_file() else 'building'} {path} ...", file=sys.stderr)
            try:
                build_native_fmus(path.parent, 3, [model])
                self._native[model] = path
            except BuildError as exc:
                self._native[model] = f"no native {model} ({exc})"
        return self._native[model]

    def variant(self, model: str, compiled: dict) -> Path | str:
        """dist/native/variants/<Model>-<hash>/<Model>.fmu, the native FMU built with ``compiled`` (as
        ``pipe-cosim build --native --set NAME=VALUE ...``), built when missing or older than its sources
        (``variants.ensure_variant``, shared with pipe-cosim sweep's workers); or the reason it cannot be."""
        key = (model, tuple(sorted(compiled.items())))
        if key in self._native:
            return self._native[key]
        from harness.packaging.metadata import BuildError
        from harness.packaging.native_fmu import variant_builder
        from harness.packaging.variants import ensure_variant, variant_path

        sets = " ".join(f"--set {k}={v:g}" for k, v in sorted(compiled.items()))
        path = variant_path(self.fmu_dir / "native", model, compiled)
        fresh_after = sources_mtime(model)
        if not (path.is_file() and path.stat().st_mtime >= fresh_after):
            print(f"pipe-cosim run: building the native variant {path} ({sets}) ...", file=sys.stderr)
        try:
            path, _ = ensure_variant(self.fmu_dir / "native", model, compiled, variant_builder(model),
                                     fresh_after=fresh_after)
        except BuildError as exc:
            self._native[key] = f"no native {model} variant with {sets} ({exc})"
            return self._native[key]
        self._native[key] = path
        return path

    def choose(self, scenario, settings=()) -> Choice:
        refs = {"plant": scenario.plant, "controller": scenario.controller}
        paths = {role: self.python(ref) for role, ref in refs.items()}
        if self.mode == "python":
            return Choice(paths["plant"], paths["controller"])
        notes = []
        native = {}
        for role, ref in refs.items():
            if ref.endswith(".fmu"):  # a given FMU file: a native one's variant with the run's values, if any
                paths[role] = pick_variant(paths[role], _parameters(scenario, settings, role))
                continue
            if compiled_in(paths[role]):  # the FMU folder holds native FMUs already (e.g. --fmu-dir dist/native)
                native[role] = pick_variant(paths[role], _parameters(scenario, settings, role))
                continue
            found = self.native(ref)
            reason = found if isinstance(found, str) else None
            if not reason:
                wanted = _parameters(scenario, settings, role)
                wrong = mismatches(found, wanted)
                if wrong:  # values compiled in at other values: a variant (pipe-cosim build's or built here)
                    try:
                        found = pick_variant(found, wanted)
                    except ScenarioError:
                        found = self.variant(ref, {k: float(v) for k, v, _ in wrong})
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

    def _probe(self, scenario, role: str, path: Path, settings) -> str | None:
        """None if the FMU alone initialises with the run's settings for it, else its refusal (milliseconds for
        a native FMU: no partner, no step). The answer is kept per FMU, stop time and values set: cases that
        give an FMU the same values (the controllers, mostly) are probed once."""
        wanted = list(scenario.settings()) + list(settings)
        key = self._probe_key(scenario, role, path, wanted)
        if key is not None and key in self._probed:
            return self._probed[key]
        answer = self._probe_once(scenario, role, path, wanted)
        key = key or self._probe_key(scenario, role, path, wanted)
        if key is not None:
            self._probed[key] = answer
        return answer

    def _probe_key(self, scenario, role: str, path: Path, wanted) -> tuple | None:
        """(path, role, stop time, the values the probe sets), from an instance of path probed before; None if
        there was none or the settings do not resolve (the probe reports that)."""
        from harness.cosim.system import System

        described = self._described.get((path, role))
        if described is None:
            return None
        try:
            values = System([described], connections=[]).resolve_settings(wanted, strict=False)[role]
        except HarnessError:
            return None
        return path, role, scenario.stop_time, tuple(sorted((k, repr(v)) for k, v in values.items()))

    def _probe_once(self, scenario, role: str, path: Path, wanted) -> str | None:
        from harness.cosim.fmi3 import open_fmu
        from harness.cosim.system import System

        inst = None
        try:
            inst = open_fmu(path, role)
            values = System([inst], connections=[]).resolve_settings(wanted, strict=False)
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
                self._described.setdefault((path, role), inst)
        return None
