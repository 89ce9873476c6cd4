"""The native plant's model data: the compiled kernel's coefficient tensors of the built parameter set.

``plant_data_sources`` writes ``plant_data.c``/``plant_data.h`` with fmu_plant.kernel.source (one ``pk_model``
initialiser per variant) and ``plant_config`` the part of model_config.h that selects them. Two variants are
compiled in, the layers' own stiffness on and off (``piezo_stiffness``, the switch between the study's two
configurations "full" and "seed-appendix"), so one native FMU runs both; every other parameter that enters
the integrals is compiled in with its built value.
"""
from __future__ import annotations

from pathlib import Path

#: the kernel's C sources compiled into the native plant
KERNEL_SOURCES = ("fmu_plant/kernel/pipe_kernel.c",)
#: parameters with a variant per value compiled in (settable before initialisation, like the Python FMU's)
VARIANT_PARAMETERS = ("piezo_stiffness",)


def kernel_sources(source_root: Path) -> list[Path]:
    return [source_root / f for f in KERNEL_SOURCES]


def _parameters(slave, ports):
    from fmu_plant.fmi.plant import ENUMERATIONS
    from fmu_plant.parameters import PARAMETER_SPECS, PlantParameters

    values = {}
    for spec in PARAMETER_SPECS:
        v = slave._values[spec.name]
        values[spec.name] = ENUMERATIONS[spec.name].items[int(v) - 1] if spec.name in ENUMERATIONS else v
    return PlantParameters().replace(**values)


def plant_data_sources(slave, ports, n_modes: int, out_dir: Path) -> list[Path]:
    """plant_data.c and plant_data.h in out_dir: the kernel data for piezo_stiffness false and true."""
    from fmu_plant.kernel.source import model_source
    from fmu_plant.model import PipeModel

    params = _parameters(slave, ports)
    bodies, decls = [], []
    for stiff in (False, True):
        name = f"plant_data_{'stiff' if stiff else 'bare'}"
        c, _ = model_source(PipeModel(params.replace(piezo_stiffness=stiff), n_modes), name, "plant_data.h")
        bodies.append(c.replace('#include "plant_data.h"\n', ""))
        decls.append(f"extern const pk_model {name};\nextern const pk_hub {name}_hub;")
    header = ("/* plant_data.h: the native plant's compiled model data (generated). */\n#ifndef PLANT_DATA_H\n"
              "#define PLANT_DATA_H\n#include \"pipe_kernel.h\"\n" + "\n".join(decls) + "\n#endif\n")
    out_dir = Path(out_dir)
    (out_dir / "plant_data.h").write_text(header)
    (out_dir / "plant_data.c").write_text('#include "plant_data.h"\n' + "\n".join(bodies))
    return [out_dir / "plant_data.c"]


def plant_config(slave, ports, n_modes: int) -> str:
    """model_config.h lines of the plant: PLANT_MODEL(values) picks the variant of piezo_stiffness."""
    return ('#include "plant_data.h"\n'
            "#define PLANT_MODEL(values) ((values)[VR_piezo_stiffness] != 0.0 ? &plant_data_stiff : "
            "&plant_data_bare)")
