"""The compiled control laws (issue 10): the native controllers' C (fmu_controller/native) compiled into a
library with a small entry point (law_entry.c), loaded through ctypes (``binding``), behind the numpy laws'
interface (``compiled``). The numpy laws stay the reference and the fallback where no compiler exists."""
from .binding import LawLibraryUnavailable, compile_library, library, unavailable_reason
from .compiled import CompiledFeedforwardLaw, CompiledPDLaw, CompiledSeedLaw, make_law

__all__ = ["LawLibraryUnavailable", "compile_library", "library", "unavailable_reason", "CompiledFeedforwardLaw",
           "CompiledPDLaw", "CompiledSeedLaw", "make_law"]
