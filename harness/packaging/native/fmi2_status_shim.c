/* pipe-cosim FMI 2.0 status shim (compiled by `pipe-cosim build`, see harness/packaging/build.py).
 *
 * pythonfmu's export library turns every Python exception into fmi2Fatal and then discards the Python
 * object, so a later call on the same instance can crash the importer; a Python slave cannot return
 * fmi2Error at all. This library is the FMU's binary (binaries/<platform>/<modelIdentifier>.so): it
 * loads pythonfmu's library (libpythonfmu-export.so, next to it) and forwards every FMI call. The
 * Python side never raises; it logs the problem with status fmi2Error and returns normally. The shim
 * passes its own logger to pythonfmu, notes the worst status logged during the call and returns
 * fmi2Error (or fmi2Warning) instead of pythonfmu's fmi2OK / fmi2Discard.
 *
 * Also: the importer's loggingOn is honoured here (pythonfmu always logs to the shim; messages of
 * status fmi2Error and fmi2Fatal always reach the importer, the others only with logging on), '%' in
 * messages is escaped, a serialized state is checked for the FMU's own header before pythonfmu sees
 * it, fmi2GetFMUstate frees a state it is asked to overwrite, and libpython is loaded and the interpreter
 * started (never finalized) when the importing process is not a Python process.
 *
 * Process exit: pythonfmu 0.7.0 keeps its interpreter guard in a static std::shared_ptr and resets it
 * again from an __attribute__((destructor)), which runs after the static destructors at exit: a
 * use-after-free that now and then aborts the importer with a corrupted heap after the simulation.
 * The shim pins itself in memory and registers an exit handler, later than pythonfmu's static
 * constructors and so run before its static destructors, that releases the guard through pythonfmu's
 * exported finalizePythonInterpreter(); the late reset then finds an empty pointer.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#include "fmi2Functions.h"

#ifndef PIPECOSIM_LIBPYTHON
#define PIPECOSIM_LIBPYTHON ""
#endif
#ifndef PIPECOSIM_LIBPYTHON_PATH
#define PIPECOSIM_LIBPYTHON_PATH ""
#endif
#ifndef PIPECOSIM_PYTHON_VERSION
#define PIPECOSIM_PYTHON_VERSION ""
#endif
#ifndef PIPECOSIM_SITE_DIRS
#define PIPECOSIM_SITE_DIRS ""
#endif
#ifndef PIPECOSIM_PYTHON_HOME
#define PIPECOSIM_PYTHON_HOME ""
#endif

#define STATE_MAGIC "pipe-cosim FMU state v1\n"
#define INNER_NAME "libpythonfmu-export.so"

/* -- the wrapped library ------------------------------------------------------------------------ */
static struct {
    void* handle;
    char error[8192];
    fmi2InstantiateTYPE* Instantiate;
    fmi2FreeInstanceTYPE* FreeInstance;
    fmi2SetupExperimentTYPE* SetupExperiment;
    fmi2EnterInitializationModeTYPE* EnterInitializationMode;
    fmi2ExitInitializationModeTYPE* ExitInitializationMode;
    fmi2TerminateTYPE* Terminate;
    fmi2ResetTYPE* Reset;
    fmi2GetRealTYPE* GetReal;
    fmi2GetIntegerTYPE* GetInteger;
    fmi2GetBooleanTYPE* GetBoolean;
    fmi2GetStringTYPE* GetString;
    fmi2SetRealTYPE* SetReal;
    fmi2SetIntegerTYPE* SetInteger;
    fmi2SetBooleanTYPE* SetBoolean;
    fmi2SetStringTYPE* SetString;
    fmi2GetFMUstateTYPE* GetFMUstate;
    fmi2SetFMUstateTYPE* SetFMUstate;
    fmi2FreeFMUstateTYPE* FreeFMUstate;
    fmi2SerializedFMUstateSizeTYPE* SerializedFMUstateSize;
    fmi2SerializeFMUstateTYPE* SerializeFMUstate;
    fmi2DeSerializeFMUstateTYPE* DeSerializeFMUstate;
    fmi2DoStepTYPE* DoStep;
    fmi2GetRealStatusTYPE* GetRealStatus;
    void (*finalize)(void); /* pythonfmu's finalizePythonInterpreter */
} inner;

static pthread_once_t inner_once = PTHREAD_ONCE_INIT;

/* The Python runtime this FMU was built with (harness/packaging/build.py records it), used when the importing process has
 * no Python in it. PIPECOSIM_LIBPYTHON (a path or soname) replaces the recorded libpython, PIPECOSIM_PYTHONPATH
 * (directories separated by ':') the recorded site directories that hold numpy and scipy. */
static const char* recorded_libpython(int i) { return i == 0 ? PIPECOSIM_LIBPYTHON_PATH : PIPECOSIM_LIBPYTHON; }

static int version_matches(const char* version)
{
    size_t n = strlen(PIPECOSIM_PYTHON_VERSION);
    return n == 0 || (version != NULL && strncmp(version, PIPECOSIM_PYTHON_VERSION, n) == 0 && version[n] == '.');
}

/* Put the site directories on sys.path of the interpreter started here (GIL held) and check that numpy and
 * scipy import. 0 on success; otherwise inner.error says what is missing. */
static int add_site_dirs(void)
{
    int (*run)(const char*, void*) = (int (*)(const char*, void*))dlsym(RTLD_DEFAULT, "PyRun_SimpleStringFlags");
    if (run == NULL) {
        snprintf(inner.error, sizeof inner.error, "the Python runtime lacks PyRun_SimpleStringFlags");
        return -1;
    }
    const char* env = getenv("PIPECOSIM_PYTHONPATH");
    const char* dirs = env != NULL && env[0] != '\0' ? env : PIPECOSIM_SITE_DIRS;
    static const char head[] = "import os, site\nfor d in b'";
    static const char tail[] = "'.split(b':'):\n    d and site.addsitedir(os.fsdecode(d))\n";
    size_t len = strlen(dirs);
    char* code = malloc(sizeof head + 4 * len + sizeof tail);
    if (code == NULL) {
        snprintf(inner.error, sizeof inner.error, "out of memory");
        return -1;
    }
    char* end = code + sprintf(code, "%s", head);
    for (size_t i = 0; i < len; i++) end += sprintf(end, "\\x%02x", (unsigned char)dirs[i]); /* any bytes */
    strcpy(end, tail);
    int failed = run(code, NULL) != 0;
    free(code);
    if (!failed) failed = run("import numpy, scipy.linalg\n", NULL) != 0; /* traceback on stderr */
    if (failed) {
        snprintf(inner.error, sizeof inner.error,
                 "the embedded Python %s cannot import numpy and scipy from the site directories '%s'%s; set the "
                 "environment variable PIPECOSIM_PYTHONPATH to the site-packages directories (separated by ':') of a "
                 "Python %s installation with numpy and scipy",
                 PIPECOSIM_PYTHON_VERSION, dirs, env != NULL && env[0] != '\0' ? " (from PIPECOSIM_PYTHONPATH)" : "",
                 PIPECOSIM_PYTHON_VERSION);
        return -1;
    }
    return 0;
}

/* The installation prefix of the libpython just loaded, for Py_SetPythonHome: without it the interpreter derives
 * its prefix from the first "python3" on the importer's PATH, which may be another installation of the same
 * version, and then imports that one's standard library (numpy fails on a foreign datetime module).
 * PIPECOSIM_PYTHONHOME if set; else the nearest of the library's ancestor directories P with
 * P/lib/pythonX.Y/os.py; else the prefix recorded at build time. NULL when none exists. */
static const char* python_home(void* symbol, const char* version)
{
    static char home[4096];
    const char* env = getenv("PIPECOSIM_PYTHONHOME");
    if (env != NULL && env[0] != '\0') return env;
    char xy[16] = "";
    const char* dot = version ? strchr(version, '.') : NULL;
    if (dot != NULL) {
        size_t n = strspn(dot + 1, "0123456789");
        snprintf(xy, sizeof xy, "%.*s", (int)(dot + 1 + n - version), version);
    }
    Dl_info info;
    if (xy[0] && symbol != NULL && dladdr(symbol, &info) && info.dli_fname != NULL) {
        snprintf(home, sizeof home, "%s", info.dli_fname);
        for (int up = 0; up < 4; up++) {
            char* slash = strrchr(home, '/');
            if (slash == NULL || slash == home) break;
            *slash = '\0';
            char probe[4200];
            snprintf(probe, sizeof probe, "%s/lib/python%s/os.py", home, xy);
            FILE* f = fopen(probe, "r");
            if (f != NULL) {
                fclose(f);
                return home;
            }
        }
    }
    return PIPECOSIM_PYTHON_HOME[0] ? PIPECOSIM_PYTHON_HOME : NULL;
}

/* pythonfmu's library needs the Python C API in the process, with global visibility (numpy's extension modules
 * need it too); a C importer that opened this library with local scope has none. 0 when Python is ready;
 * otherwise inner.error says why. */
static int load_python(void)
{
    void* initialized = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    int loaded_here = initialized == NULL;
    const char* version = NULL; /* Py_GetVersion() of the runtime loaded here */
    if (initialized == NULL) {
        const char* env = getenv("PIPECOSIM_LIBPYTHON");
        const char* from_env = env != NULL && env[0] != '\0' ? env : NULL;
        char tried[4096] = "";
        size_t used = 0;
        for (int i = 0; i < 2 && initialized == NULL; i++) {
            const char* candidate = from_env != NULL ? (i == 0 ? from_env : NULL) : recorded_libpython(i);
            if (candidate == NULL || candidate[0] == '\0') continue;
            void* handle = dlopen(candidate, RTLD_NOW | RTLD_GLOBAL);
            if (handle != NULL) {
                initialized = dlsym(handle, "Py_IsInitialized");
                if (initialized == NULL && used < sizeof tried)
                    used += snprintf(tried + used, sizeof tried - used, "%s%s: not a Python runtime", used ? "; " : "",
                                     candidate);
            } else if (used < sizeof tried) {
                used += snprintf(tried + used, sizeof tried - used, "%s%s", used ? "; " : "", dlerror());
            }
        }
        if (initialized == NULL) {
            snprintf(inner.error, sizeof inner.error,
                     "no Python runtime for this FMU (tried: %s). The FMU runs its model in Python %s with numpy and "
                     "scipy; set the environment variable PIPECOSIM_LIBPYTHON to the path of a libpython%s shared "
                     "library (and PIPECOSIM_PYTHONPATH to its site-packages)",
                     used ? tried : from_env != NULL ? from_env : "nothing recorded at build time",
                     PIPECOSIM_PYTHON_VERSION, PIPECOSIM_PYTHON_VERSION);
            return -1;
        }
        const char* (*get_version)(void) = (const char* (*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
        version = get_version != NULL ? get_version() : NULL;
        const char* pythonpath = getenv("PIPECOSIM_PYTHONPATH");
        if (!version_matches(version) && (pythonpath == NULL || pythonpath[0] == '\0')) {
            snprintf(inner.error, sizeof inner.error,
                     "the Python runtime %s is version %.20s, this FMU was built with Python %s and records that "
                     "version's site-packages; use a libpython%s, or set PIPECOSIM_PYTHONPATH to site-packages with "
                     "numpy and scipy for this version",
                     from_env != NULL ? from_env : PIPECOSIM_LIBPYTHON_PATH, version ? version : "?",
                     PIPECOSIM_PYTHON_VERSION, PIPECOSIM_PYTHON_VERSION);
            return -1;
        }
    }
    /* Start the interpreter here, once, if nobody has: pythonfmu would otherwise start it on its own thread
     * and finalize it at exit, after numpy's and OpenBLAS's exit handlers have run (a crash at exit). The
     * interpreter started here is never finalized; the GIL is released for PyGILState_Ensure. */
    int (*is_initialized)(void) = (int (*)(void))initialized;
    void (*initialize_ex)(int) = (void (*)(int))dlsym(RTLD_DEFAULT, "Py_InitializeEx");
    void* (*save_thread)(void) = (void* (*)(void))dlsym(RTLD_DEFAULT, "PyEval_SaveThread");
    if (!is_initialized()) {
        if (initialize_ex == NULL || save_thread == NULL) {
            snprintf(inner.error, sizeof inner.error, "the Python runtime lacks Py_InitializeEx/PyEval_SaveThread");
            return -1;
        }
        if (loaded_here) {
            const char* home = python_home(initialized, version);
            void (*set_home)(const wchar_t*) = (void (*)(const wchar_t*))dlsym(RTLD_DEFAULT, "Py_SetPythonHome");
            wchar_t* (*decode)(const char*, size_t*) = (wchar_t* (*)(const char*, size_t*))dlsym(
                RTLD_DEFAULT, "Py_DecodeLocale");
            if (home != NULL && set_home != NULL && decode != NULL) {
                wchar_t* whome = decode(home, NULL); /* kept: Python keeps the pointer */
                if (whome != NULL) set_home(whome);
            }
        }
        initialize_ex(0); /* 0: leave the importer's signal handlers alone */
        int status = add_site_dirs();
        save_thread();
        return status;
    }
    return 0;
}

#define LOAD(name)                                                                                   \
    inner.name = (fmi2##name##TYPE*)dlsym(inner.handle, "fmi2" #name);                              \
    if (inner.name == NULL) {                                                                        \
        snprintf(inner.error, sizeof inner.error, "%s lacks fmi2" #name, path);                      \
        inner.handle = NULL;                                                                         \
        return;                                                                                      \
    }

static void release_python_guard(void)
{
    if (inner.finalize != NULL) inner.finalize();
}

static void load_inner(void)
{
    Dl_info info;
    char path[4096];
    if (!dladdr((void*)&load_inner, &info) || info.dli_fname == NULL) {
        snprintf(inner.error, sizeof inner.error, "cannot locate the FMU binary directory");
        return;
    }
    const char* slash = strrchr(info.dli_fname, '/');
    size_t dir = slash ? (size_t)(slash - info.dli_fname) + 1 : 0;
    if (dir + sizeof INNER_NAME >= sizeof path) {
        snprintf(inner.error, sizeof inner.error, "FMU binary path too long");
        return;
    }
    memcpy(path, info.dli_fname, dir);
    memcpy(path + dir, INNER_NAME, sizeof INNER_NAME);
    if (load_python() != 0) return;
    inner.handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (inner.handle == NULL) {
        snprintf(inner.error, sizeof inner.error, "cannot load %s: %s", path, dlerror());
        return;
    }
    LOAD(Instantiate) LOAD(FreeInstance) LOAD(SetupExperiment) LOAD(EnterInitializationMode)
    LOAD(ExitInitializationMode) LOAD(Terminate) LOAD(Reset) LOAD(GetReal) LOAD(GetInteger)
    LOAD(GetBoolean) LOAD(GetString) LOAD(SetReal) LOAD(SetInteger) LOAD(SetBoolean) LOAD(SetString)
    LOAD(GetFMUstate) LOAD(SetFMUstate) LOAD(FreeFMUstate) LOAD(SerializedFMUstateSize)
    LOAD(SerializeFMUstate) LOAD(DeSerializeFMUstate) LOAD(DoStep) LOAD(GetRealStatus)
    *(void**)&inner.finalize = dlsym(inner.handle, "finalizePythonInterpreter");
    if (inner.finalize != NULL) {
        /* stay loaded until exit, so that the handler below runs at exit and not at an importer's dlclose */
        dlopen(info.dli_fname, RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
        atexit(release_python_guard);
    }
}

/* -- one instance ----------------------------------------------------------------------------------- */
typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host; /* the importer's callbacks */
    fmi2CallbackFunctions mine; /* given to pythonfmu; must outlive the instance */
    fmi2Status worst;           /* worst status logged during the current call */
    int logging_on;
    char* instance_name;
    char* guid;
} Shim;

static void forward_log(Shim* s, fmi2String name, fmi2Status status, fmi2String category, fmi2String message)
{
    if (s->host.logger == NULL || !(s->logging_on || status >= fmi2Error)) return;
    /* the message is a printf format for the importer: escape '%' */
    size_t n = 0, len = message ? strlen(message) : 0;
    char* escaped = malloc(2 * len + 1);
    if (escaped == NULL) return;
    for (size_t i = 0; i < len; i++) {
        escaped[n++] = message[i];
        if (message[i] == '%') escaped[n++] = '%';
    }
    escaped[n] = '\0';
    s->host.logger(s->host.componentEnvironment, name, status, category ? category : "", escaped);
    free(escaped);
}

static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status, fmi2String category,
                        fmi2String message, ...)
{
    Shim* s = (Shim*)env;
    if (s == NULL) return;
    if (status > s->worst && status <= fmi2Fatal) s->worst = status;
    forward_log(s, name, status, category, message);
}

static void own_log(Shim* s, fmi2Status status, const char* message)
{
    if (s == NULL) return;
    forward_log(s, s->instance_name, status, status >= fmi2Error ? "logStatusError" : "logAll", message);
}

static fmi2Status begin(Shim* s)
{
    s->worst = fmi2OK;
    return fmi2OK;
}

/* pythonfmu's status of the call, corrected by what the Python side logged during it */
static fmi2Status finish(Shim* s, fmi2Status st)
{
    fmi2Status logged = s->worst;
    s->worst = fmi2OK;
    if (st == fmi2Fatal || st == fmi2Error) return st;
    if (logged >= fmi2Error) return logged;
    if (logged == fmi2Warning && st == fmi2OK) return fmi2Warning;
    return st;
}

#define S ((Shim*)c)
#define GUARD                        \
    if (c == NULL) return fmi2Error; /* no instance: fmi2Instantiate failed and returned NULL */
#define FORWARD(call) \
    do { GUARD begin(S); return finish(S, call); } while (0)

static char* copy_string(const char* text)
{
    size_t n = text ? strlen(text) : 0;
    char* out = malloc(n + 1);
    if (out) {
        if (n) memcpy(out, text, n);
        out[n] = '\0';
    }
    return out;
}

/* -- FMI 2.0 API ------------------------------------------------------------------------------------ */
const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char* fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions* functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    pthread_once(&inner_once, load_inner);
    if (inner.handle == NULL) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Error, "logStatusError", "%s",
                              inner.error);
        return NULL;
    }
    Shim* s = calloc(1, sizeof(Shim));
    if (s == NULL) return NULL;
    if (functions) s->host = *functions;
    s->mine = s->host;
    s->mine.logger = shim_logger;
    s->mine.componentEnvironment = s;
    s->logging_on = loggingOn == fmi2True;
    s->instance_name = copy_string(instanceName);
    s->guid = copy_string(fmuGUID);
    if (fmuType != fmi2CoSimulation) {
        own_log(s, fmi2Error, "this FMU supports co-simulation only");
    } else {
        s->inner = inner.Instantiate(instanceName, fmuType, fmuGUID, fmuResourceLocation, &s->mine, visible,
                                     fmi2True);
    }
    if (s->inner == NULL) {
        free(s->instance_name);
        free(s->guid);
        free(s);
        return NULL;
    }
    s->worst = fmi2OK;
    return s;
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c == NULL) return;
    inner.FreeInstance(S->inner);
    free(S->instance_name);
    free(S->guid);
    free(S);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    GUARD
    (void)nCategories;
    (void)categories;
    S->logging_on = loggingOn == fmi2True;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    FORWARD(inner.SetupExperiment(S->inner, toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) { FORWARD(inner.EnterInitializationMode(S->inner)); }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) { FORWARD(inner.ExitInitializationMode(S->inner)); }
fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(inner.Terminate(S->inner)); }
fmi2Status fmi2Reset(fmi2Component c) { FORWARD(inner.Reset(S->inner)); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[])
{
    FORWARD(inner.GetReal(S->inner, vr, nvr, value));
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[])
{
    FORWARD(inner.GetInteger(S->inner, vr, nvr, value));
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[])
{
    FORWARD(inner.GetBoolean(S->inner, vr, nvr, value));
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[])
{
    FORWARD(inner.GetString(S->inner, vr, nvr, value));
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[])
{
    FORWARD(inner.SetReal(S->inner, vr, nvr, value));
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[])
{
    FORWARD(inner.SetInteger(S->inner, vr, nvr, value));
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[])
{
    FORWARD(inner.SetBoolean(S->inner, vr, nvr, value));
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[])
{
    FORWARD(inner.SetString(S->inner, vr, nvr, value));
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate* FMUstate)
{
    GUARD
    begin(S);
    if (FMUstate == NULL) {
        own_log(S, fmi2Error, "fmi2GetFMUstate: FMUstate pointer is NULL");
        return fmi2Error;
    }
    if (*FMUstate != NULL) { /* overwrite: free the old state first */
        fmi2Status st = inner.FreeFMUstate(S->inner, FMUstate);
        if (st != fmi2OK) return finish(S, st);
        *FMUstate = NULL;
    }
    return finish(S, inner.GetFMUstate(S->inner, FMUstate));
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    GUARD
    if (FMUstate == NULL) {
        own_log(S, fmi2Error, "fmi2SetFMUstate: FMUstate is NULL");
        return fmi2Error;
    }
    FORWARD(inner.SetFMUstate(S->inner, FMUstate));
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate* FMUstate)
{
    GUARD
    if (FMUstate == NULL || *FMUstate == NULL) return fmi2OK;
    begin(S);
    fmi2Status st = inner.FreeFMUstate(S->inner, FMUstate);
    *FMUstate = NULL;
    return finish(S, st);
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t* size)
{
    FORWARD(inner.SerializedFMUstateSize(S->inner, FMUstate, size));
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[], size_t size)
{
    FORWARD(inner.SerializeFMUstate(S->inner, FMUstate, serializedState, size));
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate* FMUstate)
{
    GUARD
    /* only states written by this FMU (same GUID) reach pythonfmu */
    size_t magic = sizeof STATE_MAGIC - 1, guid = strlen(S->guid);
    if (serializedState == NULL || size < magic + guid + 1 || memcmp(serializedState, STATE_MAGIC, magic) != 0 ||
        memcmp(serializedState + magic, S->guid, guid) != 0 || serializedState[magic + guid] != '\n') {
        char msg[512];
        snprintf(msg, sizeof msg, "fmi2DeSerializeFMUstate: the %zu bytes are not a state serialized by this FMU "
                 "(accepted: bytes from fmi2SerializeFMUstate of an FMU with guid %s)", size, S->guid);
        own_log(S, fmi2Error, msg);
        return fmi2Error;
    }
    FORWARD(inner.DeSerializeFMUstate(S->inner, serializedState, size, FMUstate));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[], size_t nUnknown,
                                        const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                        const fmi2Real dvKnown[], fmi2Real dvUnknown[])
{
    GUARD
    own_log(S, fmi2Error, "fmi2GetDirectionalDerivative is not supported (providesDirectionalDerivative=false)");
    return fmi2Error;
}
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[])
{
    GUARD
    own_log(S, fmi2Error, "fmi2SetRealInputDerivatives is not supported (canInterpolateInputs=false)");
    return fmi2Error;
}
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[])
{
    GUARD
    own_log(S, fmi2Error, "fmi2GetRealOutputDerivatives is not supported (maxOutputDerivativeOrder=0)");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    FORWARD(inner.DoStep(S->inner, currentCommunicationPoint, communicationStepSize,
                         noSetFMUStatePriorToCurrentPoint));
}
fmi2Status fmi2CancelStep(fmi2Component c)
{
    GUARD
    own_log(S, fmi2Error, "fmi2CancelStep is not supported (canRunAsynchronuously=false)");
    return fmi2Error;
}
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value)
{
    GUARD
    own_log(S, fmi2Error, "fmi2GetStatus is not supported (the FMU never returns fmi2Pending)");
    return fmi2Error;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value)
{
    FORWARD(inner.GetRealStatus(S->inner, s, value));
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value)
{
    GUARD
    own_log(S, fmi2Error, "fmi2GetIntegerStatus is not supported");
    return fmi2Error;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value)
{
    GUARD
    if (s == fmi2Terminated && value != NULL) { /* the slave never asks to stop the simulation */
        *value = fmi2False;
        return fmi2OK;
    }
    own_log(S, fmi2Error, "fmi2GetBooleanStatus: only fmi2Terminated is supported");
    return fmi2Error;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value)
{
    GUARD
    own_log(S, fmi2Error, "fmi2GetStringStatus is not supported");
    return fmi2Error;
}
