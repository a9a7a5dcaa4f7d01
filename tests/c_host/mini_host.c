/*
 * A minimal FMI 2.0 / FMI 3.0 co-simulation host of the project's own, in C, with no
 * Python: it loads an extracted FMU the way C tools do (dlopen RTLD_LOCAL of the binary,
 * a file URI (FMI 2) or a native path (FMI 3) for the resources), so the FMUs' native
 * binary is tested without ../shared.
 *
 *   mini_host <binary.so> <guid|token> <resource-uri|resource-path> <steps> [options]
 *     --fmi3                 the binary is an FMI 3.0 one (default FMI 2.0)
 *     --real VR=VALUE        set a Real / Float64 start value (repeatable)
 *     --int VR=VALUE         set an Integer / Int32 start value (repeatable)
 *     --out VR               print this Real / Float64 output after each step (repeatable)
 *     --start-time T         the experiment's start time (default 0)
 *     --threads              alternate the steps between two host threads
 *     --misuse               before the run, make a series of invalid calls (each must
 *                            return an error status, never crash); after initialization,
 *                            set the first --real to NaN: refused at once (a fixed
 *                            parameter) or by the next step (an input), then restored
 *     --bad-real VR=VALUE    an invalid parameter value: set in initialization mode, the
 *                            exit must be an error; then the --real values are set again
 *                            and the exit retried
 *     --state                save the FMU state after half the steps, serialize it, run
 *                            on, then restore the deserialized state and repeat the second
 *                            half (the repeated lines are printed again)
 *     --logging-on           instantiate with loggingOn = true
 *     --dlopen-local LIB     dlopen LIB (a libpython) with RTLD_LOCAL before the FMU
 * Prints "t v1 v2 ..." per step with %.17g, messages on stderr; exit 0 on success.
 */
#include <dlfcn.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "fmi3Functions.h"

#define MAXV 64
#define ERROR_STATUS 3 /* fmi2Error == fmi3Error */
#define WARNING_STATUS 1

/* The calls this host makes, the same for both FMI versions (statuses as int). */
typedef struct {
    void *(*instantiate)(const char *name, const char *guid, const char *resources,
                         int logging_on);
    int (*start)(void *c, double t0);  /* setup experiment + enter initialization mode */
    int (*exit_init)(void *c);
    int (*set_real)(void *c, const unsigned *vr, size_t n, const double *v);
    int (*set_int)(void *c, const unsigned *vr, size_t n, const int *v);
    int (*get_real)(void *c, const unsigned *vr, size_t n, double *v);
    int (*get_int)(void *c, const unsigned *vr, size_t n, int *v);
    int (*do_step)(void *c, double t, double h);
    int (*terminate)(void *c);
    void (*free_instance)(void *c);
    int (*get_state)(void *c, void **s);
    int (*set_state)(void *c, void *s);
    int (*free_state)(void *c, void **s);
    int (*state_size)(void *c, void *s, size_t *n);
    int (*serialize)(void *c, void *s, unsigned char *buf, size_t n);
    int (*deserialize)(void *c, const unsigned char *buf, size_t n, void **s);
} Api;

static int n_errors_logged = 0;
static void *lib;

static void *sym(const char *name) {
    void *p = dlsym(lib, name);
    if (!p) {
        fprintf(stderr, "missing %s\n", name);
        exit(2);
    }
    return p;
}

/* ---- FMI 2.0 ---------------------------------------------------------------------- */
static void logger2(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                    fmi2String category, fmi2String message, ...) {
    (void)env;
    char buf[4096];
    va_list ap;
    va_start(ap, message);
    vsnprintf(buf, sizeof buf, message, ap);
    va_end(ap);
    if (status >= fmi2Error) n_errors_logged++;
    fprintf(stderr, "[%d] %s %s: %s\n", (int)status, name, category ? category : "", buf);
}

static struct {
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *free_instance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enter_init;
    fmi2ExitInitializationModeTYPE *exit_init;
    fmi2SetRealTYPE *set_real;
    fmi2SetIntegerTYPE *set_integer;
    fmi2GetRealTYPE *get_real;
    fmi2GetIntegerTYPE *get_integer;
    fmi2DoStepTYPE *do_step;
    fmi2TerminateTYPE *terminate;
    fmi2GetFMUstateTYPE *get_state;
    fmi2SetFMUstateTYPE *set_state;
    fmi2FreeFMUstateTYPE *free_state;
    fmi2SerializedFMUstateSizeTYPE *state_size;
    fmi2SerializeFMUstateTYPE *serialize;
    fmi2DeSerializeFMUstateTYPE *deserialize;
} f2;
static fmi2CallbackFunctions cb2 = {logger2, calloc, free, NULL, NULL};

static void *f2_instantiate(const char *name, const char *guid, const char *res, int on) {
    return f2.instantiate(name, fmi2CoSimulation, guid, res, &cb2, fmi2False,
                          on ? fmi2True : fmi2False);
}
static int f2_start(void *c, double t0) {
    int s = f2.setup(c, fmi2False, 0.0, t0, fmi2False, 0.0);
    return s > WARNING_STATUS ? s : (int)f2.enter_init(c);
}
static int f2_exit_init(void *c) { return f2.exit_init(c); }
static int f2_set_real(void *c, const unsigned *vr, size_t n, const double *v) {
    return f2.set_real(c, vr, n, v);
}
static int f2_set_int(void *c, const unsigned *vr, size_t n, const int *v) {
    return f2.set_integer(c, vr, n, v);
}
static int f2_get_real(void *c, const unsigned *vr, size_t n, double *v) {
    return f2.get_real(c, vr, n, v);
}
static int f2_get_int(void *c, const unsigned *vr, size_t n, int *v) {
    return f2.get_integer(c, vr, n, v);
}
static int f2_do_step(void *c, double t, double h) { return f2.do_step(c, t, h, fmi2True); }
static int f2_terminate(void *c) { return f2.terminate(c); }
static void f2_free(void *c) { f2.free_instance(c); }
static int f2_get_state(void *c, void **s) { return f2.get_state(c, s); }
static int f2_set_state(void *c, void *s) { return f2.set_state(c, s); }
static int f2_free_state(void *c, void **s) { return f2.free_state(c, s); }
static int f2_state_size(void *c, void *s, size_t *n) { return f2.state_size(c, s, n); }
static int f2_serialize(void *c, void *s, unsigned char *b, size_t n) {
    return f2.serialize(c, s, (fmi2Byte *)b, n);
}
static int f2_deserialize(void *c, const unsigned char *b, size_t n, void **s) {
    return f2.deserialize(c, (const fmi2Byte *)b, n, s);
}

static Api load_fmi2(void) {
    f2.instantiate = sym("fmi2Instantiate");
    f2.free_instance = sym("fmi2FreeInstance");
    f2.setup = sym("fmi2SetupExperiment");
    f2.enter_init = sym("fmi2EnterInitializationMode");
    f2.exit_init = sym("fmi2ExitInitializationMode");
    f2.set_real = sym("fmi2SetReal");
    f2.set_integer = sym("fmi2SetInteger");
    f2.get_real = sym("fmi2GetReal");
    f2.get_integer = sym("fmi2GetInteger");
    f2.do_step = sym("fmi2DoStep");
    f2.terminate = sym("fmi2Terminate");
    f2.get_state = sym("fmi2GetFMUstate");
    f2.set_state = sym("fmi2SetFMUstate");
    f2.free_state = sym("fmi2FreeFMUstate");
    f2.state_size = sym("fmi2SerializedFMUstateSize");
    f2.serialize = sym("fmi2SerializeFMUstate");
    f2.deserialize = sym("fmi2DeSerializeFMUstate");
    return (Api){f2_instantiate, f2_start, f2_exit_init, f2_set_real, f2_set_int, f2_get_real,
                 f2_get_int, f2_do_step, f2_terminate, f2_free, f2_get_state, f2_set_state,
                 f2_free_state, f2_state_size, f2_serialize, f2_deserialize};
}

/* ---- FMI 3.0 ---------------------------------------------------------------------- */
static void logger3(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                    fmi3String message) {
    (void)env;
    if (status >= fmi3Error) n_errors_logged++;
    fprintf(stderr, "[%d] %s: %s\n", (int)status, category ? category : "", message);
}

static struct {
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3EnterInitializationModeTYPE *enter_init;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3SetFloat64TYPE *set_float64;
    fmi3SetInt32TYPE *set_int32;
    fmi3GetFloat64TYPE *get_float64;
    fmi3GetInt32TYPE *get_int32;
    fmi3DoStepTYPE *do_step;
    fmi3TerminateTYPE *terminate;
    fmi3GetFMUStateTYPE *get_state;
    fmi3SetFMUStateTYPE *set_state;
    fmi3FreeFMUStateTYPE *free_state;
    fmi3SerializedFMUStateSizeTYPE *state_size;
    fmi3SerializeFMUStateTYPE *serialize;
    fmi3DeserializeFMUStateTYPE *deserialize;
} f3;

static void *f3_instantiate(const char *name, const char *token, const char *res, int on) {
    return f3.instantiate(name, token, res, fmi3False, on ? fmi3True : fmi3False, fmi3False,
                          fmi3False, NULL, 0, NULL, logger3, NULL);
}
static int f3_start(void *c, double t0) {
    return f3.enter_init(c, fmi3False, 0.0, t0, fmi3False, 0.0);
}
static int f3_exit_init(void *c) { return f3.exit_init(c); }
static int f3_set_real(void *c, const unsigned *vr, size_t n, const double *v) {
    return f3.set_float64(c, vr, n, v, n);
}
static int f3_set_int(void *c, const unsigned *vr, size_t n, const int *v) {
    return f3.set_int32(c, vr, n, v, n);
}
static int f3_get_real(void *c, const unsigned *vr, size_t n, double *v) {
    return f3.get_float64(c, vr, n, v, n);
}
static int f3_get_int(void *c, const unsigned *vr, size_t n, int *v) {
    return f3.get_int32(c, vr, n, v, n);
}
static int f3_do_step(void *c, double t, double h) {
    fmi3Boolean event = fmi3True, end = fmi3True, early = fmi3True;
    fmi3Float64 last = -1.0;
    int s = f3.do_step(c, t, h, fmi3True, &event, &end, &early, &last);
    if (s <= WARNING_STATUS && (event || end || early || last != t + h)) {
        fprintf(stderr, "fmi3DoStep: unexpected outputs (event %d, terminate %d, early "
                "return %d, last successful time %.17g after a step to %.17g)\n", event, end,
                early, last, t + h);
        return ERROR_STATUS;
    }
    return s;
}
static int f3_terminate(void *c) { return f3.terminate(c); }
static void f3_free(void *c) { f3.free_instance(c); }
static int f3_get_state(void *c, void **s) { return f3.get_state(c, s); }
static int f3_set_state(void *c, void *s) { return f3.set_state(c, s); }
static int f3_free_state(void *c, void **s) { return f3.free_state(c, s); }
static int f3_state_size(void *c, void *s, size_t *n) { return f3.state_size(c, s, n); }
static int f3_serialize(void *c, void *s, unsigned char *b, size_t n) {
    return f3.serialize(c, s, b, n);
}
static int f3_deserialize(void *c, const unsigned char *b, size_t n, void **s) {
    return f3.deserialize(c, b, n, s);
}

static Api load_fmi3(void) {
    f3.instantiate = sym("fmi3InstantiateCoSimulation");
    f3.free_instance = sym("fmi3FreeInstance");
    f3.enter_init = sym("fmi3EnterInitializationMode");
    f3.exit_init = sym("fmi3ExitInitializationMode");
    f3.set_float64 = sym("fmi3SetFloat64");
    f3.set_int32 = sym("fmi3SetInt32");
    f3.get_float64 = sym("fmi3GetFloat64");
    f3.get_int32 = sym("fmi3GetInt32");
    f3.do_step = sym("fmi3DoStep");
    f3.terminate = sym("fmi3Terminate");
    f3.get_state = sym("fmi3GetFMUState");
    f3.set_state = sym("fmi3SetFMUState");
    f3.free_state = sym("fmi3FreeFMUState");
    f3.state_size = sym("fmi3SerializedFMUStateSize");
    f3.serialize = sym("fmi3SerializeFMUState");
    f3.deserialize = sym("fmi3DeserializeFMUState");
    return (Api){f3_instantiate, f3_start, f3_exit_init, f3_set_real, f3_set_int, f3_get_real,
                 f3_get_int, f3_do_step, f3_terminate, f3_free, f3_get_state, f3_set_state,
                 f3_free_state, f3_state_size, f3_serialize, f3_deserialize};
}

/* ---- the run ---------------------------------------------------------------------- */
static Api api;

typedef struct {
    void *c;
    double t, h;
    int nout;
    unsigned out[MAXV];
    int failed;
} Run;

static int step_once(Run *r) {
    if (api.do_step(r->c, r->t, r->h) > WARNING_STATUS) return -1;
    r->t += r->h;
    double v[MAXV];
    if (r->nout && api.get_real(r->c, r->out, (size_t)r->nout, v) > WARNING_STATUS) return -1;
    printf("%.17g", r->t);
    for (int i = 0; i < r->nout; i++) printf(" %.17g", v[i]);
    printf("\n");
    return 0;
}

static void *thread_step(void *arg) {
    Run *r = arg;
    if (step_once(r) != 0) r->failed = 1;
    return NULL;
}

static int steps(Run *r, int n, int threads) {
    int bad = 0;
    for (int k = 0; k < n && !bad; k++) {
        if (threads && (k & 1)) {
            pthread_t th;
            pthread_create(&th, NULL, thread_step, r);
            pthread_join(th, NULL);
            bad |= r->failed;
        } else {
            bad |= step_once(r) != 0;
        }
    }
    return bad;
}

static int expect_error(const char *what, int s) {
    if (s != ERROR_STATUS) {
        fprintf(stderr, "misuse %s returned %d, expected an error status\n", what, s);
        return 1;
    }
    return 0;
}

/* Invalid calls, 50 rounds of 9: each must be an error with a message. */
static int misuse(Run *r) {
    int bad = 0, before = n_errors_logged;
    unsigned unknown = 100000, out0 = r->nout ? r->out[0] : 0;
    double x = 1.0;
    int k = 1;
    char junk[64] = "not a state at all, certainly not one of this FMU";
    void *st = NULL;
    for (int round = 0; round < 50; round++) {
        bad |= expect_error("step before init", api.do_step(r->c, 0.0, r->h));
        bad |= expect_error("unknown vr", api.get_real(r->c, &unknown, 1, &x));
        bad |= expect_error("set unknown vr", api.set_real(r->c, &unknown, 1, &x));
        bad |= expect_error("integer of a real", api.get_int(r->c, &out0, 1, &k));
        bad |= expect_error("set output", api.set_real(r->c, &out0, 1, &x));
        bad |= expect_error("foreign state", api.set_state(r->c, junk));
        void *foreign = junk;
        bad |= expect_error("free foreign state", api.free_state(r->c, &foreign));
        bad |= expect_error("corrupt bytes", api.deserialize(r->c, (unsigned char *)junk,
                                                             sizeof junk, &st));
        bad |= expect_error("exit init before enter", api.exit_init(r->c));
    }
    if (n_errors_logged - before < 50 * 9) {
        fprintf(stderr, "only %d error messages for %d bad calls\n", n_errors_logged - before,
                50 * 9);
        bad = 1;
    }
    return bad;
}

/* After initialization: the first start value set to NaN must be refused, by the setter
 * (a fixed parameter) or by the step (an input), and change nothing. */
static int refuse_nan(Run *r, unsigned vr, double good) {
    double nan = NAN;
    int s = api.set_real(r->c, &vr, 1, &nan);
    if (s == ERROR_STATUS) return 0;  /* a fixed parameter after initialization */
    if (s > WARNING_STATUS) return 1;
    if (expect_error("step with a NaN input", api.do_step(r->c, r->t, r->h))) return 1;
    return api.set_real(r->c, &vr, 1, &good) > WARNING_STATUS;
}

/* Half the steps, the state saved and serialized, the other half, then the deserialized
 * state restored and the second half again. */
static int run_with_state(Run *r, int n, int threads) {
    int half = n / 2, bad = steps(r, half, threads);
    void *saved = NULL, *restored = NULL;
    size_t size = 0;
    if (bad || api.get_state(r->c, &saved) > WARNING_STATUS ||
        api.state_size(r->c, saved, &size) > WARNING_STATUS)
        return 1;
    unsigned char *buf = malloc(size);
    double t_saved = r->t;
    bad |= !buf || api.serialize(r->c, saved, buf, size) > WARNING_STATUS;
    bad |= bad || steps(r, n - half, threads);
    bad |= bad || api.deserialize(r->c, buf, size, &restored) > WARNING_STATUS;
    bad |= bad || api.set_state(r->c, restored) > WARNING_STATUS;
    r->t = t_saved;
    bad |= bad || steps(r, n - half, threads);
    bad |= api.free_state(r->c, &saved) > WARNING_STATUS;
    bad |= api.free_state(r->c, &restored) > WARNING_STATUS;
    free(buf);
    return bad;
}

int main(int argc, char **argv) {
    if (argc < 5) {
        fprintf(stderr, "usage: mini_host binary.so guid resource-uri steps [options]\n");
        return 2;
    }
    int logging_on = 0, fmi3 = 0, threads = 0, with_misuse = 0, with_state = 0;
    double t0 = 0.0;
    unsigned rvr[MAXV], ivr[MAXV], bvr[MAXV];
    double rval[MAXV], bval[MAXV];
    int ival[MAXV], nr = 0, ni = 0, nb = 0;
    Run r = {0};
    r.h = 5e-5;
    for (int i = 5; i < argc; i++) {
        if (!strcmp(argv[i], "--logging-on")) logging_on = 1;
        else if (!strcmp(argv[i], "--fmi3")) fmi3 = 1;
        else if (!strcmp(argv[i], "--threads")) threads = 1;
        else if (!strcmp(argv[i], "--misuse")) with_misuse = 1;
        else if (!strcmp(argv[i], "--state")) with_state = 1;
        else if (!strcmp(argv[i], "--start-time") && i + 1 < argc) t0 = atof(argv[++i]);
        else if (!strcmp(argv[i], "--dlopen-local") && i + 1 < argc) {
            if (!dlopen(argv[++i], RTLD_NOW | RTLD_LOCAL)) {
                fprintf(stderr, "dlopen %s: %s\n", argv[i], dlerror());
                return 2;
            }
        } else if (!strcmp(argv[i], "--real") && i + 1 < argc) {
            unsigned vr;
            double v;
            if (sscanf(argv[++i], "%u=%lf", &vr, &v) == 2 && nr < MAXV) {
                rvr[nr] = vr;
                rval[nr++] = v;
            }
        } else if (!strcmp(argv[i], "--bad-real") && i + 1 < argc) {
            unsigned vr;
            double v;
            if (sscanf(argv[++i], "%u=%lf", &vr, &v) == 2 && nb < MAXV) {
                bvr[nb] = vr;
                bval[nb++] = v;
            }
        } else if (!strcmp(argv[i], "--int") && i + 1 < argc) {
            unsigned vr;
            int v;
            if (sscanf(argv[++i], "%u=%d", &vr, &v) == 2 && ni < MAXV) {
                ivr[ni] = vr;
                ival[ni++] = v;
            }
        } else if (!strcmp(argv[i], "--out") && i + 1 < argc && r.nout < MAXV) {
            r.out[r.nout++] = (unsigned)strtoul(argv[++i], NULL, 10);
        }
    }
    lib = dlopen(argv[1], RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        fprintf(stderr, "dlopen: %s\n", dlerror());
        return 2;
    }
    api = fmi3 ? load_fmi3() : load_fmi2();
    int n = atoi(argv[4]);
    r.c = api.instantiate("mini", argv[2], argv[3], logging_on);
    if (!r.c) {
        fprintf(stderr, "instantiation returned NULL\n");
        return 3;
    }
    int bad = with_misuse ? misuse(&r) : 0;
    r.t = t0;
    if (nr && api.set_real(r.c, rvr, (size_t)nr, rval) > WARNING_STATUS) bad = 1;
    if (ni && api.set_int(r.c, ivr, (size_t)ni, ival) > WARNING_STATUS) bad = 1;
    if (api.start(r.c, t0) > WARNING_STATUS) bad = 1;
    if (nb && !bad) {  /* refused by the exit, which may then be retried */
        bad |= api.set_real(r.c, bvr, (size_t)nb, bval) > WARNING_STATUS;
        bad |= expect_error("exit with an invalid parameter", api.exit_init(r.c));
        bad |= nr && api.set_real(r.c, rvr, (size_t)nr, rval) > WARNING_STATUS;
    }
    if (bad || api.exit_init(r.c) > WARNING_STATUS) {
        fprintf(stderr, "initialization failed\n");
        api.free_instance(r.c);
        return 4;
    }
    if (with_misuse && nr) bad |= refuse_nan(&r, rvr[0], rval[0]);
    bad |= with_state ? run_with_state(&r, n, threads) : steps(&r, n, threads);
    if (api.terminate(r.c) > WARNING_STATUS) bad = 1;
    api.free_instance(r.c);
    if (with_misuse) bad |= expect_error("call on a freed instance", api.do_step(r.c, 0.0, r.h));
    dlclose(lib);
    return bad ? 1 : 0;
}
