/* fmi3_host.c: a minimal FMI 3.0 co-simulation importer in plain C (tests/test_fmi3_c_host.py).
 *
 *   fmi3_host LIBRARY TOKEN STEPS H OUT_VR OUT_SIZE [VR=V1[,V2...]]...
 *
 * Loads the FMU's binary (dlopen with RTLD_LOCAL, or LoadLibrary on Windows), instantiates it for
 * co-simulation, sets the given Float64 variables (scalars or whole arrays) in Initialization Mode, steps STEPS
 * times by H, and prints after every step "out <k> <value>" for each element of the Float64 variable OUT_VR
 * (OUT_SIZE elements). Then it checks that a zero step is refused with fmi3Error and prints "refused ok".
 * Log messages go to stderr. Exit status 0 when every call behaved.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

#ifdef _WIN32
#include <windows.h>
#define LOAD(path) ((void*)LoadLibraryA(path))
#define SYMBOL(lib, name) ((void*)GetProcAddress((HMODULE)(lib), name))
#else
#include <dlfcn.h>
#define LOAD(path) dlopen(path, RTLD_NOW | RTLD_LOCAL)
#define SYMBOL(lib, name) dlsym(lib, name)
#endif

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category, fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%s, status %d] %s\n", category, (int)status, message);
}

#define GET(type, name)                                                     \
    type name = (type)SYMBOL(lib, #name);                                   \
    if (name == NULL) {                                                     \
        fprintf(stderr, "symbol %s not found\n", #name);                    \
        return 2;                                                           \
    }

int main(int argc, char** argv)
{
    if (argc < 7) {
        fprintf(stderr, "usage: fmi3_host LIBRARY TOKEN STEPS H OUT_VR OUT_SIZE [VR=V1[,V2...]]...\n");
        return 2;
    }
    void* lib = LOAD(argv[1]);
    if (lib == NULL) {
        fprintf(stderr, "cannot load %s\n", argv[1]);
        return 2;
    }
    GET(fmi3InstantiateCoSimulationTYPE*, fmi3InstantiateCoSimulation)
    GET(fmi3EnterInitializationModeTYPE*, fmi3EnterInitializationMode)
    GET(fmi3ExitInitializationModeTYPE*, fmi3ExitInitializationMode)
    GET(fmi3SetFloat64TYPE*, fmi3SetFloat64)
    GET(fmi3GetFloat64TYPE*, fmi3GetFloat64)
    GET(fmi3DoStepTYPE*, fmi3DoStep)
    GET(fmi3TerminateTYPE*, fmi3Terminate)
    GET(fmi3FreeInstanceTYPE*, fmi3FreeInstance)
    int steps = atoi(argv[3]);
    double h = atof(argv[4]);
    fmi3ValueReference out_vr = (fmi3ValueReference)strtoul(argv[5], NULL, 10);
    size_t out_size = (size_t)strtoul(argv[6], NULL, 10);
    fmi3Instance inst = fmi3InstantiateCoSimulation("host", argv[2], NULL, fmi3False, fmi3False, fmi3False,
                                                    fmi3False, NULL, 0, NULL, logger, NULL);
    if (inst == NULL) {
        fprintf(stderr, "fmi3InstantiateCoSimulation returned NULL\n");
        return 1;
    }
    if (fmi3EnterInitializationMode(inst, fmi3False, 0.0, 0.0, fmi3False, 0.0) != fmi3OK) return 1;
    for (int a = 7; a < argc; a++) {
        char* eq = strchr(argv[a], '=');
        if (eq == NULL) return 2;
        fmi3ValueReference vr = (fmi3ValueReference)strtoul(argv[a], NULL, 10);
        double values[64];
        size_t n = 0;
        for (char* p = eq + 1; *p && n < 64;) {
            values[n++] = strtod(p, &p);
            if (*p == ',') p++;
        }
        if (fmi3SetFloat64(inst, &vr, 1, values, n) != fmi3OK) return 1;
    }
    if (fmi3ExitInitializationMode(inst) != fmi3OK) return 1;
    double* out = calloc(out_size ? out_size : 1, sizeof(double));
    fmi3Boolean event, terminate, early;
    fmi3Float64 last;
    double t = 0.0;
    for (int k = 1; k <= steps; k++) {
        if (fmi3DoStep(inst, t, h, fmi3True, &event, &terminate, &early, &last) != fmi3OK) return 1;
        t = k * h;
        if (fmi3GetFloat64(inst, &out_vr, 1, out, out_size) != fmi3OK) return 1;
        for (size_t e = 0; e < out_size; e++) printf("out %d %.17g\n", k, out[e]);
    }
    if (fmi3DoStep(inst, t, 0.0, fmi3True, &event, &terminate, &early, &last) != fmi3Error) return 1;
    printf("refused ok\n");
    fmi3Terminate(inst);
    fmi3FreeInstance(inst);
    free(out);
    return 0;
}
