/* A minimal FMI 2.0 co-simulation importer in C, as a C/C++ tool loads an FMU: the binary is opened with
 * dlopen(RTLD_LAZY | RTLD_LOCAL) in a process that has no Python in it (tests/test_c_importer.py checks that).
 *
 *   fmi2_host BINARY GUID RESOURCE_URI STEPS H OUT_VR [VR=VALUE ...]
 *
 * instantiate, setup experiment, enter initialization, set the VR=VALUE inputs, exit initialization, then STEPS
 * times: set the inputs, fmi2DoStep(H), get OUT_VR and print "out <t> <value>"; then a step of size 0 (which a
 * correct FMU rejects), terminate, free. Every call that does not return fmi2OK prints "status <call> <status>";
 * the FMU's log messages are printed as "log <status>: <message>". Exit status 0 when the run completed, 1 when
 * the FMU could not be loaded or instantiated, 2 for bad arguments. Build:
 *
 *   cc -I$(python -c "import fmpy, os; print(os.path.dirname(fmpy.__file__))")/c-code fmi2_host.c -o fmi2_host -ldl
 */
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifdef _WIN32 /* the same host for win64 (cross-compiled with mingw-w64, run under wine): LoadLibrary */
#include <windows.h>
#define RTLD_LAZY 0
#define RTLD_LOCAL 0
static void* dlopen(const char* path, int flags)
{
    (void)flags;
    return (void*)LoadLibraryA(path);
}
static void* dlsym(void* lib, const char* name) { return (void*)GetProcAddress((HMODULE)lib, name); }
static const char* dlerror(void) { return "LoadLibrary failed"; }
static int python_loaded(void)
{
    static const char* names[] = {"python3.dll", "python310.dll", "python311.dll", "python312.dll", "python313.dll"};
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (GetModuleHandleA(names[i]) != NULL) return 1;
    return 0;
}
#else
#include <dlfcn.h>
static int python_loaded(void) { return dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL; }
#endif

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                   fmi2String message, ...)
{
    va_list ap;
    (void)env;
    (void)name;
    (void)category;
    va_start(ap, message);
    printf("log %d: ", (int)status);
    vprintf(message, ap);
    printf("\n");
    va_end(ap);
}

#define GET(name)                                                                    \
    fmi2##name##TYPE* name = (fmi2##name##TYPE*)dlsym(lib, "fmi2" #name);            \
    if (name == NULL) {                                                              \
        printf("missing fmi2" #name "\n");                                           \
        return 1;                                                                    \
    }
#define CHECK(call, name)                                                            \
    do {                                                                             \
        fmi2Status st_ = (call);                                                     \
        if (st_ != fmi2OK) printf("status %s %d\n", name, (int)st_);                 \
    } while (0)

int main(int argc, char** argv)
{
    if (argc < 7) {
        fprintf(stderr, "usage: %s BINARY GUID RESOURCE_URI STEPS H OUT_VR [VR=VALUE ...]\n", argv[0]);
        return 2;
    }
    printf("python in process before load: %s\n", python_loaded() ? "yes" : "no");
    void* lib = dlopen(argv[1], RTLD_LAZY | RTLD_LOCAL);
    if (lib == NULL) {
        printf("dlopen: %s\n", dlerror());
        return 1;
    }
    GET(Instantiate) GET(SetupExperiment) GET(EnterInitializationMode) GET(ExitInitializationMode)
    GET(DoStep) GET(GetReal) GET(SetReal) GET(Terminate) GET(FreeInstance)

    int steps = atoi(argv[4]);
    double h = atof(argv[5]);
    fmi2ValueReference out = (fmi2ValueReference)strtoul(argv[6], NULL, 10);
    int n_in = argc - 7;
    fmi2ValueReference* in_vr = calloc(n_in + 1, sizeof *in_vr);
    double* in_value = calloc(n_in + 1, sizeof *in_value);
    for (int i = 0; i < n_in; i++) {
        char* eq = strchr(argv[7 + i], '=');
        if (eq == NULL) {
            fprintf(stderr, "bad input %s (accepted: VR=VALUE)\n", argv[7 + i]);
            return 2;
        }
        in_vr[i] = (fmi2ValueReference)strtoul(argv[7 + i], NULL, 10);
        in_value[i] = atof(eq + 1);
    }

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = Instantiate("host", fmi2CoSimulation, argv[2], argv[3], &callbacks, fmi2False, fmi2False);
    if (c == NULL) {
        printf("instantiate failed\n");
        return 1;
    }
    CHECK(SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0), "fmi2SetupExperiment");
    CHECK(EnterInitializationMode(c), "fmi2EnterInitializationMode");
    if (n_in) CHECK(SetReal(c, in_vr, n_in, in_value), "fmi2SetReal");
    CHECK(ExitInitializationMode(c), "fmi2ExitInitializationMode");
    double t = 0.0, y = 0.0;
    for (int k = 0; k < steps; k++) {
        if (n_in) CHECK(SetReal(c, in_vr, n_in, in_value), "fmi2SetReal");
        CHECK(DoStep(c, t, h, fmi2True), "fmi2DoStep");
        t = (k + 1) * h;
        CHECK(GetReal(c, &out, 1, &y), "fmi2GetReal");
        printf("out %.17g %.17g\n", t, y);
    }
    printf("zero step status %d\n", (int)DoStep(c, t, 0.0, fmi2True));
    CHECK(Terminate(c), "fmi2Terminate");
    FreeInstance(c);
    printf("python in process after run: %s\n", python_loaded() ? "yes" : "no");
    free(in_vr);
    free(in_value);
    return 0;
}
