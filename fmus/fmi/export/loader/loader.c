/* flexrobot: the FMU's model library for hosts without a Python interpreter.
 *
 * pythonfmu's export library (../pythonfmu, built as _pythonfmu_export.so) calls CPython's C API
 * but does not link libpython: a Python host (fmpy, libcosimpy, ecospy) provides the symbols.
 * A host without Python (the `ecos` command-line tool, FMU checkers, C++ masters) cannot even
 * load it: dlopen fails with "undefined symbol: _Py_NoneStruct" (PythonFMU issue #202), and the
 * `ecos` CLI then crashes in fmi2_freeInstance instead of reporting the failed load.
 *
 * This library is what such a host loads as binaries/linux64/<modelIdentifier>.so. On the first
 * FMI call that needs the FMU it
 *   1. looks for CPython in the process (dlsym(RTLD_DEFAULT, "Py_IsInitialized")); if there is
 *      none, it loads libpython with RTLD_GLOBAL: $FLEXROBOT_LIBPYTHON, else the `libpython=` line
 *      of flexrobot-python.cfg beside it, which flexrobot.build writes from the Python that built
 *      the FMU; it also sets PYTHONHOME and PYTHONPATH, when unset, from the file's `home=` and
 *      `path=` lines, so that the embedded interpreter finds numpy, scipy and pythonfmu;
 *   2. loads the export library beside itself (_pythonfmu_export.so, RTLD_LOCAL) and forwards
 *      every FMI 2.0 co-simulation function to it.
 * In a Python host step 1 finds the interpreter and changes nothing. A failure is reported
 * through the host's logger at fmi2Instantiate (which then returns NULL), never as a crash.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef FR_LOADER_SHA256
#define FR_LOADER_SHA256 "unknown"
#endif

#define FR_EXPORT_NAME "_pythonfmu_export.so"
#define FR_CONFIG_NAME "flexrobot-python.cfg"

/* found by flexrobot.build (a stale loader is refused) */
__attribute__((used, visibility("default"))) const char fr_loader_sha256[] = "FLEXROBOT_LOADER_SHA256=" FR_LOADER_SHA256;

static pthread_once_t once = PTHREAD_ONCE_INIT;
static void *real = NULL;
static char why[1024] = "";

#define FR_FUNCTIONS(X) \
    X(fmi2GetTypesPlatform) X(fmi2GetVersion) X(fmi2SetDebugLogging) X(fmi2Instantiate) X(fmi2FreeInstance) \
    X(fmi2SetupExperiment) X(fmi2EnterInitializationMode) X(fmi2ExitInitializationMode) X(fmi2Terminate) \
    X(fmi2Reset) X(fmi2GetReal) X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) \
    X(fmi2SetInteger) X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate) \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate) X(fmi2DeSerializeFMUstate) \
    X(fmi2GetDirectionalDerivative) X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) \
    X(fmi2DoStep) X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus) \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#define FR_POINTER(name) static name##TYPE *p_##name = NULL;
FR_FUNCTIONS(FR_POINTER)

/* the value of `key=` in the config file (empty when absent) */
static void config_value(const char *cfg, const char *key, char *out, size_t size)
{
    out[0] = 0;
    FILE *f = fopen(cfg, "r");
    if (!f) return;
    char line[8192];
    size_t k = strlen(key);
    while (fgets(line, sizeof line, f)) {
        if (strncmp(line, key, k) == 0 && line[k] == '=') {
            size_t n = strcspn(line + k + 1, "\r\n");
            if (n >= size) n = size - 1;
            memcpy(out, line + k + 1, n);
            out[n] = 0;
            break;
        }
    }
    fclose(f);
}

static void load(void)
{
    Dl_info info;
    if (!dladdr((void *)&load, &info) || !info.dli_fname) {
        snprintf(why, sizeof why, "cannot locate the FMU's binary folder (dladdr failed)");
        return;
    }
    char path[4096], cfg[4096];
    const char *slash = strrchr(info.dli_fname, '/');
    size_t dir = slash ? (size_t)(slash - info.dli_fname + 1) : 0;
    if (dir + sizeof FR_EXPORT_NAME + sizeof FR_CONFIG_NAME > sizeof path) {
        snprintf(why, sizeof why, "the FMU's binary folder path is too long");
        return;
    }
    memcpy(path, info.dli_fname, dir);
    memcpy(cfg, info.dli_fname, dir);
    memcpy(path + dir, FR_EXPORT_NAME, sizeof FR_EXPORT_NAME);
    memcpy(cfg + dir, FR_CONFIG_NAME, sizeof FR_CONFIG_NAME);
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        char lib[4096], value[8192];
        const char *env = getenv("FLEXROBOT_LIBPYTHON");
        if (env && env[0]) {
            snprintf(lib, sizeof lib, "%s", env);
        } else {
            config_value(cfg, "libpython", lib, sizeof lib);
        }
        if (!lib[0]) {
            snprintf(why, sizeof why, "the host has no Python interpreter and %s names no libpython "
                     "(set FLEXROBOT_LIBPYTHON to the path of libpython3.X.so)", cfg);
            return;
        }
        if (!dlopen(lib, RTLD_NOW | RTLD_GLOBAL)) {
            snprintf(why, sizeof why, "the host has no Python interpreter, and loading %s failed: %s "
                     "(set FLEXROBOT_LIBPYTHON)", lib, dlerror());
            return;
        }
        config_value(cfg, "home", value, sizeof value);
        if (value[0] && !getenv("PYTHONHOME")) setenv("PYTHONHOME", value, 0);
        config_value(cfg, "path", value, sizeof value);
        if (value[0] && !getenv("PYTHONPATH")) setenv("PYTHONPATH", value, 0);
    }
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h) {
        snprintf(why, sizeof why, "loading %s failed: %s", path, dlerror());
        return;
    }
#define FR_RESOLVE(name)                                                                      \
    if (!(p_##name = (name##TYPE *)dlsym(h, #name))) {                                        \
        snprintf(why, sizeof why, "%s does not export %s", path, #name);                      \
        return;                                                                               \
    }
    FR_FUNCTIONS(FR_RESOLVE)
    real = h;
}

/* The export library stays loaded once this library has loaded it (never dlclosed here): a
 * dlclose of it from this library's destructor, at the host's unload of the FMU, corrupted the
 * heap in 2 of 10 runs of 250 instantiate/free cycles in fmpy (none without it). */
static int ready(void)
{
    pthread_once(&once, load);
    return real != NULL;
}

/* --- the FMI 2.0 co-simulation functions ------------------------------------------------- */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String guid,
                              fmi2String resourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    if (!ready()) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, instanceName, fmi2Fatal, "logStatusFatal",
                              "flexrobot FMU loader: %s", why);
        else
            fprintf(stderr, "flexrobot FMU loader (%s): %s\n", instanceName ? instanceName : "?", why);
        return NULL;
    }
    return p_fmi2Instantiate(instanceName, fmuType, guid, resourceLocation, functions, visible, loggingOn);
}

void fmi2FreeInstance(fmi2Component c)
{
    if (c && ready()) p_fmi2FreeInstance(c);
}

/* every other function needs an instance, hence a loaded library; without one, fmi2Error */
#define FR_FORWARD(name, params, args) \
    fmi2Status name params { return (c && ready()) ? p_##name args : fmi2Error; }

FR_FORWARD(fmi2SetDebugLogging, (fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]),
           (c, on, n, cat))
FR_FORWARD(fmi2SetupExperiment, (fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                                 fmi2Boolean stopDef, fmi2Real stop), (c, tolDef, tol, start, stopDef, stop))
FR_FORWARD(fmi2EnterInitializationMode, (fmi2Component c), (c))
FR_FORWARD(fmi2ExitInitializationMode, (fmi2Component c), (c))
FR_FORWARD(fmi2Terminate, (fmi2Component c), (c))
FR_FORWARD(fmi2Reset, (fmi2Component c), (c))
FR_FORWARD(fmi2GetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[]), (c, vr, n, v))
FR_FORWARD(fmi2GetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]), (c, vr, n, v))
FR_FORWARD(fmi2GetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]), (c, vr, n, v))
FR_FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]), (c, vr, n, v))
FR_FORWARD(fmi2SetReal, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Real v[]), (c, vr, n, v))
FR_FORWARD(fmi2SetInteger, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]),
           (c, vr, n, v))
FR_FORWARD(fmi2SetBoolean, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]),
           (c, vr, n, v))
FR_FORWARD(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
           (c, vr, n, v))
FR_FORWARD(fmi2GetFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FR_FORWARD(fmi2SetFMUstate, (fmi2Component c, fmi2FMUstate s), (c, s))
FR_FORWARD(fmi2FreeFMUstate, (fmi2Component c, fmi2FMUstate *s), (c, s))
FR_FORWARD(fmi2SerializedFMUstateSize, (fmi2Component c, fmi2FMUstate s, size_t *n), (c, s, n))
FR_FORWARD(fmi2SerializeFMUstate, (fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n), (c, s, b, n))
FR_FORWARD(fmi2DeSerializeFMUstate, (fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s), (c, b, n, s))
FR_FORWARD(fmi2GetDirectionalDerivative, (fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                          const fmi2ValueReference z[], size_t nz, const fmi2Real dv[], fmi2Real dz[]),
           (c, u, nu, z, nz, dv, dz))
FR_FORWARD(fmi2SetRealInputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                         const fmi2Integer order[], const fmi2Real v[]), (c, vr, n, order, v))
FR_FORWARD(fmi2GetRealOutputDerivatives, (fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                          const fmi2Integer order[], fmi2Real v[]), (c, vr, n, order, v))
FR_FORWARD(fmi2DoStep, (fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noPrior), (c, t, h, noPrior))
FR_FORWARD(fmi2CancelStep, (fmi2Component c), (c))
FR_FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (c, k, v))
FR_FORWARD(fmi2GetRealStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Real *v), (c, k, v))
FR_FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v), (c, k, v))
FR_FORWARD(fmi2GetBooleanStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v), (c, k, v))
FR_FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v), (c, k, v))
