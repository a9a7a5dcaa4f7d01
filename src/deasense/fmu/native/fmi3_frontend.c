/*
 * deasense: the FMI 3.0 co-simulation front end of the native binary that drives a
 * pythonfmu3 Fmi3Slave.
 *
 * One copy is compiled into each FMI 3 FMU (see compile.py beside this file) as
 * binaries/x86_64-linux/<modelIdentifier>.so, replacing pythonfmu3's wrapper and keeping
 * its Python side (resources/slavemodule.txt, the registered variables, the log queue,
 * the FMU-state hooks).  Like the FMI 2 front end it only maps the calls onto the
 * version-neutral parts; what FMI 3 adds is mapped as follows:
 * - fmi3EnterInitializationMode carries FMI 2's fmi2SetupExperiment: its start time is
 *   passed to the slave's setup_experiment(start_time) before enter_initialization_mode.
 * - resourcePath is a native path, taken as it is (no percent-decoding).
 * - fmi3DoStep reports lastSuccessfulTime; never an early return or event.
 * - fmi3Discard is never returned (a refused step is fmi3Error, as in FMI 2), nor
 *   fmi3Fatal; interfaces and functions this FMU does not have return fmi3Error with a
 *   message (instantiating them: NULL).
 */
#include <stdbool.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "instance.h"
#include "logging.h"
#include "resources.h"
#include "state.h"
#include "values.h"

#define BINARY_VERSION "deasense-fmi3-python 1"

/* Exported so a test or a user can tell this binary from pythonfmu3's. */
FMI3_Export const char deasense_fmi3_binary[] = BINARY_VERSION;

_Static_assert(sizeof(fmi3ValueReference) == sizeof(uint32_t), "value references");
_Static_assert((int)fmi3Error == ST_ERROR && (int)fmi3Fatal == ST_FATAL, "statuses");

static const Flavor FMI3 = {
    .prefix = "fmi3",
    .binary_version = BINARY_VERSION,
    .token_name = "instantiation token",
    .location_name = "resourcePath",
    .python_prelude = "_BASES = ('Fmi3Slave', 'Fmi3SlaveBase')\n"
                      /* pythonfmu3 0.3.4 uses list[float] annotations */
                      "_EXPORTER, _MIN_PYTHON = 'pythonfmu3', (3, 9)\n"
                      "_KINDS = {'Float64': 0, 'Int32': 1, 'Boolean': 2, 'String': 3,\n"
                      "          'Int64': 4, 'Enumeration': 4, 'UInt64': 5}\n",
    .type_names = {[T_FLOAT64] = "Float64", [T_INT32] = "Int32", [T_BOOLEAN] = "Boolean",
                   [T_STRING] = "String", [T_INT64] = "Int64", [T_UINT64] = "UInt64",
                   [T_FLOAT32] = "Float32", [T_INT8] = "Int8", [T_UINT8] = "UInt8",
                   [T_INT16] = "Int16", [T_UINT16] = "UInt16", [T_UINT32] = "UInt32",
                   [T_BINARY] = "Binary", [T_CLOCK] = "Clock",
                   [T_OTHER] = "unsupported type (an array?)"},
    .c_type_names = {[T_INT32] = "fmi3Int32"},
    .getters = {[T_FLOAT64] = "get_float64", [T_INT32] = "get_int32",
                [T_BOOLEAN] = "get_boolean", [T_STRING] = "get_string",
                [T_INT64] = "get_int64", [T_UINT64] = "get_uint64"},
    .setters = {[T_FLOAT64] = "set_float64", [T_INT32] = "set_int32",
                [T_BOOLEAN] = "set_boolean", [T_STRING] = "set_string",
                [T_INT64] = "set_int64", [T_UINT64] = "set_uint64"},
    .boolean_is_int = 0,
    .setup_args = 1,  /* pythonfmu3's Fmi3SlaveBase.setup_experiment(start_time) */
    .resource_path = native_path,
};

static void deliver(const Logger *lg, const char *instance, Status status,
                    const char *category, const char *message) {
    (void)instance;  /* FMI 3 passes the instance environment only; messages name it */
    ((fmi3LogMessageCallback)lg->callback)(lg->env, (fmi3Status)status, category, message);
}

#define ENTER(c)                    \
    Instance *I = instance_live(c); \
    if (!I) return fmi3Error

/* The functions of interfaces and features this FMU does not provide. */
#define REFUSE(function, why)                                                  \
    do {                                                                       \
        ENTER(instance);                                                       \
        logf_(I, ST_ERROR, "%s: %s: %s", I->name, function, why);              \
        return fmi3Error;                                                      \
    } while (0)

/* ------------------------------------------------------------------------------------
 * Inquiry, instantiation, logging
 * ---------------------------------------------------------------------------------- */
const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
    fmi3Boolean earlyReturnAllowed, const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate) {
    /* The model description declares no event mode, early return or intermediate
     * variables, so these requests change nothing. */
    (void)visible; (void)eventModeUsed; (void)earlyReturnAllowed;
    (void)requiredIntermediateVariables; (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate;
    Instantiation a = {
        .function = "fmi3InstantiateCoSimulation",
        .name = instanceName,
        .token = instantiationToken,
        .location = resourcePath,
        .log = {deliver, (void (*)(void))logMessage, instanceEnvironment},
        .logging_on = loggingOn,
    };
    return instance_create(&FMI3, &a);
}

static void refuse_interface(const char *function, const char *name,
                             fmi3InstanceEnvironment env, fmi3LogMessageCallback log) {
    Logger lg = {deliver, (void (*)(void))log, env};
    log_error_to(&lg, name ? name : "", "%s: %s: %s is a co-simulation FMU only", name ? name : "",
                 function, DEASENSE_MODEL_IDENTIFIER);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName,
                                          fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    refuse_interface("fmi3InstantiateModelExchange", instanceName, instanceEnvironment,
                     logMessage);
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instantiationToken; (void)resourcePath; (void)visible; (void)loggingOn;
    (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    refuse_interface("fmi3InstantiateScheduledExecution", instanceName, instanceEnvironment,
                     logMessage);
    return NULL;
}

void fmi3FreeInstance(fmi3Instance instance) { instance_free(instance); }

fmi3Status fmi3SetDebugLogging(fmi3Instance instance, fmi3Boolean loggingOn,
                               size_t nCategories, const fmi3String categories[]) {
    ENTER(instance);
    return (fmi3Status)set_debug_logging(I, "fmi3SetDebugLogging", loggingOn, nCategories,
                                         categories);
}

/* ------------------------------------------------------------------------------------
 * Life cycle
 * ---------------------------------------------------------------------------------- */
fmi3Status fmi3EnterInitializationMode(fmi3Instance instance, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    ENTER(instance);
    static const char function[] = "fmi3EnterInitializationMode";
    Status s = setup_experiment(I, function, toleranceDefined, tolerance, startTime,
                                stopTimeDefined, stopTime);
    if (s >= ST_ERROR) return (fmi3Status)s;
    Status e = enter_initialization(I, function);
    return (fmi3Status)(e > s ? e : s);
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance instance) {
    ENTER(instance);
    return (fmi3Status)exit_initialization(I, "fmi3ExitInitializationMode");
}

fmi3Status fmi3EnterEventMode(fmi3Instance instance) {
    REFUSE("fmi3EnterEventMode", "this FMU has no event mode");
}

fmi3Status fmi3Terminate(fmi3Instance instance) {
    ENTER(instance);
    return (fmi3Status)terminate_instance(I, "fmi3Terminate");
}

fmi3Status fmi3Reset(fmi3Instance instance) {
    ENTER(instance);
    return (fmi3Status)reset_instance(I, "fmi3Reset");
}

/* ------------------------------------------------------------------------------------
 * Values: every variable is a scalar, so nValues must equal nValueReferences
 * ---------------------------------------------------------------------------------- */
static int scalar_count(Instance *I, const char *function, size_t nvr, size_t nValues) {
    if (nValues == nvr) return 1;
    logf_(I, ST_ERROR, "%s: %s: %zu values for %zu value references (every variable of this "
          "FMU is a scalar)", I->name, function, nValues, nvr);
    return 0;
}

#define ACCESSORS(Name, ctype, T)                                                          \
    fmi3Status fmi3Get##Name(fmi3Instance instance, const fmi3ValueReference vr[],         \
                             size_t nvr, ctype values[], size_t nValues) {                 \
        ENTER(instance);                                                                   \
        if (!scalar_count(I, "fmi3Get" #Name, nvr, nValues)) return fmi3Error;             \
        return (fmi3Status)get_values(I, T, "fmi3Get" #Name, vr, nvr, values);             \
    }                                                                                      \
    fmi3Status fmi3Set##Name(fmi3Instance instance, const fmi3ValueReference vr[],         \
                             size_t nvr, const ctype values[], size_t nValues) {           \
        ENTER(instance);                                                                   \
        if (!scalar_count(I, "fmi3Set" #Name, nvr, nValues)) return fmi3Error;             \
        return (fmi3Status)set_values(I, T, "fmi3Set" #Name, vr, nvr, values);             \
    }
ACCESSORS(Float64, fmi3Float64, T_FLOAT64)
ACCESSORS(Int32, fmi3Int32, T_INT32)
ACCESSORS(Boolean, fmi3Boolean, T_BOOLEAN)
ACCESSORS(String, fmi3String, T_STRING)
ACCESSORS(Int64, fmi3Int64, T_INT64)
ACCESSORS(UInt64, fmi3UInt64, T_UINT64)
/* No variable of these types exists: the shared checks refuse every reference. */
ACCESSORS(Float32, fmi3Float32, T_FLOAT32)
ACCESSORS(Int8, fmi3Int8, T_INT8)
ACCESSORS(UInt8, fmi3UInt8, T_UINT8)
ACCESSORS(Int16, fmi3Int16, T_INT16)
ACCESSORS(UInt16, fmi3UInt16, T_UINT16)
ACCESSORS(UInt32, fmi3UInt32, T_UINT32)
#undef ACCESSORS

fmi3Status fmi3GetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    ENTER(instance);
    if (!scalar_count(I, "fmi3GetBinary", nvr, nValues)) return fmi3Error;
    return (fmi3Status)get_values(I, T_BINARY, "fmi3GetBinary", vr, nvr, values);
}

fmi3Status fmi3SetBinary(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)valueSizes;
    ENTER(instance);
    if (!scalar_count(I, "fmi3SetBinary", nvr, nValues)) return fmi3Error;
    return (fmi3Status)set_values(I, T_BINARY, "fmi3SetBinary", vr, nvr, values);
}

fmi3Status fmi3GetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    ENTER(instance);
    return (fmi3Status)get_values(I, T_CLOCK, "fmi3GetClock", vr, nvr, values);
}

fmi3Status fmi3SetClock(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    ENTER(instance);
    return (fmi3Status)set_values(I, T_CLOCK, "fmi3SetClock", vr, nvr, values);
}

/* ------------------------------------------------------------------------------------
 * FMU state
 * ---------------------------------------------------------------------------------- */
fmi3Status fmi3GetFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER(instance);
    return (fmi3Status)state_get(I, "fmi3GetFMUState", FMUState);
}

fmi3Status fmi3SetFMUState(fmi3Instance instance, fmi3FMUState FMUState) {
    ENTER(instance);
    return (fmi3Status)state_set(I, "fmi3SetFMUState", FMUState);
}

fmi3Status fmi3FreeFMUState(fmi3Instance instance, fmi3FMUState *FMUState) {
    ENTER(instance);
    return (fmi3Status)state_release(I, "fmi3FreeFMUState", FMUState);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance instance, fmi3FMUState FMUState,
                                      size_t *size) {
    ENTER(instance);
    return (fmi3Status)state_serialized_size(I, "fmi3SerializedFMUStateSize", FMUState, size);
}

fmi3Status fmi3SerializeFMUState(fmi3Instance instance, fmi3FMUState FMUState,
                                 fmi3Byte serializedState[], size_t size) {
    ENTER(instance);
    return (fmi3Status)state_serialize(I, "fmi3SerializeFMUState", FMUState, serializedState,
                                       size);
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance instance, const fmi3Byte serializedState[],
                                   size_t size, fmi3FMUState *FMUState) {
    ENTER(instance);
    return (fmi3Status)state_deserialize(I, "fmi3DeserializeFMUState", serializedState, size,
                                         FMUState);
}

/* ------------------------------------------------------------------------------------
 * Co-simulation
 * ---------------------------------------------------------------------------------- */
fmi3Status fmi3DoStep(fmi3Instance instance, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    ENTER(instance);
    int terminate = 0;
    Status s = do_step(I, "fmi3DoStep", currentCommunicationPoint, communicationStepSize,
                       &terminate);
    if (eventHandlingNeeded) *eventHandlingNeeded = fmi3False;
    if (terminateSimulation) *terminateSimulation = terminate ? fmi3True : fmi3False;
    if (earlyReturn) *earlyReturn = fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = I->last_time;
    return (fmi3Status)s;
}

fmi3Status fmi3EnterStepMode(fmi3Instance instance) {
    REFUSE("fmi3EnterStepMode", "this FMU has no event mode to leave (step mode follows "
           "fmi3ExitInitializationMode)");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance instance, const fmi3ValueReference vr[],
                                    size_t nvr, const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    REFUSE("fmi3GetOutputDerivatives", "this FMU provides no output derivatives");
}

/* ------------------------------------------------------------------------------------
 * What this FMU does not provide
 * ---------------------------------------------------------------------------------- */
fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance instance,
                                               fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    REFUSE("fmi3GetNumberOfVariableDependencies", "not provided by this FMU (see the model "
           "structure in modelDescription.xml)");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance instance, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    REFUSE("fmi3GetVariableDependencies", "not provided by this FMU (see the model "
           "structure in modelDescription.xml)");
}

#define NO_DERIVATIVE(fn)                                                                  \
    fmi3Status fn(fmi3Instance instance, const fmi3ValueReference unknowns[],              \
                  size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,      \
                  const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],       \
                  size_t nSensitivity) {                                                   \
        (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed;          \
        (void)nSeed; (void)sensitivity; (void)nSensitivity;                                \
        REFUSE(#fn, "not provided by this FMU");                                           \
    }
NO_DERIVATIVE(fmi3GetDirectionalDerivative)
NO_DERIVATIVE(fmi3GetAdjointDerivative)
#undef NO_DERIVATIVE

fmi3Status fmi3EnterConfigurationMode(fmi3Instance instance) {
    REFUSE("fmi3EnterConfigurationMode", "this FMU has no structural parameters");
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance instance) {
    REFUSE("fmi3ExitConfigurationMode", "this FMU has no structural parameters");
}

#define NO_CLOCKS "this FMU has no clocks"
fmi3Status fmi3GetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, fmi3Float64 intervals[],
                                  fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    REFUSE("fmi3GetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    REFUSE("fmi3GetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    REFUSE("fmi3GetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3GetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    REFUSE("fmi3GetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance instance, const fmi3ValueReference vr[],
                                  size_t nvr, const fmi3Float64 intervals[]) {
    (void)vr; (void)nvr; (void)intervals;
    REFUSE("fmi3SetIntervalDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                   size_t nvr, const fmi3UInt64 counters[],
                                   const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    REFUSE("fmi3SetIntervalFraction", NO_CLOCKS);
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance instance, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    REFUSE("fmi3SetShiftDecimal", NO_CLOCKS);
}

fmi3Status fmi3SetShiftFraction(fmi3Instance instance, const fmi3ValueReference vr[],
                                size_t nvr, const fmi3UInt64 counters[],
                                const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    REFUSE("fmi3SetShiftFraction", NO_CLOCKS);
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance instance) {
    REFUSE("fmi3EvaluateDiscreteStates", "this FMU has no event mode");
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance instance, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    (void)discreteStatesNeedUpdate; (void)terminateSimulation;
    (void)nominalsOfContinuousStatesChanged; (void)valuesOfContinuousStatesChanged;
    (void)nextEventTimeDefined; (void)nextEventTime;
    REFUSE("fmi3UpdateDiscreteStates", "this FMU has no event mode");
}

/* Model exchange and scheduled execution: no instance of those kinds can exist. */
#define NOT_CS "a co-simulation FMU only: no model-exchange function"
fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance instance) {
    REFUSE("fmi3EnterContinuousTimeMode", NOT_CS);
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance instance,
                                       fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint; (void)enterEventMode; (void)terminateSimulation;
    REFUSE("fmi3CompletedIntegratorStep", NOT_CS);
}

fmi3Status fmi3SetTime(fmi3Instance instance, fmi3Float64 time) {
    (void)time;
    REFUSE("fmi3SetTime", NOT_CS);
}

#define NO_STATES(fn, ctype)                                                               \
    fmi3Status fn(fmi3Instance instance, ctype x[], size_t n) {                            \
        (void)x; (void)n;                                                                  \
        REFUSE(#fn, NOT_CS);                                                               \
    }
NO_STATES(fmi3SetContinuousStates, const fmi3Float64)
NO_STATES(fmi3GetContinuousStateDerivatives, fmi3Float64)
NO_STATES(fmi3GetEventIndicators, fmi3Float64)
NO_STATES(fmi3GetContinuousStates, fmi3Float64)
NO_STATES(fmi3GetNominalsOfContinuousStates, fmi3Float64)
#undef NO_STATES

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance instance, size_t *nEventIndicators) {
    (void)nEventIndicators;
    REFUSE("fmi3GetNumberOfEventIndicators", NOT_CS);
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance instance, size_t *nContinuousStates) {
    (void)nContinuousStates;
    REFUSE("fmi3GetNumberOfContinuousStates", NOT_CS);
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance instance, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    REFUSE("fmi3ActivateModelPartition", "a co-simulation FMU only: no scheduled execution");
}
