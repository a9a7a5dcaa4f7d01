/*
 * deasense native binary: finding and starting libpython, thread states, the GIL
 * (see python_runtime.h).
 *
 * - Python is never finalized: the FMUs of a system are several copies of this library
 *   sharing one interpreter, and any of them may be unloaded first.  Unloading touches
 *   no Python object (there are no global ones); only C memory is released.
 * - A host thread that Python does not know gets one thread state on its first call,
 *   kept for later calls (PyGILState_Ensure on an unknown thread otherwise creates and
 *   destroys one per call: the 5x slowdown measured with pythonfmu's binary).
 */
#define _GNU_SOURCE
#include "python_runtime.h"

#include <dlfcn.h>
#include <link.h>
#include <locale.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "glibc_compat.h"
#include "logging.h"

PythonApi py;

static pthread_mutex_t g_python_lock = PTHREAD_MUTEX_INITIALIZER;
static int g_python_ready = 0;
static char g_python_desc[1024];  /* which libpython, for messages */

const char *python_description(void) { return g_python_desc; }

int python_running(void) { return py.Py_IsInitialized && py.Py_IsInitialized(); }

void decref(PyObj *o) {
    if (o) py.Py_DecRef(o);
}

/* ------------------------------------------------------------------------------------
 * Finding libpython
 * ---------------------------------------------------------------------------------- */
static int resolve_symbols(void *handle, Text *why) {
#define RESOLVE(ret, name, args)                                                   \
    *(void **)(&py.name) = dlsym(handle, #name);                                   \
    if (!py.name) {                                                                \
        text_printf(why, "symbol %s not found", #name);                            \
        return -1;                                                                 \
    }
    PY_FUNCTIONS(RESOLVE)
#undef RESOLVE
    py.None = dlsym(handle, "_Py_NoneStruct");
    py.True = dlsym(handle, "_Py_TrueStruct");
    py.False = dlsym(handle, "_Py_FalseStruct");
    if (!py.None || !py.True || !py.False) {
        text_printf(why, "symbol _Py_NoneStruct/_Py_TrueStruct/_Py_FalseStruct not found");
        return -1;
    }
    return 0;
}

/* 1 if the version string is CPython >= 3.8 */
static int version_ok(const char *v) {
    int major = 0, minor = 0;
    if (!v || sscanf(v, "%d.%d", &major, &minor) != 2) return 0;
    return major > 3 || (major == 3 && minor >= 8);
}

static int dl_find_python(struct dl_phdr_info *info, size_t size, void *data) {
    (void)size;
    const char *name = info->dlpi_name;
    if (name && *name) {
        const char *base = strrchr(name, '/');
        base = base ? base + 1 : name;
        if (strncmp(base, "libpython3", 10) == 0) {
            snprintf((char *)data, 1024, "%s", name);
            return 1;
        }
    }
    return 0;
}

/* Try one candidate library; on success the symbols are resolved from it. */
static int try_library(const char *path, const char *origin, Text *tried) {
    void *h = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (!h) {
        const char *e = dlerror();
        text_printf(tried, "\n  %s (%s): %s", path, origin, e ? e : "cannot load");
        return -1;
    }
    Text why = {0};
    if (resolve_symbols(h, &why) != 0 || !version_ok(py.Py_GetVersion())) {
        text_printf(tried, "\n  %s (%s): %s", path, origin,
                    why.buf ? why.buf : "not CPython >= 3.8");
        free(why.buf);
        memset(&py, 0, sizeof py);  /* nothing may point into a library about to go */
        dlclose(h);
        return -1;
    }
    snprintf(g_python_desc, sizeof g_python_desc, "%s (%s)", path, origin);
    return 0;
}

/* The python3 on PATH tells where its shared library is (sysconfig LIBDIR + INSTSONAME).
 * This runs a short subprocess, once per process, only when the host has no libpython. */
static int try_python_on_path(Text *tried) {
    static const char cmd[] =
        "python3 -I -c \"import sys, sysconfig, os; "
        "v = sysconfig.get_config_var; "
        "print(os.path.join(v('LIBDIR') or '', v('INSTSONAME') or v('LDLIBRARY') or '')"
        " if sys.version_info >= (3, 8) else '')\" 2>/dev/null";
    FILE *p = popen(cmd, "r");
    if (!p) {
        text_printf(tried, "\n  python3 on PATH: cannot run it");
        return -1;
    }
    char line[1024] = "";
    if (!fgets(line, sizeof line, p)) line[0] = 0;
    int rc = pclose(p);
    line[strcspn(line, "\r\n")] = 0;
    if (rc != 0 || !line[0] || line[strlen(line) - 1] == '/') {
        text_printf(tried, "\n  python3 on PATH: %s",
                    rc != 0 ? "not found or failed" : "no shared libpython >= 3.8 reported");
        return -1;
    }
    if (access(line, R_OK) != 0) {
        text_printf(tried, "\n  %s (python3 on PATH, sysconfig): file not found", line);
        return -1;
    }
    return try_library(line, "python3 on PATH", tried);
}

/* 1. a Python already in the process: the executable itself or a global library.
 * 0 found, -1 none, -2 one too old (*message set). */
static int find_process_python(Text *message) {
    if (!dlsym(RTLD_DEFAULT, "Py_IsInitialized") || !dlsym(RTLD_DEFAULT, "PyGILState_Ensure"))
        return -1;
    Text why = {0};
    int ok = -1;
    if (resolve_symbols(RTLD_DEFAULT, &why) == 0) {
        if (version_ok(py.Py_GetVersion())) {
            snprintf(g_python_desc, sizeof g_python_desc, "the process's own Python");
            ok = 0;
        } else {
            text_printf(message, "the host process runs Python %.20s; this FMU needs "
                        "CPython >= 3.8", py.Py_GetVersion());
            ok = -2;
        }
    } else {
        memset(&py, 0, sizeof py);
    }
    free(why.buf);
    return ok;
}

/* 1b. a libpython loaded privately (RTLD_LOCAL) by someone: make its symbols global */
static int find_private_python(Text *tried) {
    char loaded[1024] = "";
    dl_iterate_phdr(dl_find_python, loaded);
    return loaded[0] ? try_library(loaded, "already loaded in the process", tried) : -1;
}

/* 2. the environment variable: -1 unset, -2 set but unusable (an explicit choice that
 * fails is not silently replaced; *message set). */
static int find_env_python(Text *tried, Text *message) {
    const char *env = getenv("DEASENSE_LIBPYTHON");
    if (!env || !*env) return -1;
    if (try_library(env, "DEASENSE_LIBPYTHON", tried) == 0) return 0;
    text_printf(message, "DEASENSE_LIBPYTHON=%s cannot be used:%s", env,
                tried->buf ? tried->buf : "");
    return -2;
}

/* 4. the usual names, newest first */
static int find_usual_python(Text *tried) {
    static const char *names[] = {
        "libpython3.13.so.1.0", "libpython3.12.so.1.0", "libpython3.11.so.1.0",
        "libpython3.10.so.1.0", "libpython3.9.so.1.0", "libpython3.8.so.1.0",
        "libpython3.13.so", "libpython3.12.so", "libpython3.11.so", "libpython3.10.so",
        "libpython3.9.so", "libpython3.8.so", NULL};
    for (int i = 0; names[i]; i++) {
        Text one = {0};
        int ok = try_library(names[i], "usual name", &one);
        free(one.buf);
        if (ok == 0) return 0;
    }
    text_printf(tried, "\n  libpython3.{13..8}.so[.1.0]: none found by the dynamic loader");
    return -1;
}

/* The libpython to use, in this order (0 found, else *message says why not). */
static int find_python(Text *message) {
    Text tried = {0};
    int ok = find_process_python(message);
    if (ok == -1) ok = find_private_python(&tried);
    if (ok == -1) ok = find_env_python(&tried, message);
    if (ok == -1) ok = try_python_on_path(&tried);
    if (ok == -1) ok = find_usual_python(&tried);
    if (ok == -1)
        text_printf(message,
                    "no shared library of CPython >= 3.8 found. This FMU runs its model in "
                    "Python and needs one: install it (Debian/Ubuntu: apt install "
                    "libpython3-dev, or libpython3.X for your python3; Fedora: python3-libs; "
                    "a pyenv/source build needs --enable-shared), or set "
                    "DEASENSE_LIBPYTHON=/path/to/libpython3.X.so.1.0. Tried:%s",
                    tried.buf ? tried.buf : "");
    free(tried.buf);
    return ok == 0 ? 0 : -1;
}

/* ------------------------------------------------------------------------------------
 * Thread states
 *
 * One Python thread state per host thread, created on its first call and kept until
 * the thread ends (a pthread key's destructor deletes it then).  Threads Python already
 * knows (a Python host's, or the one that initialized Python here) keep theirs.
 * ---------------------------------------------------------------------------------- */
static __thread int t_has_thread_state = 0;
static __thread int t_gil_depth = 0;
static pthread_key_t g_thread_key;
static int g_thread_key_ok = 0;
static pthread_once_t g_thread_key_once = PTHREAD_ONCE_INIT;

static void on_thread_exit(void *tstate) {
    /* glibc runs key destructors in key order and clears each key's value as it goes: if
     * Python's own key (PyGILState) was created before ours and is already cleared, the
     * thread state cannot be released through PyGILState, so it is left alone.  Our key
     * is created before Py_InitializeEx when this library starts Python (the C-host
     * case), so there it comes first. */
    if (!tstate || !py.Py_IsInitialized() || py.PyGILState_GetThisThreadState() != tstate)
        return;
    py.PyEval_RestoreThread(tstate);
    py.PyGILState_Release(1 /* PyGILState_UNLOCKED: the count reaches 0, it is deleted */);
}

static void make_thread_key(void) {
    g_thread_key_ok = pthread_key_create(&g_thread_key, on_thread_exit) == 0;
}

void python_runtime_unload(void) {
    /* threads still running keep their Python thread state; on_thread_exit must not be
     * called once this code is unmapped */
    if (g_thread_key_ok) pthread_key_delete(g_thread_key);
    g_thread_key_ok = 0;
}

/* Starts the interpreter in a C host (0 on success). */
static int start_interpreter(Text *message) {
    pthread_once(&g_thread_key_once, make_thread_key);  /* before Python's, see above */
    /* Python would set the host's LC_CTYPE to the user's locale: give it back. */
    char *host_ctype = dup_str(setlocale(LC_CTYPE, NULL));
    py.Py_InitializeEx(0);  /* 0: leave the host's signal handlers alone */
    if (host_ctype) {
        setlocale(LC_CTYPE, host_ctype);
        free(host_ctype);
    }
    if (!py.Py_IsInitialized()) {
        text_printf(message, "Python (%s) failed to initialize", g_python_desc);
        return -1;
    }
    /* This thread keeps its thread state; release the GIL for every thread. */
    py.PyEval_SaveThread();
    return 0;
}

int ensure_python(Text *message) {
    pthread_mutex_lock(&g_python_lock);
    int ok = 0;
    if (!g_python_ready) {
        ok = find_python(message);
        if (ok == 0 && !py.Py_IsInitialized()) ok = start_interpreter(message);
        if (ok == 0) g_python_ready = 1;
    }
    pthread_mutex_unlock(&g_python_lock);
    return ok;
}

/* ------------------------------------------------------------------------------------
 * The GIL
 * ---------------------------------------------------------------------------------- */
PyGILState gil_take(void) {
    if (!t_has_thread_state) {
        if (py.PyGILState_GetThisThreadState() == NULL) {
            py.PyGILState_Ensure();   /* creates it; released only at thread exit */
            void *tstate = py.PyEval_SaveThread();
            pthread_once(&g_thread_key_once, make_thread_key);
            if (g_thread_key_ok) pthread_setspecific(g_thread_key, tstate);
        }
        t_has_thread_state = 1;
    }
    PyGILState s = py.PyGILState_Ensure();
    t_gil_depth++;
    return s;
}

void gil_give(PyGILState s) {
    py.PyGILState_Release(s);
    if (--t_gil_depth == 0) log_flush_pending();
}

int gil_depth(void) { return t_gil_depth; }

char *take_exception(void) {
    PyObj *t = NULL, *v = NULL, *tb = NULL;
    py.PyErr_Fetch(&t, &v, &tb);
    if (!t) return dup_str("unknown error (no exception set)");
    py.PyErr_NormalizeException(&t, &v, &tb);
    Text out = {0};
    PyObj *name = py.PyObject_GetAttrString(t, "__name__");
    if (!name) py.PyErr_Clear();
    PyObj *names = name ? py.PyUnicode_AsUTF8String(name) : NULL;
    if (name && !names) py.PyErr_Clear();
    text_printf(&out, "%s", names ? py.PyBytes_AsString(names) : "exception");
    PyObj *s = v ? py.PyObject_Str(v) : NULL;
    PyObj *sb = s ? py.PyUnicode_AsUTF8String(s) : NULL;
    if (!sb) py.PyErr_Clear();
    if (sb && py.PyBytes_Size(sb) > 0) text_printf(&out, ": %s", py.PyBytes_AsString(sb));
    decref(sb);
    decref(s);
    decref(names);
    decref(name);
    decref(t);
    decref(v);
    decref(tb);
    return out.buf ? out.buf : dup_str("exception");
}
