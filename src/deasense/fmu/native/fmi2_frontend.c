/*
 * deasense: the FMI 2.0 co-simulation front end of the native binary that drives a
 * pythonfmu Fmi2Slave.
 *
 * One copy of the binary is compiled into each FMU (see compile.py beside this file) as
 * binaries/linux64/<modelIdentifier>.so.  It replaces pythonfmu 0.7.0's wrapper and keeps
 * its Python side: the slave class named by resources/slavemodule.txt, its registered
 * variables, its log queue and its _get_fmu_state/_set_fmu_state/_fmu_state_to_bytes/
 * _fmu_state_from_bytes.  This file only maps the FMI 2 calls onto the version-neutral
 * parts (python_runtime, resources, instance, values, state, logging); every status is
 * decided there.
 */
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "instance.h"
#include "logging.h"
#include "resources.h"
#include "state.h"
#include "values.h"

#define BINARY_VERSION "deasense-fmi2-python 1"

/* Exported so a test or a user can tell this binary from pythonfmu's. */
FMI2_Export const char deasense_fmi2_binary[] = BINARY_VERSION;

_Static_assert(sizeof(fmi2ValueReference) == sizeof(uint32_t), "value references");
_Static_assert(sizeof(fmi2Integer) == sizeof(int32_t), "fmi2Integer");
_Static_assert(sizeof(fmi2Boolean) == sizeof(int), "fmi2Boolean");
_Static_assert((int)fmi2Error == ST_ERROR && (int)fmi2Pending == ST_PENDING, "statuses");

static const Flavor FMI2 = {
    .prefix = "fmi2",
    .binary_version = BINARY_VERSION,
    .token_name = "GUID",
    .location_name = "fmuResourceLocation",
    .python_prelude = "_BASES = ('Fmi2Slave',)\n"
                      "_EXPORTER, _MIN_PYTHON = 'pythonfmu', (3, 8)\n"
                      "_KINDS = {'Real': 0, 'Integer': 1, 'Boolean': 2, 'String': 3}\n",
    .type_names = {[T_FLOAT64] = "Real", [T_INT32] = "Integer", [T_BOOLEAN] = "Boolean",
                   [T_STRING] = "String", [T_INT64] = "unsupported type",
                   [T_UINT64] = "unsupported type", [T_FLOAT32] = "unsupported type",
                   [T_INT8] = "unsupported type", [T_UINT8] = "unsupported type",
                   [T_INT16] = "unsupported type", [T_UINT16] = "unsupported type",
                   [T_UINT32] = "unsupported type", [T_BINARY] = "unsupported type",
                   [T_CLOCK] = "unsupported type", [T_OTHER] = "unsupported type"},
    .c_type_names = {[T_INT32] = "fmi2Integer"},
    .getters = {[T_FLOAT64] = "get_real", [T_INT32] = "get_integer",
                [T_BOOLEAN] = "get_boolean", [T_STRING] = "get_string"},
    .setters = {[T_FLOAT64] = "set_real", [T_INT32] = "set_integer",
                [T_BOOLEAN] = "set_boolean", [T_STRING] = "set_string"},
    .boolean_is_int = 1,
    .setup_args = 3,
    .resource_path = uri_to_path,
};

/* The FMI 2 logger takes a printf format: every '%' of the message is escaped. */
static void deliver(const Logger *lg, const char *instance, Status status,
                    const char *category, const char *message) {
    size_t n = strlen(message), extra = 0;
    for (size_t i = 0; i < n; i++) extra += message[i] == '%';
    char *escaped = malloc(n + extra + 1);
    if (!escaped) return;
    size_t k = 0;
    for (size_t i = 0; i < n; i++) {
        escaped[k++] = message[i];
        if (message[i] == '%') escaped[k++] = '%';
    }
    escaped[k] = 0;
    ((fmi2CallbackLogger)lg->callback)(lg->env, instance, (fmi2Status)status, category, escaped);
    free(escaped);
}

#define ENTER(c)                  \
    Instance *I = instance_live(c); \
    if (!I) return fmi2Error

/* ------------------------------------------------------------------------------------
 * Inquiry, instantiation, logging
 * ---------------------------------------------------------------------------------- */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)visible;
    if (!functions || !functions->logger) return NULL;  /* nowhere to say why */
    Instantiation a = {
        .function = "fmi2Instantiate",
        .name = instanceName,
        .token = fmuGUID,
        .location = fmuResourceLocation,
        .log = {deliver, (void (*)(void))functions->logger, functions->componentEnvironment},
        .logging_on = loggingOn != fmi2False,
    };
    if (fmuType != fmi2CoSimulation) {
        const char *name = instanceName ? instanceName : "";
        log_error_to(&a.log, name, "%s: fmi2Instantiate: %s is a co-simulation FMU only "
                     "(fmuType %d requested)", name, DEASENSE_MODEL_IDENTIFIER, (int)fmuType);
        return NULL;
    }
    return instance_create(&FMI2, &a);
}

void fmi2FreeInstance(fmi2Component c) { instance_free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    ENTER(c);
    return (fmi2Status)set_debug_logging(I, "fmi2SetDebugLogging", loggingOn != fmi2False,
                                         nCategories, categories);
}

/* ------------------------------------------------------------------------------------
 * Life cycle
 * ---------------------------------------------------------------------------------- */
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    ENTER(c);
    return (fmi2Status)setup_experiment(I, "fmi2SetupExperiment", toleranceDefined, tolerance,
                                        startTime, stopTimeDefined, stopTime);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    ENTER(c);
    return (fmi2Status)enter_initialization(I, "fmi2EnterInitializationMode");
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    ENTER(c);
    return (fmi2Status)exit_initialization(I, "fmi2ExitInitializationMode");
}

fmi2Status fmi2Terminate(fmi2Component c) {
    ENTER(c);
    return (fmi2Status)terminate_instance(I, "fmi2Terminate");
}

fmi2Status fmi2Reset(fmi2Component c) {
    ENTER(c);
    return (fmi2Status)reset_instance(I, "fmi2Reset");
}

/* ------------------------------------------------------------------------------------
 * Values
 * ---------------------------------------------------------------------------------- */
#define ACCESSORS(Name, ctype, T)                                                          \
    fmi2Status fmi2Get##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,   \
                             ctype value[]) {                                              \
        ENTER(c);                                                                          \
        return (fmi2Status)get_values(I, T, "fmi2Get" #Name, vr, nvr, value);             \
    }                                                                                      \
    fmi2Status fmi2Set##Name(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,   \
                             const ctype value[]) {                                        \
        ENTER(c);                                                                          \
        return (fmi2Status)set_values(I, T, "fmi2Set" #Name, vr, nvr, value);             \
    }
ACCESSORS(Real, fmi2Real, T_FLOAT64)
ACCESSORS(Integer, fmi2Integer, T_INT32)
ACCESSORS(Boolean, fmi2Boolean, T_BOOLEAN)
ACCESSORS(String, fmi2String, T_STRING)
#undef ACCESSORS

/* ------------------------------------------------------------------------------------
 * FMU state
 * ---------------------------------------------------------------------------------- */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER(c);
    return (fmi2Status)state_get(I, "fmi2GetFMUstate", FMUstate);
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    ENTER(c);
    return (fmi2Status)state_set(I, "fmi2SetFMUstate", FMUstate);
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    ENTER(c);
    return (fmi2Status)state_release(I, "fmi2FreeFMUstate", FMUstate);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    ENTER(c);
    return (fmi2Status)state_serialized_size(I, "fmi2SerializedFMUstateSize", FMUstate, size);
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serializedState[],
                                 size_t size) {
    ENTER(c);
    return (fmi2Status)state_serialize(I, "fmi2SerializeFMUstate", FMUstate,
                                       (unsigned char *)serializedState, size);
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serializedState[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    ENTER(c);
    return (fmi2Status)state_deserialize(I, "fmi2DeSerializeFMUstate",
                                         (const unsigned char *)serializedState, size, FMUstate);
}

/* ------------------------------------------------------------------------------------
 * What this FMU does not provide
 * ---------------------------------------------------------------------------------- */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref; (void)nUnknown; (void)vKnown_ref; (void)nKnown; (void)dvKnown;
    (void)dvUnknown;
    ENTER(c);
    logf_(I, ST_ERROR, "%s: fmi2GetDirectionalDerivative: not provided by this FMU", I->name);
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(c);
    logf_(I, ST_ERROR, "%s: fmi2SetRealInputDerivatives: this FMU cannot interpolate inputs",
          I->name);
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    ENTER(c);
    logf_(I, ST_ERROR, "%s: fmi2GetRealOutputDerivatives: this FMU provides no output "
          "derivatives", I->name);
    return fmi2Error;
}

/* ------------------------------------------------------------------------------------
 * Co-simulation
 * ---------------------------------------------------------------------------------- */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(c);
    return (fmi2Status)do_step(I, "fmi2DoStep", currentCommunicationPoint,
                               communicationStepSize, NULL);
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    ENTER(c);
    logf_(I, ST_ERROR, "%s: fmi2CancelStep: fmi2DoStep never returns fmi2Pending here", I->name);
    return fmi2Error;
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    (void)s; (void)value;
    ENTER(c);
    return fmi2Discard;  /* only meaningful after fmi2Pending, which never happens */
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    ENTER(c);
    if (s == fmi2LastSuccessfulTime && value) {
        *value = I->last_time;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s; (void)value;
    ENTER(c);
    return fmi2Discard;
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    ENTER(c);
    if (s == fmi2Terminated && value) {
        /* true only once the instance has really been terminated */
        *value = I->phase == S_TERMINATED ? fmi2True : fmi2False;
        return fmi2OK;
    }
    return fmi2Discard;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    (void)s; (void)value;
    ENTER(c);
    return fmi2Discard;
}
