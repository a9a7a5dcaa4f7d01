/*
 * deasense native binary: messages to the host's logger (see logging.h).
 */
#include "logging.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct Pending {
    struct Pending *next;
    Logger log;
    char *instance, *category, *message;
    Status status;
} Pending;
static __thread Pending *t_pending, *t_pending_tail;

static void free_pending(Pending *p) {
    free(p->instance);
    free(p->category);
    free(p->message);
    free(p);
}

void log_flush_pending(void) {
    while (t_pending) {
        Pending *p = t_pending;
        t_pending = p->next;
        if (!t_pending) t_pending_tail = NULL;
        p->log.deliver(&p->log, p->instance, p->status, p->category, p->message);
        free_pending(p);
    }
}

static void queue_log(const Logger *lg, const char *instance, Status status,
                      const char *category, const char *message) {
    Pending *p = calloc(1, sizeof *p);
    if (!p) return;
    p->log = *lg;
    p->instance = dup_str(instance ? instance : "");
    p->category = dup_str(category ? category : "logAll");
    p->message = dup_str(message);
    p->status = status;
    if (!p->instance || !p->category || !p->message) {
        free_pending(p);
        return;
    }
    if (t_pending_tail) t_pending_tail->next = p;
    else t_pending = p;
    t_pending_tail = p;
}

void send_log(const Logger *lg, const char *instance, Status status, const char *category,
              const char *message) {
    if (!lg || !lg->callback || !lg->deliver) return;
    if (gil_depth() > 0) queue_log(lg, instance, status, category, message);
    else lg->deliver(lg, instance ? instance : "", status, category ? category : "logAll",
                     message);
}

void log_error_to(const Logger *lg, const char *instance, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(NULL, 0, fmt, ap);
    va_end(ap);
    char *buf = n >= 0 ? malloc((size_t)n + 1) : NULL;
    if (!buf) return;
    va_start(ap, fmt);
    vsnprintf(buf, (size_t)n + 1, fmt, ap);
    va_end(ap);
    send_log(lg, instance, ST_ERROR, "logStatusError", buf);
    free(buf);
}

const char *status_category(Status s) {
    switch (s) {
    case ST_WARNING: return "logStatusWarning";
    case ST_DISCARD: return "logStatusDiscard";
    case ST_ERROR: return "logStatusError";
    case ST_FATAL: return "logStatusFatal";
    default: return "logAll";
    }
}

static int category_enabled(Instance *I, const char *category) {
    if (I->ncategories == 0) return 1;
    for (size_t i = 0; i < I->ncategories; i++)
        if (strcmp(I->categories[i], "logAll") == 0 ||
            (category && strcmp(I->categories[i], category) == 0))
            return 1;
    return 0;
}

void log_message(Instance *I, Status status, const char *category, const char *message) {
    if (status == ST_OK || status == ST_PENDING) {
        if (!I->logging_on || !category_enabled(I, category)) return;
    } else if ((int)status > I->logged) {
        I->logged = status;
    }
    send_log(&I->log, I->name, status, category ? category : status_category(status), message);
}

void logf_(Instance *I, Status status, const char *fmt, ...) {
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(NULL, 0, fmt, ap);
    va_end(ap);
    if (n < 0) return;
    char *buf = malloc((size_t)n + 1);
    if (!buf) return;
    va_start(ap, fmt);
    vsnprintf(buf, (size_t)n + 1, fmt, ap);
    va_end(ap);
    log_message(I, status, NULL, buf);
    free(buf);
}

/* One LogMsg: its status (anything out of range is an error), category and text. */
static void forward_log_item(Instance *I, PyObj *item) {
    long status = ST_OK;
    PyObj *st = py.PyObject_GetAttrString(item, "status");
    if (st) {
        status = py.PyLong_AsLong(st);
        decref(st);
    }
    if (!st || py.PyErr_Occurred()) {
        py.PyErr_Clear();
        status = ST_OK;
    }
    if (status < ST_OK || status > ST_FATAL) status = ST_ERROR;
    PyObj *cat = py.PyObject_GetAttrString(item, "category");
    PyObj *catb = NULL;
    if (cat && cat != py.None) catb = py.PyUnicode_AsUTF8String(cat);
    if (!cat || (cat != py.None && !catb)) py.PyErr_Clear();
    PyObj *msg = py.PyObject_GetAttrString(item, "msg");
    PyObj *msgs = msg ? py.PyObject_Str(msg) : NULL;
    PyObj *msgb = msgs ? py.PyUnicode_AsUTF8String(msgs) : NULL;
    if (!msgb) py.PyErr_Clear();
    log_message(I, (Status)status, catb ? py.PyBytes_AsString(catb) : NULL,
                msgb ? py.PyBytes_AsString(msgb) : "(unreadable log message)");
    decref(msgb);
    decref(msgs);
    decref(msg);
    decref(catb);
    decref(cat);
}

void drain(Instance *I) {
    if (!I->log_queue) return;
    Py_ssz n = py.PyList_Size(I->log_queue);
    if (n <= 0) {
        if (n < 0) py.PyErr_Clear();
        return;
    }
    for (Py_ssz i = 0; i < n; i++) {
        PyObj *item = py.PyList_GetItem(I->log_queue, i);  /* borrowed */
        if (!item) {
            py.PyErr_Clear();
            continue;
        }
        forward_log_item(I, item);
    }
    if (py.PyList_SetSlice(I->log_queue, 0, n, NULL) != 0) py.PyErr_Clear();
}

Status python_result(Instance *I, PyObj *result, const char *function) {
    if (result) {
        drain(I);
        return ST_OK;
    }
    char *what = take_exception();
    drain(I);
    logf_(I, ST_ERROR, "%s: %s: %s", I->name, function, what);
    free(what);
    return ST_ERROR;
}

/* A logged warning reaches the logger with status warning but leaves the call OK: the
 * computation goes on, and hosts such as fmusim 0.0.39 end a run at the first warning
 * from doStep (a clamped amplifier command would stop a closed loop). */
Status outcome(Instance *I, Status status) {
    return I->logged >= ST_DISCARD && status < ST_ERROR ? ST_ERROR : status;
}
