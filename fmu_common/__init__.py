"""FMU-side machinery shared by every pipe-cosim FMU (the exporting side; the importing side is ``harness``).

- ``ports``: the variable metadata (units, ranges, dependencies) the adapters and the packaging share;
- ``slave``: ``GuardedSlave``, the pythonfmu base that never raises into pythonfmu, checks every value and
  keeps the whole state as deep copies;
- ``state``: the bytes form of a saved FMU state.

The plant's adapter (``fmu_plant.fmi``) and the controllers' (``fmu_controller.fmu``) build on it; it imports
neither the physics nor the control laws.
"""



def _version() -> str:
    """The project's version: the installed package's metadata (pyproject.toml is its one source)."""
    from importlib import metadata

    try:
        return metadata.version("pipe-cosim")
    except metadata.PackageNotFoundError:  # a source tree put on sys.path by hand: read pyproject.toml
        import re
        from pathlib import Path

        pyproject = Path(__file__).resolve().parent.parent / "pyproject.toml"
        found = re.search(r'^version = "([^"]+)"', pyproject.read_text(), re.M) if pyproject.is_file() else None
        return found.group(1) if found else "unknown"


#: The project version. Inside an FMU this line is the literal version of the build (``pipe-cosim build``
#: writes it), so an FMU reports the version it was built from, whatever is installed where it runs.
VERSION = _version()
#: Identifies this copy of the FMU code; every FMU reports it in its String variable ``fmu_code``.
CODE_MARKER = f"pipe-cosim {VERSION}"
