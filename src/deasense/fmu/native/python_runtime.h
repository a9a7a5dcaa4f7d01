/*
 * deasense native binary: the Python C API resolved at run time, libpython discovery,
 * interpreter start-up and one Python thread state per host thread.
 *
 * libpython is not linked.  A Python host (fmpy, libcosimpy) already has one, maybe
 * statically inside its executable; a C host (fmusim, OMSimulator) has none.  So every
 * Python function is looked up at run time (dlsym) and only the stable ABI (functions,
 * no struct layouts, no macros) is used: one binary works with any CPython >= 3.8 and
 * needs no Python headers to build.  Nothing here knows an FMI version.
 */
#ifndef DEASENSE_PYTHON_RUNTIME_H
#define DEASENSE_PYTHON_RUNTIME_H

#include "text.h"

typedef struct PyObj PyObj;
typedef int PyGILState;          /* enum PyGILState_STATE */
typedef long Py_ssz;              /* Py_ssize_t on LP64 */

#define PY_FUNCTIONS(X)                                                           \
    X(int, Py_IsInitialized, (void))                                              \
    X(void, Py_InitializeEx, (int))                                               \
    X(const char *, Py_GetVersion, (void))                                        \
    X(void *, PyEval_SaveThread, (void))                                          \
    X(void, PyEval_RestoreThread, (void *))                                       \
    X(PyGILState, PyGILState_Ensure, (void))                                      \
    X(void, PyGILState_Release, (PyGILState))                                     \
    X(void *, PyGILState_GetThisThreadState, (void))                              \
    X(void, Py_IncRef, (PyObj *))                                                 \
    X(void, Py_DecRef, (PyObj *))                                                 \
    X(PyObj *, PyErr_Occurred, (void))                                            \
    X(void, PyErr_Fetch, (PyObj **, PyObj **, PyObj **))                          \
    X(void, PyErr_NormalizeException, (PyObj **, PyObj **, PyObj **))             \
    X(void, PyErr_Clear, (void))                                                  \
    X(PyObj *, PyObject_Str, (PyObj *))                                           \
    X(PyObj *, PyObject_GetAttrString, (PyObj *, const char *))                   \
    X(int, PyObject_SetAttrString, (PyObj *, const char *, PyObj *))              \
    X(PyObj *, PyObject_CallObject, (PyObj *, PyObj *))                           \
    X(PyObj *, PyObject_Call, (PyObj *, PyObj *, PyObj *))                        \
    X(PyObj *, PyTuple_New, (Py_ssz))                                             \
    X(int, PyList_Append, (PyObj *, PyObj *))                                     \
    X(PyObj *, PyObject_CallFunctionObjArgs, (PyObj *, ...))                      \
    X(int, PyObject_IsTrue, (PyObj *))                                            \
    X(PyObj *, PyUnicode_FromString, (const char *))                              \
    X(PyObj *, PyUnicode_DecodeFSDefault, (const char *))                         \
    X(PyObj *, PyUnicode_AsUTF8String, (PyObj *))                                 \
    X(char *, PyBytes_AsString, (PyObj *))                                        \
    X(Py_ssz, PyBytes_Size, (PyObj *))                                            \
    X(PyObj *, PyBytes_FromStringAndSize, (const char *, Py_ssz))                 \
    X(PyObj *, PyLong_FromLong, (long))                                           \
    X(PyObj *, PyLong_FromUnsignedLong, (unsigned long))                          \
    X(long, PyLong_AsLong, (PyObj *))                                             \
    X(unsigned long, PyLong_AsUnsignedLong, (PyObj *))                            \
    X(PyObj *, PyFloat_FromDouble, (double))                                      \
    X(double, PyFloat_AsDouble, (PyObj *))                                        \
    X(PyObj *, PyBool_FromLong, (long))                                           \
    X(PyObj *, PyList_New, (Py_ssz))                                              \
    X(int, PyList_SetItem, (PyObj *, Py_ssz, PyObj *))                            \
    X(PyObj *, PyList_GetItem, (PyObj *, Py_ssz))                                 \
    X(Py_ssz, PyList_Size, (PyObj *))                                             \
    X(int, PyList_SetSlice, (PyObj *, Py_ssz, Py_ssz, PyObj *))                   \
    X(PyObj *, PySequence_Fast, (PyObj *, const char *))                          \
    X(Py_ssz, PySequence_Size, (PyObj *))                                         \
    X(PyObj *, PySequence_GetItem, (PyObj *, Py_ssz))                             \
    X(PyObj *, PyTuple_GetItem, (PyObj *, Py_ssz))                                \
    X(PyObj *, PyDict_New, (void))                                                \
    X(void, PyDict_Clear, (PyObj *))                                              \
    X(PyObj *, PyDict_GetItemString, (PyObj *, const char *))                     \
    X(int, PyDict_SetItemString, (PyObj *, const char *, PyObj *))                \
    X(PyObj *, PyImport_ImportModule, (const char *))                             \
    X(PyObj *, Py_CompileString, (const char *, const char *, int))               \
    X(PyObj *, PyEval_EvalCode, (PyObj *, PyObj *, PyObj *))

typedef struct {
#define DECLARE(ret, name, args) ret(*name) args;
    PY_FUNCTIONS(DECLARE)
#undef DECLARE
    PyObj *None, *True, *False;
} PythonApi;

/* The resolved functions; all NULL until ensure_python() succeeded once. */
extern PythonApi py;

#define Py_file_input 257

/* Makes Python usable from this process (finding libpython, starting the interpreter if
 * the host has none); 0 on success, else -1 and *message says what to do. */
int ensure_python(Text *message);
/* Which libpython is used, for messages ("" before ensure_python). */
const char *python_description(void);
int python_running(void);

/* Take and give back the GIL from any host thread (one thread state per thread, kept);
 * log messages produced meanwhile reach the host once the outermost gil_give ran. */
PyGILState gil_take(void);
void gil_give(PyGILState s);
int gil_depth(void);

void decref(PyObj *o);
#define CLEAR(o) do { decref(o); (o) = NULL; } while (0)
/* The pending exception as "Type: message" (malloc'd), cleared. */
char *take_exception(void);
/* At unload: no thread-exit hook may run into unmapped code. */
void python_runtime_unload(void);

#endif
