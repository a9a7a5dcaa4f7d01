/*
 * deasense native binary: reading and writing variables (see values.h).
 */
#include "values.h"

#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>

#include "logging.h"

/* Why a variable may not be set now: "" if it may. */
static const char *set_refusal(const Instance *I, const VarInfo *v, char *buf, size_t n) {
    if (v->variability == V_CONSTANT) return "it is a constant";
    if (v->causality != C_PARAMETER && v->causality != C_INPUT)
        return "only parameters and inputs can be set";
    if (v->causality == C_PARAMETER && I->phase == S_STEP && v->variability != V_TUNABLE) {
        snprintf(buf, n, "it is a fixed parameter and initialization has ended (%sReset, then "
                 "set it before %sExitInitializationMode)", I->F->prefix, I->F->prefix);
        return buf;
    }
    return "";
}

/* 1 if every reference is known, of the type, and (setting) may be set now. */
static int check_refs(Instance *I, const char *function, const uint32_t vr[], size_t nvr,
                      const void *values, int type, int setting) {
    const Flavor *F = I->F;
    if (nvr > 0 && (!vr || !values)) {
        logf_(I, ST_ERROR, "%s: %s: NULL array for %zu value references", I->name, function, nvr);
        return 0;
    }
    if (setting && I->phase == S_TERMINATED) {
        logf_(I, ST_ERROR, "%s: %s is not allowed after %sTerminate", I->name, function,
              F->prefix);
        return 0;
    }
    for (size_t i = 0; i < nvr; i++) {
        if (vr[i] >= I->nvars || !I->vars[vr[i]].known) {
            logf_(I, ST_ERROR, "%s: %s: unknown value reference %u (this FMU has %zu)", I->name,
                  function, (unsigned)vr[i], I->nvars);
            return 0;
        }
        const VarInfo *v = &I->vars[vr[i]];
        if (v->type != type) {
            logf_(I, ST_ERROR, "%s: %s: value reference %u (%s) is of type %s, not %s",
                  I->name, function, (unsigned)vr[i], v->name, F->type_names[v->type],
                  F->type_names[type]);
            return 0;
        }
        if (!setting) continue;
        char buf[256];
        const char *refusal = set_refusal(I, v, buf, sizeof buf);
        if (*refusal) {
            logf_(I, ST_ERROR, "%s: %s: cannot set %s %s (value reference %u): %s", I->name,
                  function, CAUSALITY_NAME[v->causality], v->name, (unsigned)vr[i], refusal);
            return 0;
        }
    }
    return 1;
}

static PyObj *ref_list(const uint32_t vr[], size_t nvr) {
    PyObj *l = py.PyList_New((Py_ssz)nvr);
    for (size_t i = 0; l && i < nvr; i++) {
        PyObj *x = py.PyLong_FromUnsignedLong(vr[i]);
        if (!x) {
            CLEAR(l);
            break;
        }
        py.PyList_SetItem(l, (Py_ssz)i, x);  /* steals x */
    }
    return l;
}

/* An integer element: a Python int, or an object with an int .value (ctypes). */
static PyObj *int_of(PyObj *x) {
    PyObj *value = py.PyObject_GetAttrString(x, "value");
    if (!value) {
        py.PyErr_Clear();
        py.Py_IncRef(x);
        return x;
    }
    return value;
}

/* Stores element x of the getter's result as values[i]; ST_OK or logged. */
static Status store_value(Instance *I, int type, const char *function, uint32_t vr, PyObj *x,
                          void *values, size_t i) {
    switch (type) {
    case T_FLOAT64:
        ((double *)values)[i] = py.PyFloat_AsDouble(x);
        break;
    case T_INT32: {
        long v = py.PyLong_AsLong(x);
        if (!py.PyErr_Occurred() && (v > INT32_MAX || v < INT32_MIN)) {
            logf_(I, ST_ERROR, "%s: %s: %s = %ld does not fit an %s", I->name, function,
                  I->vars[vr].name, v, I->F->c_type_names[type]);
            ((int32_t *)values)[i] = (int32_t)v;
            return ST_ERROR;
        }
        ((int32_t *)values)[i] = (int32_t)v;
        break;
    }
    case T_INT64: {
        PyObj *n = int_of(x);
        ((int64_t *)values)[i] = py.PyLong_AsLong(n);
        decref(n);
        break;
    }
    case T_UINT64: {
        PyObj *n = int_of(x);
        ((uint64_t *)values)[i] = py.PyLong_AsUnsignedLong(n);
        decref(n);
        break;
    }
    case T_BOOLEAN: {
        int b = py.PyObject_IsTrue(x);
        if (I->F->boolean_is_int) ((int *)values)[i] = b > 0;
        else ((bool *)values)[i] = b > 0;
        break;
    }
    case T_STRING: {
        PyObj *str = py.PyObject_Str(x);
        PyObj *b = str ? py.PyUnicode_AsUTF8String(str) : NULL;
        decref(str);
        ((const char **)values)[i] = b ? py.PyBytes_AsString(b) : "";
        /* the buffers stay valid until the next string read or the instance is freed */
        if (b && I->strings && py.PyList_Append(I->strings, b) != 0) py.PyErr_Clear();
        decref(b);
        break;
    }
    default:
        break;  /* no variable has another type: check_refs refused the call */
    }
    return ST_OK;
}

/* get_<type>(refs) as a sequence of nvr elements (new reference), or NULL (logged). */
static PyObj *call_getter(Instance *I, int type, const char *function, const uint32_t vr[],
                          size_t nvr, PyObj **result) {
    PyObj *refs = ref_list(vr, nvr);
    PyObj *r = refs ? py.PyObject_CallFunctionObjArgs(I->m_get[type], refs, NULL) : NULL;
    decref(refs);
    *result = r;
    if (python_result(I, r, function) != ST_OK) return NULL;
    PyObj *seq = py.PySequence_Fast(r, "the getter must return a list");
    if (!seq || py.PySequence_Size(seq) != (Py_ssz)nvr) {
        if (!seq) py.PyErr_Clear();
        logf_(I, ST_ERROR, "%s: %s: the model returned %ld values for %zu references", I->name,
              function, seq ? (long)py.PySequence_Size(seq) : -1L, nvr);
        decref(seq);
        return NULL;
    }
    return seq;
}

static int has_accessor(Instance *I, PyObj *m, int type, const char *function) {
    if (m) return 1;
    logf_(I, ST_ERROR, "%s: %s: the model has no %s accessor", I->name, function,
          I->F->type_names[type]);
    return 0;
}

Status get_values(Instance *I, int type, const char *function, const uint32_t vr[],
                  size_t nvr, void *values) {
    if (!check_refs(I, function, vr, nvr, values, type, 0)) return ST_ERROR;
    if (nvr == 0) return ST_OK;
    if (!has_accessor(I, I->m_get[type], type, function)) return ST_ERROR;
    PyGILState g = gil_take();
    PyObj *r = NULL;
    PyObj *seq = call_getter(I, type, function, vr, nvr, &r);
    Status s = seq ? ST_OK : ST_ERROR;
    if (s == ST_OK && type == T_STRING) {
        CLEAR(I->strings);
        I->strings = py.PyList_New(0);
    }
    for (size_t i = 0; s == ST_OK && i < nvr; i++) {
        PyObj *x = py.PySequence_GetItem(seq, (Py_ssz)i);
        if (!x) break;
        s = store_value(I, type, function, vr[i], x, values, i);
        decref(x);
        if (py.PyErr_Occurred()) {
            char *what = take_exception();
            logf_(I, ST_ERROR, "%s: %s: %s: %s", I->name, function, I->vars[vr[i]].name, what);
            free(what);
            s = ST_ERROR;
        }
    }
    decref(seq);
    decref(r);
    gil_give(g);
    return outcome(I, s);
}

/* values[i] as a new Python object (NULL on failure). */
static PyObj *load_value(const Instance *I, int type, const void *values, size_t i) {
    switch (type) {
    case T_FLOAT64: return py.PyFloat_FromDouble(((const double *)values)[i]);
    case T_INT32: return py.PyLong_FromLong(((const int32_t *)values)[i]);
    case T_INT64: return py.PyLong_FromLong((long)((const int64_t *)values)[i]);
    case T_UINT64: return py.PyLong_FromUnsignedLong((unsigned long)((const uint64_t *)values)[i]);
    case T_BOOLEAN:
        return py.PyBool_FromLong(I->F->boolean_is_int ? ((const int *)values)[i] != 0
                                                       : ((const bool *)values)[i]);
    case T_STRING: return py.PyUnicode_FromString(((const char *const *)values)[i]);
    default: return NULL;
    }
}

Status set_values(Instance *I, int type, const char *function, const uint32_t vr[],
                  size_t nvr, const void *values) {
    if (!check_refs(I, function, vr, nvr, values, type, 1)) return ST_ERROR;
    if (nvr == 0) return ST_OK;
    if (!has_accessor(I, I->m_set[type], type, function)) return ST_ERROR;
    if (type == T_STRING)
        for (size_t i = 0; i < nvr; i++)
            if (!((const char *const *)values)[i]) {
                logf_(I, ST_ERROR, "%s: %s: NULL string for %s", I->name, function,
                      I->vars[vr[i]].name);
                return ST_ERROR;
            }
    PyGILState g = gil_take();
    PyObj *refs = ref_list(vr, nvr);
    PyObj *vals = py.PyList_New((Py_ssz)nvr);
    for (size_t i = 0; vals && i < nvr; i++) {
        PyObj *x = load_value(I, type, values, i);
        if (!x) {
            CLEAR(vals);
            break;
        }
        py.PyList_SetItem(vals, (Py_ssz)i, x);
    }
    PyObj *r = refs && vals ? py.PyObject_CallFunctionObjArgs(I->m_set[type], refs, vals, NULL)
                            : NULL;
    decref(refs);
    decref(vals);
    Status s = python_result(I, r, function);
    decref(r);
    gil_give(g);
    return outcome(I, s);
}
