"""Building and loading the compiled control laws (law_entry.c over the native controllers' C) through ctypes.

The library is the native controller FMUs' model files as they are (``fmu_controller/native/adaptive_robust.c``
with ``feedforward.h`` and ``controller.h``, ``pd.c``) plus ``law_entry.c``, compiled with a ``model_config.h``
generated here for a number of modes n (``config_header``): the value references ``VR_*`` index one double
block per law instance (``Layout``) and the model data the native FMUs compile in (``QS_K``, ``QS_P``,
``QS_KPEA``, ``QS_TIP``, ``QS_PINV``, ``K_PINV_BARE``/``K_PINV_STIFF``) are views into the same block
(macros over the ``values`` argument of the model callbacks), filled from the numpy law's own arrays. The
slots ``U`` and ``piezo_stiffness`` hold 0: the block carries the nominal model built by numpy at the law's U
and layer stiffness (the U-polynomial's higher coefficients are zero, so K0 + 0 U + 0 U^2 = K0 exactly).

``library(n_modes)`` returns the loaded library: from ``$PIPE_COSIM_LAW_LIBRARY`` if set (for one n), else a
prebuilt one next to this module (what ``pipe-cosim build`` bundles into the controller FMUs), else from the
per-user cache of the plant kernel (``fmu_plant.kernel.binding.cache_dir``) keyed by a hash of the sources,
the generated header and the compiler command (built on first use). Without a compiler it returns None and
``unavailable_reason(n_modes)`` says why; the laws then run in numpy, which stays the reference.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import sys
import tempfile
import threading
from ctypes import c_int, c_size_t
from pathlib import Path

from fmu_plant.kernel.binding import cache_dir, compiler_command

HERE = Path(__file__).resolve().parent
NATIVE = HERE.parent / "native"
COMMON = HERE.parent.parent / "fmu_common" / "native"
#: The C sources the library is built from (bundled into the controller FMUs, so they can compile where they run).
SOURCES = (HERE / "law_entry.c", NATIVE / "adaptive_robust.c", NATIVE / "feedforward.h", NATIVE / "controller.h",
           NATIVE / "pd.c", COMMON / "fmu_model.h")
#: (object name, source) of the model files compiled with -DFMU_MODEL=<name>
MODELS = (("pipe_law_adaptive_robust", NATIVE / "adaptive_robust.c"), ("pipe_law_pd", NATIVE / "pd.c"))
LAW_FEEDFORWARD_OR_SEED, LAW_PD = 0, 1  # law index of pl_step / pl_outputs
N_CHANNELS = 2
MSG_LEN = 1024  # FMU_MSG
LIBRARY_ENV = "PIPE_COSIM_LAW_LIBRARY"
VERSION = 1


class LawLibraryUnavailable(RuntimeError):
    """The compiled laws cannot be built or loaded (no compiler, compile error, bad library)."""


class Layout:
    """Slots of one law instance's double block for n modes: inputs q = [q1, q2], qd = [q1_dot, q2_dot] first
    (block[0:m], block[m:2m]), then Omega, Omega_dot, v_a, the parameters and the model data."""

    SCALARS = ("Omega", "Omega_dot", "law", "feedforward", "v_max", "U", "piezo_stiffness", "slew", "k_I", "k_leak",
               "eps_min", "v_fb_max", "epsilon0", "K_epsilon")

    def __init__(self, n_modes: int):
        n = self.n_modes = int(n_modes)
        m = self.ndof = 2 * n
        N = N_CHANNELS
        self.slots: dict[str, slice] = {}
        self.arrays: dict[str, int] = {}  # VR_<name>[k]: the indexed variables
        off = 0

        def add(name, size, indexed=False):
            nonlocal off
            self.slots[name] = slice(off, off + size)
            if indexed:
                self.arrays[name] = size
            off += size

        for name in ("q1", "q2", "q1_dot", "q2_dot"):
            add(name, n, True)
        for name in self.SCALARS[:2]:
            add(name, 1)
        add("v_a", N, True)
        for name in self.SCALARS[2:]:
            add(name, 1)
        for name, size in (("K_D", m), ("Lambda", m), ("K_D_dev", m), ("Lambda_dev", m), ("gamma", 3), ("mu0", 3),
                           ("mu_max", 3), ("kp", m), ("kd", m)):
            add(name, size, True)
        # model data: QS_K[1][3][4][m][m], QS_P[1][3][4][m], QS_KPEA[1][m][N], QS_TIP[1][m], QS_PINV[1][N][m],
        # K_PINV[N][m] (bare and stiff alike: the slot piezo_stiffness is 0)
        for name, size in (("QS_K", 12 * m * m), ("QS_P", 12 * m), ("QS_KPEA", m * N), ("QS_TIP", m),
                           ("QS_PINV", N * m), ("K_PINV", N * m)):
            add(name, size)
        self.size = off
        self.q = slice(0, m)
        self.qd = slice(m, 2 * m)


def config_header(n_modes: int) -> str:
    """model_config.h of the law library for n modes (the native sources' names over ``Layout``'s slots)."""
    lay = Layout(n_modes)
    m = lay.ndof
    lines = [f"/* model_config.h of the compiled laws of the Python controller FMUs (n = {lay.n_modes}), generated",
             " * by fmu_controller/kernel/binding.py: value references index the law instance's double block. */",
             "#ifndef PIPECOSIM_MODEL_CONFIG_H", "#define PIPECOSIM_MODEL_CONFIG_H", '#include "fmu_model.h"',
             '#define MODEL_IDENTIFIER "pipe_law"', '#define MODEL_GUID ""', f"#define N_MODES {lay.n_modes}",
             f"#define N_CHANNELS {N_CHANNELS}", f"#define PL_BLOCK_SIZE {lay.size}",
             "#define VARIABLES NULL", "#define N_VARIABLES 0", "#define HAS_K_PINV 1"]
    for name, sl in lay.slots.items():
        if name in lay.arrays:
            lines.append(f"#define VR_{name}_1 {sl.start}")
            lines.append(f"static const size_t VR_{name}[{lay.arrays[name]}] = "
                         "{" + ", ".join(str(k) for k in range(sl.start, sl.stop)) + "};")
        elif not name.startswith(("QS_", "K_PINV")):
            lines.append(f"#define VR_{name} {sl.start}")
    s = lay.slots
    lines += [
        "/* the model data: views into the block (every use is inside a callback whose block argument is values) */",
        f"#define QS_K ((const double (*)[3][4][{m}][{m}])(values + {s['QS_K'].start}))",
        f"#define QS_P ((const double (*)[3][4][{m}])(values + {s['QS_P'].start}))",
        f"#define QS_KPEA ((const double (*)[{m}][{N_CHANNELS}])(values + {s['QS_KPEA'].start}))",
        f"#define QS_TIP ((const double (*)[{m}])(values + {s['QS_TIP'].start}))",
        f"#define QS_PINV ((const double (*)[{N_CHANNELS}][{m}])(values + {s['QS_PINV'].start}))",
        f"#define K_PINV_BARE ((const double (*)[{m}])(values + {s['K_PINV'].start}))",
        "#define K_PINV_STIFF K_PINV_BARE", "#endif", ""]
    return "\n".join(lines)


# -- building ------------------------------------------------------------------------------------------
def library_name(n_modes: int) -> str:
    stem = f"pipe_law_n{int(n_modes)}"
    if sys.platform == "win32":
        return f"{stem}.dll"
    return f"lib{stem}.dylib" if sys.platform == "darwin" else f"lib{stem}.so"


def source_hash(n_modes: int, cc: list[str] | None = None) -> str:
    h = hashlib.sha256()
    for path in SOURCES:
        try:
            h.update(path.name.encode() + b"\0" + path.read_bytes())
        except OSError as exc:
            raise LawLibraryUnavailable(f"the compiled laws' sources cannot be read: {exc}") from exc
    h.update(config_header(n_modes).encode())
    h.update(repr((cc or compiler_command(), sys.platform, sys.maxsize)).encode())
    return h.hexdigest()[:16]


def compile_library(n_modes: int, out_dir: str | os.PathLike | None = None, cc: list[str] | None = None) -> Path:
    """Compile the laws for n modes into ``out_dir`` (default: the cache, keyed by ``source_hash``); the path.

    ``LawLibraryUnavailable`` with the reason if there is no compiler or compiling fails."""
    import shutil

    cc = list(cc) if cc else compiler_command()
    missing = [p for p in SOURCES if not p.is_file()]
    if missing:
        raise LawLibraryUnavailable(f"the compiled laws' sources are not there: {missing[0]}")
    if out_dir is None:
        target = cache_dir() / f"laws-{source_hash(n_modes, cc)}" / library_name(n_modes)
        if target.is_file():
            return target
    else:
        target = Path(out_dir) / library_name(n_modes)
    if shutil.which(cc[0]) is None:
        raise LawLibraryUnavailable(f"no C compiler: {cc[0]!r} not found (set CC to a C compiler to build the laws)")
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix=".build-laws-", dir=target.parent) as tmp:
        tmp = Path(tmp)
        (tmp / "model_config.h").write_text(config_header(n_modes))
        flags = ["-std=c99", "-O2", "-fPIC", f"-I{tmp}", f"-I{NATIVE}", f"-I{COMMON}"]
        if sys.platform != "win32":
            flags.append("-fvisibility=hidden")
        objects, cmds = [], []
        for name, src in MODELS:
            objects.append(tmp / f"{name}.o")
            cmds.append([*cc, *flags, f"-DFMU_MODEL={name}", "-c", str(src), "-o", str(objects[-1])])
        objects.append(tmp / "law_entry.o")
        cmds.append([*cc, *flags, "-c", str(HERE / "law_entry.c"), "-o", str(objects[-1])])
        out = tmp / target.name
        cmds.append([*cc, "-shared", "-o", str(out), *map(str, objects), "-lm"])
        for cmd in cmds:
            try:
                proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
            except (OSError, subprocess.SubprocessError) as exc:
                raise LawLibraryUnavailable(f"compiling the laws failed ({' '.join(cmd)}): {exc}") from exc
            if proc.returncode != 0:
                raise LawLibraryUnavailable(f"compiling the laws failed ({' '.join(cmd)}):\n{proc.stderr.strip()}")
        os.replace(out, target)  # atomic: concurrent builders never see a half-written library
    return target


_SIGNATURES = {
    "pl_version": (c_int, []),
    "pl_n_modes": (c_int, []),
    "pl_block_size": (c_int, []),
    "pl_core_size": (c_size_t, [c_int]),
}


class LawLibrary:
    """A loaded law library for n modes: ``step`` and ``outputs`` as raw ctypes functions (the compiled laws
    pass ready-made ctypes arguments, so no per-argument conversion runs)."""

    def __init__(self, path: str | os.PathLike, n_modes: int):
        try:
            lib = ctypes.CDLL(str(path))
            for name, (res, args) in _SIGNATURES.items():
                fn = getattr(lib, name)
                fn.restype, fn.argtypes = res, args
            self.step, self.outputs = lib.pl_step, lib.pl_outputs
        except (OSError, AttributeError) as exc:
            raise LawLibraryUnavailable(f"cannot load the law library {path}: {exc}") from exc
        self.step.restype = self.outputs.restype = c_int
        self.layout = Layout(n_modes)
        if lib.pl_version() != VERSION or lib.pl_n_modes() != n_modes or lib.pl_block_size() != self.layout.size:
            raise LawLibraryUnavailable(
                f"law library {path} is version {lib.pl_version()} for n = {lib.pl_n_modes()} with a block of "
                f"{lib.pl_block_size()} doubles; expected version {VERSION} for n = {n_modes} with "
                f"{self.layout.size}")
        self.lib, self.path, self.n_modes = lib, Path(path), int(n_modes)
        self.core_size = [lib.pl_core_size(k) for k in (LAW_FEEDFORWARD_OR_SEED, LAW_PD)]


_lock = threading.Lock()
_libs: dict[int, LawLibrary | None] = {}
_errors: dict[int, str | None] = {}


def library(n_modes: int) -> LawLibrary | None:
    """The law library for n modes in this process (loaded once), or None (``unavailable_reason`` says why)."""
    n = int(n_modes)
    if n in _libs:
        return _libs[n]
    with _lock:
        if n not in _libs:
            errors, lib = [], None
            explicit = os.environ.get(LIBRARY_ENV)
            bundled = HERE / library_name(n)
            candidates = [explicit] if explicit else ([bundled] if bundled.is_file() else [])
            for path in candidates:
                try:
                    lib = LawLibrary(path, n)
                    break
                except LawLibraryUnavailable as exc:
                    errors.append(str(exc))
            if lib is None and not explicit:
                try:
                    lib = LawLibrary(compile_library(n), n)
                except (LawLibraryUnavailable, OSError) as exc:  # OSError: e.g. an unwritable cache directory
                    errors.append(str(exc))
            _errors[n] = "; ".join(errors) if lib is None else None
            _libs[n] = lib
    return _libs[n]


def preload_bundled() -> None:
    """Load the libraries bundled next to this module now (inside an FMU, while its extraction folder exists:
    see ``fmu_plant.kernel.binding.preload_bundled``)."""
    if os.environ.get(LIBRARY_ENV):
        return
    for path in HERE.glob(library_name(0).replace("n0", "n*")):
        digits = path.name.split("_n")[-1].split(".")[0]
        if digits.isdigit() and int(digits) not in _libs:
            library(int(digits))


def unavailable_reason(n_modes: int) -> str | None:
    """Why ``library(n_modes)`` returned None (None if it is loaded or was not tried)."""
    return _errors.get(int(n_modes))


def reset() -> None:
    """Forget the loaded libraries (the next ``library()`` looks again; for tests)."""
    with _lock:
        _libs.clear()
        _errors.clear()


__all__ = ["Layout", "LawLibrary", "LawLibraryUnavailable", "compile_library", "config_header", "library",
           "preload_bundled", "unavailable_reason", "reset"]
