"""The compiled plant kernel (issue 10): coefficient tensors of the residual (``tensors``), the C kernel
(pipe_kernel.h / pipe_kernel.c) with its ctypes binding and build (``binding``), and the model data as C
source for native FMUs (``source``). ``fmu_plant.integrators.NewmarkIntegrator`` uses it when it is built."""
from .binding import KernelUnavailable, compile_library, kernel_model, library, unavailable_reason
from .source import model_source, write_model_source

__all__ = ["KernelUnavailable", "compile_library", "kernel_model", "library", "unavailable_reason", "model_source",
           "write_model_source"]
