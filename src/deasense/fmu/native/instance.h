/*
 * deasense native binary: one FMU instance driving a pythonfmu slave object, whatever the
 * FMI version.  The front ends (fmi2_frontend.c, fmi3_frontend.c) describe their version
 * in a Flavor and call the functions declared here, values.h and state.h; every status is
 * decided here from what the Python side returns and from the variable table (type,
 * causality, variability) read at instantiation.
 */
#ifndef DEASENSE_INSTANCE_H
#define DEASENSE_INSTANCE_H

#include <stddef.h>

#include "python_runtime.h"

#ifndef DEASENSE_MODEL_IDENTIFIER
#define DEASENSE_MODEL_IDENTIFIER ""
#endif
#ifndef DEASENSE_GUID
#define DEASENSE_GUID ""  /* empty: the GUID / instantiation token given is not checked */
#endif

/* The statuses of both versions have these values (fmi2Status, fmi3Status). */
typedef enum { ST_OK = 0, ST_WARNING = 1, ST_DISCARD = 2, ST_ERROR = 3, ST_FATAL = 4,
               ST_PENDING = 5 } Status;

/* Variable types: the first four are FMI 2's Real, Integer, Boolean, String. */
enum { T_FLOAT64, T_INT32, T_BOOLEAN, T_STRING, T_INT64, T_UINT64, T_FLOAT32, T_INT8,
       T_UINT8, T_INT16, T_UINT16, T_UINT32, T_BINARY, T_CLOCK, T_OTHER, T_COUNT };
enum { C_PARAMETER, C_CALCULATED, C_INPUT, C_OUTPUT, C_LOCAL, C_INDEPENDENT };
enum { V_CONSTANT, V_FIXED, V_TUNABLE, V_DISCRETE, V_CONTINUOUS };

typedef enum { S_INSTANTIATED, S_INITIALIZATION, S_STEP, S_TERMINATED } Phase;
#define P(x) (1 << (x))

/* The host's logger.  deliver is the front end's: it calls the host's callback of its
 * FMI version (callback, env) with a message that is plain text here. */
typedef struct Logger Logger;
struct Logger {
    void (*deliver)(const Logger *lg, const char *instance, Status status,
                    const char *category, const char *message);
    void (*callback)(void);
    void *env;
};

/* What differs between the FMI versions, for the shared code. */
typedef struct {
    const char *prefix;          /* "fmi2": function names in messages */
    const char *binary_version;  /* told with loggingOn */
    const char *token_name;      /* "GUID" */
    const char *location_name;   /* "fmuResourceLocation" */
    /* Python defining _BASES (the slave base class names), _KINDS (variable class name
     * -> type above), _EXPORTER and _MIN_PYTHON (the exporter's Python code in the FMU
     * and the oldest Python it runs on), prepended to the binary's Python helper */
    const char *python_prelude;
    const char *type_names[T_COUNT];  /* in messages: "Real" */
    const char *c_type_names[T_COUNT]; /* in messages: "fmi2Integer" */
    const char *getters[T_COUNT];     /* the slave's accessors: "get_real", NULL: none */
    const char *setters[T_COUNT];
    int boolean_is_int;   /* fmi2Boolean is an int, fmi3Boolean a C bool */
    int setup_args;       /* setup_experiment(start, stop, tolerance): 3; (start): 1 */
    /* the resources folder as a local path (malloc'd) or NULL with *why set */
    char *(*resource_path)(const char *location, const char **why);
} Flavor;

typedef struct {
    int known, type, causality, variability;
    char *name;
} VarInfo;

typedef struct {
    const Flavor *F;
    char *name;
    char *guid;
    char *resources;
    Logger log;
    int logging_on;
    char **categories;  /* debug categories switched on; none: all */
    size_t ncategories;
    char **known_categories;
    size_t nknown;

    PyObj *helper;      /* dict of the helper functions (the binary's Python side) */
    PyObj *cls, *inst, *log_queue;
    PyObj *m_setup, *m_enter, *m_exit, *m_step, *m_terminate;
    PyObj *m_get[T_COUNT], *m_set[T_COUNT];
    PyObj *m_get_state, *m_set_state, *m_to_bytes, *m_from_bytes;
    PyObj *strings;     /* keeps the buffers of the last string read alive */

    VarInfo *vars;
    size_t nvars;       /* value references 0 .. nvars-1 */

    Phase phase;
    double last_time;
    int logged;         /* worst status logged during the current call */
} Instance;

extern const char *const PHASE_NAME[];
extern const char *const CAUSALITY_NAME[];

typedef struct {
    const char *function;     /* "fmi2Instantiate" */
    const char *name;         /* instance name */
    const char *token;        /* GUID / instantiation token given by the host */
    const char *location;     /* resource URI / path as given */
    Logger log;
    int logging_on;
} Instantiation;

/* A new instance, or NULL after a message to a->log saying why. */
Instance *instance_create(const Flavor *F, const Instantiation *a);
/* Frees a live instance and the states it made (anything else is ignored). */
void instance_free(void *c);
/* The live instance c of this library, or NULL (a NULL, freed or foreign pointer cannot
 * even be logged against). */
Instance *instance_live(void *c);
/* 1 if the instance's phase is in allowed_mask (P(...)), else 0 after an error message. */
int phase_is(Instance *I, const char *function, int allowed_mask);

Status set_debug_logging(Instance *I, const char *function, int logging_on, size_t n,
                         const char *const categories[]);
Status setup_experiment(Instance *I, const char *function, int tolerance_defined,
                        double tolerance, double start, int stop_defined, double stop);
Status enter_initialization(Instance *I, const char *function);
Status exit_initialization(Instance *I, const char *function);
/* *terminate (may be NULL) is set when the model asks to end the simulation. */
Status do_step(Instance *I, const char *function, double t, double h, int *terminate);
Status terminate_instance(Instance *I, const char *function);
Status reset_instance(Instance *I, const char *function);
/* Calls m(a, b, c) (missing arguments NULL); the result in *result_out if given. */
Status call_plain(Instance *I, PyObj *m, const char *function, PyObj *a, PyObj *b, PyObj *c,
                  PyObj **result_out);

#endif
