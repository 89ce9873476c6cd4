"""Finding the C compiler that ``pipe-cosim build`` compiles with (the status shim, the plant kernel, the native FMUs).

Order: ``--cc``, then ``$CC``, then ``cc`` and ``gcc`` on PATH. A compiler that was named but does not exist is an
error (the user asked for it); no compiler at all is not: the build then makes what needs none and says what it
left out and what to install (``NO_COMPILER``).
"""
from __future__ import annotations

import os
import shlex
import shutil

from harness.packaging.metadata import BuildError

#: What to install, for the message of a build without a compiler.
INSTALL_HINT = ("install a C compiler (Debian/Ubuntu: apt-get install gcc; Fedora: dnf install gcc; macOS: "
                "xcode-select --install) or name one with --cc or $CC")
#: What a build without a C compiler leaves out.
NO_COMPILER = ("no C compiler found (cc, gcc): the Python FMUs get pythonfmu's own binary, which reports errors as "
               "fmi2Discard or log messages instead of fmi2Error, and the native FMUs that need no Python are not "
               "built; " + INSTALL_HINT)


def find_compiler(explicit: str | None = None) -> list[str] | None:
    """The compiler command (program and its own arguments, e.g. ``$CC = "gcc -m64"``), or None when there is none."""
    named, source = (explicit, "--cc") if explicit else (os.environ.get("CC"), "$CC")
    if named:
        words = shlex.split(named)
        program = shutil.which(words[0]) if words else None
        if program is None:
            raise BuildError(f"C compiler {named!r} (from {source}) not found; {INSTALL_HINT}")
        return [program, *words[1:]]
    found = shutil.which("cc") or shutil.which("gcc")
    return [found] if found else None
