#!/bin/sh
# Build fmusim (the Reference FMUs' command-line simulator, FMI 1.0/2.0/3.0) from a checkout of
# modelica/Reference-FMUs with the system's libraries instead of the self-built ones its CMakeLists.txt expects.
#
#   apt-get install -y libxml2-dev zlib1g-dev libminizip-dev libsundials-dev    # Debian 12
#   git clone --branch v0.0.39 https://github.com/modelica/Reference-FMUs REFERENCE_FMUS_DIR
#   tools/build_fmusim.sh REFERENCE_FMUS_DIR BUILD_DIR     # -> BUILD_DIR/fmusim
#
# Tested with v0.0.39 on Debian 12 (gcc 12, SUNDIALS 6.4: SUN_COMM_NULL, new in SUNDIALS 7, is NULL there;
# fmusim's own copy of minizip is replaced by libminizip). Nothing of the checkout is kept in this repository.
set -eu
SRC=${1:?usage: build_fmusim.sh REFERENCE_FMUS_DIR OUT_DIR}
OUT=${2:?usage: build_fmusim.sh REFERENCE_FMUS_DIR OUT_DIR}
CC=${CC:-cc}
VERSION=${FMUSIM_VERSION:-$(cd "$SRC" && (git describe --tags 2>/dev/null || echo unknown))}  # a plain archive: set FMUSIM_VERSION
mkdir -p "$OUT"
cd "$SRC/fmusim"
$CC -O2 -std=gnu11 "-DFMUSIM_VERSION=\"$VERSION\"" -DSUN_COMM_NULL=NULL -I. -I../include -I/usr/include/libxml2 \
    -I/usr/include/minizip \
    ../src/FMI.c ../src/FMI1.c ../src/FMI2.c ../src/FMI3.c ../src/structured_variable_name.yy.c \
    ../src/structured_variable_name.tab.c csv.c FMIUtil.c FMIEuler.c FMICVode.c FMIModelDescription.c FMIRecorder.c \
    FMIZip.c FMISimulation.c FMIStaticInput.c FMI1CSSimulation.c FMI1MESimulation.c FMI2CSSimulation.c \
    FMI2MESimulation.c FMI3CSSimulation.c FMI3MESimulation.c FMIBuildDescription.c fmusim.c miniunzip.c \
    -o "$OUT/fmusim" -lxml2 -lminizip -lz -lsundials_cvode -lsundials_nvecserial -lm -ldl
echo "$OUT/fmusim ($VERSION)"
