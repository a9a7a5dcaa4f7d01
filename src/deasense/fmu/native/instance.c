/*
 * deasense native binary: the instance's life cycle, shared by the FMI front ends (see
 * instance.h): instantiation (the slave class found through resources/slavemodule.txt,
 * its registered variables, its log queue), the debug-logging switch, and the steps of
 * the life cycle from setup to reset.  Bad calls leave the instance as it was, and no
 * Python exception turns into a fatal status.
 */
#include "instance.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "logging.h"
#include "registry.h"
#include "resources.h"
#include "state.h"

const char *const PHASE_NAME[] = {"the instantiated state", "initialization mode",
                                  "step mode", "the terminated state"};
const char *const CAUSALITY_NAME[] = {"parameter", "calculated parameter", "input",
                                      "output", "local", "independent"};

/* ------------------------------------------------------------------------------------
 * The binary's Python side: loading the slave class and describing its variables.
 * The front end's prelude defines _BASES, _KINDS, _EXPORTER and _MIN_PYTHON.
 * ---------------------------------------------------------------------------------- */
_Static_assert(T_OTHER == 14, "HELPER_SOURCE's _OTHER");
static const char HELPER_SOURCE[] =
    "import sys, importlib\n"
    "_OTHER = 14\n"
    "_CAUSALITY = {'parameter': 0, 'calculatedParameter': 1, 'input': 2, 'output': 3,\n"
    "              'local': 4, 'independent': 5, 'structuralParameter': 0}\n"
    "_VARIABILITY = {'constant': 0, 'fixed': 1, 'tunable': 2, 'discrete': 3, 'continuous': 4}\n"
    "def _is_slave(obj):\n"
    "    return (isinstance(obj, type) and obj.__name__ not in _BASES\n"
    "            and any(b.__name__ in _BASES for b in obj.__mro__)\n"
    "            and not getattr(obj, '__abstractmethods__', None))\n"
    "def load(resources, module_name, model_identifier):\n"
    "    if sys.version_info < _MIN_PYTHON:\n"
    "        need = '.'.join(map(str, _MIN_PYTHON))\n"
    "        raise RuntimeError(f'{_EXPORTER} in this FMU needs Python >= {need}, this is '\n"
    "                           f'{sys.version.split()[0]} (set DEASENSE_LIBPYTHON to a '\n"
    "                           'newer libpython)')\n"
    "    mod = sys.modules.get(module_name)\n"
    "    if mod is None:\n"
    "        # on sys.path only while the entry module imports: no growth per instance\n"
    "        added = resources not in sys.path\n"
    "        if added:\n"
    "            sys.path.insert(0, resources)\n"
    "        try:\n"
    "            mod = importlib.import_module(module_name)\n"
    "        finally:\n"
    "            if added and resources in sys.path:\n"
    "                sys.path.remove(resources)\n"
    "    cls = getattr(mod, model_identifier, None) if model_identifier else None\n"
    "    if _is_slave(cls):\n"
    "        return cls\n"
    "    # pythonfmu's rule (builder.get_model_class): the subclass with the longest MRO\n"
    "    found = {o: len(o.__mro__) for o in vars(mod).values() if _is_slave(o)}\n"
    "    if not found:\n"
    "        raise LookupError(f'module {module_name} defines no {_BASES[0]} subclass')\n"
    "    top = max(found.values())\n"
    "    best = [c for c, n in found.items() if n == top]\n"
    "    if len(best) > 1:\n"
    "        raise LookupError(f'module {module_name}: several {_BASES[0]} subclasses {best}')\n"
    "    return best[0]\n"
    "def _kind(v):\n"
    "    if getattr(v, 'dimensions', None):\n"
    "        return _OTHER  # arrays: not supported by this binary\n"
    "    for b in type(v).__mro__:\n"
    "        if b.__name__ in _KINDS:\n"
    "            return _KINDS[b.__name__]\n"
    "    return _OTHER\n"
    "def describe(inst):\n"
    "    out = []\n"
    "    for vr, v in inst.vars.items():\n"
    "        c = getattr(v.causality, 'name', None) or 'local'\n"
    "        va = getattr(v.variability, 'name', None) or 'continuous'\n"
    "        out.append((int(vr), _kind(v), _CAUSALITY.get(c, 4), _VARIABILITY.get(va, 4),\n"
    "                    str(v.name)))\n"
    "    return out\n"
    "def categories(inst):\n"
    "    return [str(k) for k in getattr(inst, 'log_categories', {})]\n";

/* ------------------------------------------------------------------------------------
 * Binding a Python slave object
 * ---------------------------------------------------------------------------------- */
/* The helper's functions refer to their globals, the helper dict itself: clear it so
 * that it is freed now, not at some later garbage collection. */
static void release_helper(Instance *I) {
    if (I->helper) py.PyDict_Clear(I->helper);
    CLEAR(I->helper);
}

static void release_slave(Instance *I) {
    CLEAR(I->m_setup);
    CLEAR(I->m_enter);
    CLEAR(I->m_exit);
    CLEAR(I->m_step);
    CLEAR(I->m_terminate);
    for (int t = 0; t < T_COUNT; t++) {
        CLEAR(I->m_get[t]);
        CLEAR(I->m_set[t]);
    }
    CLEAR(I->m_get_state);
    CLEAR(I->m_set_state);
    CLEAR(I->log_queue);
    CLEAR(I->strings);
    CLEAR(I->inst);
}

/* Every Python object of the instance (with the GIL held). */
static void release_python(Instance *I) {
    release_slave(I);
    CLEAR(I->m_to_bytes);
    CLEAR(I->m_from_bytes);
    CLEAR(I->cls);
    release_helper(I);
}

static void free_vars(VarInfo *vars, size_t n) {
    if (!vars) return;
    for (size_t i = 0; i < n; i++) free(vars[i].name);
    free(vars);
}

static PyObj *helper_call(Instance *I, const char *name, PyObj *a, PyObj *b, PyObj *c) {
    PyObj *f = py.PyDict_GetItemString(I->helper, name);  /* borrowed */
    if (!f) return NULL;
    return py.PyObject_CallFunctionObjArgs(f, a, b, c, NULL);
}

/* The table's size (highest value reference + 1): 0, -1 (exception) or -2 (bad refs). */
static int table_size(PyObj *seq, Py_ssz n, size_t *maxvr) {
    *maxvr = 0;
    if (n < 0) return py.PyErr_Occurred() ? -1 : -2;
    for (Py_ssz i = 0; i < n; i++) {
        PyObj *row = py.PySequence_GetItem(seq, i);
        long vr = row ? py.PyLong_AsLong(py.PyTuple_GetItem(row, 0)) : -1;
        decref(row);
        if (vr < 0 || vr > 10000000) return py.PyErr_Occurred() ? -1 : -2;
        if ((size_t)vr + 1 > *maxvr) *maxvr = (size_t)vr + 1;
    }
    return 0;
}

static void read_var_row(PyObj *row, VarInfo *vars) {
    long vr = py.PyLong_AsLong(py.PyTuple_GetItem(row, 0));
    VarInfo *v = &vars[vr];
    v->known = 1;
    v->type = (int)py.PyLong_AsLong(py.PyTuple_GetItem(row, 1));
    v->causality = (int)py.PyLong_AsLong(py.PyTuple_GetItem(row, 2));
    v->variability = (int)py.PyLong_AsLong(py.PyTuple_GetItem(row, 3));
    PyObj *nb = py.PyUnicode_AsUTF8String(py.PyTuple_GetItem(row, 4));
    free(v->name);
    v->name = dup_str(nb ? py.PyBytes_AsString(nb) : "?");
    decref(nb);
    if (v->type < 0 || v->type > T_OTHER) v->type = T_OTHER;
    if (v->causality < 0 || v->causality > C_INDEPENDENT) v->causality = C_LOCAL;
    if (v->variability < 0 || v->variability > V_CONTINUOUS) v->variability = V_CONTINUOUS;
}

/* Reads the variable table of the slave (value reference -> type, causality,
 * variability): 0, -1 (a Python exception is set) or -2 (bad value references). */
static int read_vars(Instance *I, PyObj *inst, VarInfo **out, size_t *nout) {
    PyObj *table = helper_call(I, "describe", inst, NULL, NULL);
    if (!table) return -1;
    PyObj *seq = py.PySequence_Fast(table, "describe() must return a list");
    decref(table);
    if (!seq) return -1;
    Py_ssz n = py.PySequence_Size(seq);
    size_t maxvr = 0;
    int rv = table_size(seq, n, &maxvr);
    if (rv != 0) {
        decref(seq);
        return rv;
    }
    VarInfo *vars = calloc(maxvr ? maxvr : 1, sizeof *vars);
    for (Py_ssz i = 0; vars && i < n; i++) {
        PyObj *row = py.PySequence_GetItem(seq, i);
        read_var_row(row, vars);
        decref(row);
    }
    decref(seq);
    if (py.PyErr_Occurred()) {
        free_vars(vars, maxvr);
        return -1;
    }
    *out = vars;
    *nout = maxvr;
    return 0;
}

static PyObj *method(PyObj *obj, const char *name) {
    PyObj *m = py.PyObject_GetAttrString(obj, name);
    if (!m) py.PyErr_Clear();
    return m;
}

/* cls(instance_name=..., resources=..., visible=False), or NULL (exception set). */
static PyObj *construct_slave(Instance *I) {
    PyObj *kwargs = py.PyDict_New();
    PyObj *name = py.PyUnicode_FromString(I->name);
    PyObj *res = py.PyUnicode_DecodeFSDefault(I->resources);
    PyObj *args = py.PyTuple_New(0);
    PyObj *inst = NULL;
    if (kwargs && name && res && args) {
        py.PyDict_SetItemString(kwargs, "instance_name", name);
        py.PyDict_SetItemString(kwargs, "resources", res);
        py.PyDict_SetItemString(kwargs, "visible", py.False);
        inst = py.PyObject_Call(I->cls, args, kwargs);
    }
    decref(args);
    decref(kwargs);
    decref(name);
    decref(res);
    return inst;
}

/* Takes inst (and its variable table) as the instance's slave. */
static void bind_methods(Instance *I, PyObj *inst, VarInfo *vars, size_t nvars, PyObj *queue) {
    release_slave(I);
    free_vars(I->vars, I->nvars);
    I->inst = inst;
    I->vars = vars;
    I->nvars = nvars;
    I->log_queue = queue;
    I->m_setup = method(inst, "setup_experiment");
    I->m_enter = method(inst, "enter_initialization_mode");
    I->m_exit = method(inst, "exit_initialization_mode");
    I->m_step = method(inst, "do_step");
    I->m_terminate = method(inst, "terminate");
    for (int t = 0; t < T_COUNT; t++) {
        I->m_get[t] = I->F->getters[t] ? method(inst, I->F->getters[t]) : NULL;
        I->m_set[t] = I->F->setters[t] ? method(inst, I->F->setters[t]) : NULL;
    }
    I->m_get_state = method(inst, "_get_fmu_state");
    I->m_set_state = method(inst, "_set_fmu_state");
    if (!I->m_to_bytes) I->m_to_bytes = method(I->cls, "_fmu_state_to_bytes");
    if (!I->m_from_bytes) I->m_from_bytes = method(I->cls, "_fmu_state_from_bytes");
}

/* Constructs a new slave object and binds it (the old one is kept on failure). */
static Status new_slave(Instance *I, const char *function) {
    PyObj *inst = construct_slave(I);
    if (!inst) {
        char *what = take_exception();
        logf_(I, ST_ERROR, "%s: %s: the model class %s could not be constructed: %s", I->name,
              function, DEASENSE_MODEL_IDENTIFIER, what);
        free(what);
        return ST_ERROR;
    }
    VarInfo *vars = NULL;
    size_t nvars = 0;
    int rv = read_vars(I, inst, &vars, &nvars);
    if (rv != 0) {
        char *what = rv == -1 ? take_exception() : dup_str("bad value references");
        logf_(I, ST_ERROR, "%s: %s: cannot read the variables of the model: %s", I->name,
              function, what);
        free(what);
        decref(inst);
        return ST_ERROR;
    }
    PyObj *queue = method(inst, "log_queue");
    if (!queue || py.PyList_Size(queue) < 0) {
        py.PyErr_Clear();
        CLEAR(queue);
    }
    /* This binary turns the slave's results into statuses (pythonfmu's cannot): the
     * deasense adapters then report a failure by returning False instead of refusing
     * every later step. */
    if (py.PyObject_SetAttrString(inst, "_statuses_from_results", py.True) != 0)
        py.PyErr_Clear();
    bind_methods(I, inst, vars, nvars, queue);
    drain(I);
    return ST_OK;
}

static void free_instance_memory(Instance *I) {
    free(I->name);
    free(I->guid);
    free(I->resources);
    free_strings(I->categories, I->ncategories);
    free_strings(I->known_categories, I->nknown);
    free_vars(I->vars, I->nvars);
    free(I);
}

/* ------------------------------------------------------------------------------------
 * Instantiation
 * ---------------------------------------------------------------------------------- */
/* The helper's functions in a fresh dict (prelude + HELPER_SOURCE); ST_OK or logged. */
static Status load_helper(Instance *I, const char *function) {
    Text source = {0};
    text_printf(&source, "%s\n%s", I->F->python_prelude, HELPER_SOURCE);
    PyObj *code = source.buf ? py.Py_CompileString(source.buf, "<deasense native binary>",
                                                   Py_file_input)
                             : NULL;
    free(source.buf);
    PyObj *globals = code ? py.PyDict_New() : NULL;
    PyObj *builtins = globals ? py.PyImport_ImportModule("builtins") : NULL;
    PyObj *r = NULL;
    if (builtins && py.PyDict_SetItemString(globals, "__builtins__", builtins) == 0)
        r = py.PyEval_EvalCode(code, globals, globals);
    decref(builtins);
    decref(code);
    if (!r) {
        char *what = take_exception();
        logf_(I, ST_ERROR, "%s: %s: internal error: %s", I->name, function, what);
        free(what);
        if (globals) py.PyDict_Clear(globals);
        decref(globals);
        return ST_ERROR;
    }
    decref(r);
    I->helper = globals;
    return ST_OK;
}

/* The slave class from the entry module; ST_OK or logged. */
static Status load_class(Instance *I, const char *function, const char *module) {
    PyObj *res = py.PyUnicode_DecodeFSDefault(I->resources);
    PyObj *mod = py.PyUnicode_FromString(module);
    PyObj *ident = py.PyUnicode_FromString(DEASENSE_MODEL_IDENTIFIER);
    I->cls = res && mod && ident ? helper_call(I, "load", res, mod, ident) : NULL;
    decref(res);
    decref(mod);
    decref(ident);
    if (I->cls) return ST_OK;
    char *what = take_exception();
    logf_(I, ST_ERROR, "%s: %s: cannot load the model from %s (module %s): %s", I->name,
          function, I->resources, module, what);
    free(what);
    return ST_ERROR;
}

/* The slave's log categories, for the debug-logging switch. */
static void read_known_categories(Instance *I) {
    PyObj *cats = helper_call(I, "categories", I->inst, NULL, NULL);
    Py_ssz n = cats ? py.PyList_Size(cats) : 0;
    if (n > 0) I->known_categories = calloc((size_t)n, sizeof(char *));
    for (Py_ssz i = 0; I->known_categories && i < n; i++) {
        PyObj *b = py.PyUnicode_AsUTF8String(py.PyList_GetItem(cats, i));
        I->known_categories[i] = dup_str(b ? py.PyBytes_AsString(b) : "");
        decref(b);
        I->nknown = (size_t)i + 1;
    }
    decref(cats);
    py.PyErr_Clear();
}

/* Helper, class, slave object; on failure every Python object is released again. */
static Status bind_model(Instance *I, const char *function, const char *module) {
    Status s = load_helper(I, function);
    if (s == ST_OK) s = load_class(I, function, module);
    if (s == ST_OK) s = new_slave(I, function);
    if (s == ST_OK) read_known_categories(I);
    else release_python(I);
    return s;
}

static void log_banner(Instance *I) {
    if (!I->logging_on) return;
    char line[1536];
    const char *v = py.Py_GetVersion();
    snprintf(line, sizeof line, "%s: %s: Python %.*s from %s", I->name, I->F->binary_version,
             (int)strcspn(v, " "), v, python_description());
    line[strcspn(line, "\n")] = 0;
    log_message(I, ST_OK, "logAll", line);
}

/* Everything that can be checked before Python runs; the resources path or NULL. */
static char *check_instantiation(const Flavor *F, const Instantiation *a, char *module,
                                 size_t nmodule) {
    const char *name = a->name;
    if (DEASENSE_GUID[0] && (!a->token || strcmp(a->token, DEASENSE_GUID) != 0)) {
        log_error_to(&a->log, name, "%s: %s: %s %s does not match this FMU's %s (a different "
                     "build of %s?)", name, a->function, F->token_name,
                     a->token ? a->token : "(null)", DEASENSE_GUID, DEASENSE_MODEL_IDENTIFIER);
        return NULL;
    }
    const char *why = NULL;
    char *resources = F->resource_path(a->location, &why);
    if (!resources) {
        log_error_to(&a->log, name, "%s: %s: %s '%s': %s", name, a->function,
                     F->location_name, a->location ? a->location : "(null)", why);
        return NULL;
    }
    char reason[8192];
    if (read_entry_module(resources, a->location, F->location_name, module, nmodule, reason,
                          sizeof reason) != 0) {
        log_error_to(&a->log, name, "%s: %s: %s", name, a->function, reason);
        free(resources);
        return NULL;
    }
    Text pymsg = {0};
    if (ensure_python(&pymsg) != 0) {
        log_error_to(&a->log, name, "%s: %s: %s", name, a->function,
                     pymsg.buf ? pymsg.buf : "Python unavailable");
        free(pymsg.buf);
        free(resources);
        return NULL;
    }
    free(pymsg.buf);
    return resources;
}

Instance *instance_create(const Flavor *F, const Instantiation *given) {
    Instantiation a = *given;  /* without a logger (FMI 3 allows it) messages are dropped */
    a.name = a.name && *a.name ? a.name : "";
    if (!*a.name) {
        log_error_to(&a.log, a.name, "%s: the instance name is empty", a.function);
        return NULL;
    }
    char module[256] = "";
    char *resources = check_instantiation(F, &a, module, sizeof module);
    if (!resources) return NULL;
    Instance *I = calloc(1, sizeof *I);
    if (!I) {
        log_error_to(&a.log, a.name, "%s: %s: out of memory", a.name, a.function);
        free(resources);
        return NULL;
    }
    I->F = F;
    I->name = dup_str(a.name);
    I->guid = dup_str(a.token ? a.token : "");
    I->resources = resources;
    I->log = a.log;
    I->logging_on = a.logging_on;
    I->phase = S_INSTANTIATED;
    log_banner(I);
    PyGILState g = gil_take();
    Status status = bind_model(I, a.function, module);
    gil_give(g);
    if (status != ST_OK || registry_add(&g_instances, I) != 0) {
        if (status == ST_OK) {  /* registry out of memory */
            g = gil_take();
            release_python(I);
            gil_give(g);
        }
        free_instance_memory(I);
        return NULL;
    }
    return I;
}

void instance_free(void *c) {
    if (!c || !registry_remove(&g_instances, c)) return;
    Instance *I = c;
    if (python_running()) {
        PyGILState g = gil_take();
        free_owned_states(I);
        drain(I);
        release_python(I);
        gil_give(g);
    }
    free_instance_memory(I);
}

Instance *instance_live(void *c) {
    if (!c || !registry_has(&g_instances, c)) return NULL;
    Instance *I = c;
    I->logged = ST_OK;
    return I;
}

int phase_is(Instance *I, const char *function, int allowed_mask) {
    if (allowed_mask & (1 << I->phase)) return 1;
    logf_(I, ST_ERROR, "%s: %s is not allowed in %s", I->name, function, PHASE_NAME[I->phase]);
    return 0;
}

Status set_debug_logging(Instance *I, const char *function, int logging_on, size_t n,
                         const char *const categories[]) {
    if (n > 0 && !categories) {
        logf_(I, ST_ERROR, "%s: %s: categories is NULL", I->name, function);
        return ST_ERROR;
    }
    Status status = ST_OK;
    char **list = n ? calloc(n, sizeof *list) : NULL;
    size_t kept = 0;
    for (size_t i = 0; i < n; i++) {
        const char *cat = categories[i];
        int known = 0;
        for (size_t k = 0; cat && k < I->nknown; k++)
            known |= strcmp(cat, I->known_categories[k]) == 0;
        if (!known) {
            logf_(I, ST_WARNING, "%s: %s: unknown log category '%s' ignored", I->name,
                  function, cat ? cat : "(null)");
            status = ST_WARNING;
        } else if (list) {
            list[kept++] = dup_str(cat);
        }
    }
    free_strings(I->categories, I->ncategories);
    I->categories = list;
    I->ncategories = kept;
    I->logging_on = logging_on;
    /* every category was unknown: log nothing rather than everything */
    if (n > 0 && kept == 0 && logging_on) I->logging_on = 0;
    return status;
}

/* ------------------------------------------------------------------------------------
 * Life cycle
 * ---------------------------------------------------------------------------------- */
Status call_plain(Instance *I, PyObj *m, const char *function, PyObj *a, PyObj *b, PyObj *c,
                  PyObj **result_out) {
    if (!m) {
        if (result_out) *result_out = NULL;
        return ST_OK;  /* the slave has no such method: nothing to do */
    }
    PyObj *r = py.PyObject_CallFunctionObjArgs(m, a, b, c, NULL);
    Status s = python_result(I, r, function);
    if (result_out) *result_out = r;
    else decref(r);
    return s;
}

static PyObj *float_or_none(int defined, double x) {
    if (defined) return py.PyFloat_FromDouble(x);
    py.Py_IncRef(py.None);
    return py.None;
}

Status setup_experiment(Instance *I, const char *function, int tolerance_defined,
                        double tolerance, double start, int stop_defined, double stop) {
    if (!phase_is(I, function, P(S_INSTANTIATED))) return ST_ERROR;
    if (!isfinite(start) || (stop_defined && !(stop >= start)) ||
        (tolerance_defined && !(tolerance > 0))) {
        logf_(I, ST_ERROR, "%s: %s: invalid experiment (start %g, stop %g%s, tolerance %g%s)",
              I->name, function, start, stop, stop_defined ? "" : " undefined", tolerance,
              tolerance_defined ? "" : " undefined");
        return ST_ERROR;
    }
    PyGILState g = gil_take();
    PyObj *t0 = py.PyFloat_FromDouble(start);
    PyObj *t1 = float_or_none(stop_defined, stop);
    PyObj *tol = float_or_none(tolerance_defined, tolerance);
    Status s = I->F->setup_args == 1
                   ? call_plain(I, I->m_setup, function, t0, NULL, NULL, NULL)
                   : call_plain(I, I->m_setup, function, t0, t1, tol, NULL);
    decref(t0);
    decref(t1);
    decref(tol);
    gil_give(g);
    if (s == ST_OK) I->last_time = start;
    return outcome(I, s);
}

Status enter_initialization(Instance *I, const char *function) {
    if (!phase_is(I, function, P(S_INSTANTIATED))) return ST_ERROR;
    PyGILState g = gil_take();
    Status s = call_plain(I, I->m_enter, function, NULL, NULL, NULL, NULL);
    gil_give(g);
    if (s == ST_OK) I->phase = S_INITIALIZATION;
    return outcome(I, s);
}

Status exit_initialization(Instance *I, const char *function) {
    if (!phase_is(I, function, P(S_INITIALIZATION))) return ST_ERROR;
    PyGILState g = gil_take();
    PyObj *r = NULL;
    Status s = call_plain(I, I->m_exit, function, NULL, NULL, NULL, &r);
    if (s == ST_OK && r == py.False) {
        /* the slave refused its parameters (and said why in the log) */
        if (I->logged < ST_ERROR)
            logf_(I, ST_ERROR, "%s: %s: the model refused to leave initialization mode",
                  I->name, function);
        s = ST_ERROR;
    }
    decref(r);
    gil_give(g);
    /* on an error the instance stays in initialization mode: correct and retry */
    if (s == ST_OK) I->phase = S_STEP;
    return outcome(I, s);
}

/* What do_step returned: True/False, or pythonfmu3's Fmi3StepResult (status, ...).
 * 1 accepted, 0 refused; *terminate set if the result asks for it. */
static int step_accepted(PyObj *r, int *terminate) {
    if (r == py.True) return 1;
    if (r == py.False || r == py.None) return 0;
    PyObj *status = py.PyObject_GetAttrString(r, "status");
    if (!status) {
        py.PyErr_Clear();
        int ok = py.PyObject_IsTrue(r);
        if (ok < 0) py.PyErr_Clear();
        return ok > 0;
    }
    long code = py.PyLong_AsLong(status);
    decref(status);
    if (py.PyErr_Occurred()) {
        py.PyErr_Clear();
        return 0;
    }
    PyObj *end = py.PyObject_GetAttrString(r, "terminateSimulation");
    if (!end) py.PyErr_Clear();
    if (end && terminate) *terminate = py.PyObject_IsTrue(end) > 0;
    if (end && py.PyErr_Occurred()) py.PyErr_Clear();
    decref(end);
    return code == ST_OK || code == ST_WARNING;
}

Status do_step(Instance *I, const char *function, double t, double h, int *terminate) {
    if (terminate) *terminate = 0;
    if (!phase_is(I, function, P(S_STEP))) return ST_ERROR;
    if (!isfinite(t) || !(h > 0) || !isfinite(h)) {
        logf_(I, ST_ERROR, "%s: %s: invalid step from t = %.9g s with h = %.9g s", I->name,
              function, t, h);
        return ST_ERROR;
    }
    PyGILState g = gil_take();
    PyObj *pt = py.PyFloat_FromDouble(t);
    PyObj *ph = py.PyFloat_FromDouble(h);
    PyObj *r = NULL;
    Status s = I->m_step ? call_plain(I, I->m_step, function, pt, ph, NULL, &r) : ST_ERROR;
    if (s == ST_OK && !step_accepted(r, terminate)) {
        /* refused: the state is the one before the call; a retry is valid */
        if (I->logged < ST_ERROR)
            logf_(I, ST_ERROR, "%s: %s: the model refused the step at t = %.9g s", I->name,
                  function, t);
        s = ST_ERROR;
    }
    decref(r);
    decref(pt);
    decref(ph);
    gil_give(g);
    if (s == ST_OK) I->last_time = t + h;
    return outcome(I, s);
}

Status terminate_instance(Instance *I, const char *function) {
    if (!phase_is(I, function, P(S_INSTANTIATED) | P(S_INITIALIZATION) | P(S_STEP)))
        return ST_ERROR;
    PyGILState g = gil_take();
    Status s = call_plain(I, I->m_terminate, function, NULL, NULL, NULL, NULL);
    gil_give(g);
    I->phase = S_TERMINATED;  /* even if terminate() raised: nothing more is computed */
    return outcome(I, s);
}

Status reset_instance(Instance *I, const char *function) {
    PyGILState g = gil_take();
    Status s = new_slave(I, function);
    gil_give(g);
    if (s == ST_OK) {
        I->phase = S_INSTANTIATED;
        I->last_time = 0.0;
    }
    return outcome(I, s);
}
