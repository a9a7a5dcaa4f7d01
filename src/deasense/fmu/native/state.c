/*
 * deasense native binary: FMU states and their serialization (see state.h).
 */
#include "state.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "logging.h"
#include "registry.h"

typedef struct {
    uint64_t magic;
    char *guid;
    const void *owner;  /* the instance that made it: freeing that frees it */
    int phase;
    double last_time;
    PyObj *value;       /* what _get_fmu_state returned */
    PyObj *bytes;       /* serialized form, cached for the size query and serialization */
} State;

#define STATE_MAGIC 0x3253464d49414544ull /* "DEAIMFS2" */

/* Serialized form: header + the slave's own bytes (pythonfmu: JSON), little-endian:
 *   8 bytes "DEASTAT2", u32 format 1, u32 GUID length, GUID, u32 FMI state (1
 *   initialization, 2 step mode, 0 instantiated), u32 0, f64 last successful time,
 *   u64 payload length, u64 FNV-1a 64 of the payload, payload.
 * The same header for both FMI versions (the GUID / token tells their FMUs apart). */
#define SER_FIXED 48
static const char SER_MAGIC[8] = {'D', 'E', 'A', 'S', 'T', 'A', 'T', '2'};

static State *live_state(Instance *I, const char *function, void *s) {
    if (!s || !registry_has(&g_states, s)) {
        logf_(I, ST_ERROR, "%s: %s: %s", I->name, function,
              s ? "unknown FMU state (not made by this FMU, or already freed)"
                : "the FMU state is NULL");
        return NULL;
    }
    State *st = s;
    if (st->magic != STATE_MAGIC || strcmp(st->guid, I->guid) != 0) {
        logf_(I, ST_ERROR, "%s: %s: the FMU state belongs to another FMU (GUID %s)", I->name,
              function, st->guid);
        return NULL;
    }
    return st;
}

static void state_free(State *st) {
    decref(st->value);
    decref(st->bytes);
    free(st->guid);
    st->magic = 0;
    free(st);
}

static int owned_by(const void *item, const void *instance) {
    return ((const State *)item)->owner == instance;
}

void free_owned_states(const Instance *I) {
    State *found;
    while ((found = registry_take_if(&g_states, owned_by, I)) != NULL) state_free(found);
}

static State *state_new(Instance *I, PyObj *value) {
    State *st = calloc(1, sizeof *st);
    if (!st) return NULL;
    st->magic = STATE_MAGIC;
    st->owner = I;
    st->guid = dup_str(I->guid);
    st->value = value;
    if (!st->guid || registry_add(&g_states, st) != 0) {
        st->value = NULL;
        free(st->guid);
        free(st);
        return NULL;
    }
    return st;
}

/* value (a new reference) into the state *slot points at, or a new one; with the FMI
 * state given.  ST_OK, or logged (value released). */
static Status store_state(Instance *I, const char *function, void **slot, PyObj *value,
                          int phase, double last_time) {
    State *st = *slot;
    if (st) {
        decref(st->value);
        CLEAR(st->bytes);
        st->value = value;
    } else {
        st = state_new(I, value);
        if (!st) {
            decref(value);
            logf_(I, ST_ERROR, "%s: %s: out of memory", I->name, function);
            return ST_ERROR;
        }
        *slot = st;
    }
    st->phase = phase;
    st->last_time = last_time;
    return ST_OK;
}

Status state_get(Instance *I, const char *function, void **slot) {
    if (!slot) {
        logf_(I, ST_ERROR, "%s: %s: FMUstate is NULL", I->name, function);
        return ST_ERROR;
    }
    if (*slot && !live_state(I, function, *slot)) return ST_ERROR;
    if (!I->m_get_state) {
        logf_(I, ST_ERROR, "%s: %s: the model cannot save its state", I->name, function);
        return ST_ERROR;
    }
    PyGILState g = gil_take();
    PyObj *value = NULL;
    Status s = call_plain(I, I->m_get_state, function, NULL, NULL, NULL, &value);
    if (s == ST_OK)
        s = store_state(I, function, slot, value,
                        I->phase == S_TERMINATED ? S_STEP : (int)I->phase, I->last_time);
    gil_give(g);
    return outcome(I, s);
}

Status state_set(Instance *I, const char *function, void *state) {
    State *st = live_state(I, function, state);
    if (!st) return ST_ERROR;
    if (!I->m_set_state) {
        logf_(I, ST_ERROR, "%s: %s: the model cannot restore a state", I->name, function);
        return ST_ERROR;
    }
    PyGILState g = gil_take();
    PyObj *r = NULL;
    Status s = call_plain(I, I->m_set_state, function, st->value, NULL, NULL, &r);
    if (s == ST_OK && r == py.False) {
        if (I->logged < ST_ERROR)
            logf_(I, ST_ERROR, "%s: %s: the model refused the state", I->name, function);
        s = ST_ERROR;
    }
    decref(r);
    gil_give(g);
    if (s == ST_OK) {
        I->phase = (Phase)st->phase;
        I->last_time = st->last_time;
    }
    return outcome(I, s);
}

Status state_release(Instance *I, const char *function, void **slot) {
    if (slot && registry_has(&g_states, slot)) {
        /* The host passed the state itself, not its address (fmusim 0.0.39 does: an
         * fmi2FMUstate converts to fmi2FMUstate* silently in C).  The registry makes that
         * unambiguous, so free it rather than leak it. */
        State *st = (State *)slot;
        registry_remove(&g_states, st);
        PyGILState g = gil_take();
        state_free(st);
        gil_give(g);
        return ST_OK;
    }
    if (!slot || !*slot) return ST_OK;
    if (!registry_has(&g_states, *slot)) {
        live_state(I, function, *slot);  /* logs why */
        return ST_ERROR;
    }
    registry_remove(&g_states, *slot);
    PyGILState g = gil_take();
    state_free(*slot);
    gil_give(g);
    *slot = NULL;
    return ST_OK;
}

static uint64_t fnv1a(const unsigned char *p, size_t n) {
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < n; i++) {
        h ^= p[i];
        h *= 1099511628211ull;
    }
    return h;
}

/* The header and payload in one malloc'd buffer of *total bytes. */
static char *pack(const Instance *I, const State *st, const char *data, size_t n,
                  size_t *total) {
    uint32_t version = 1, glen = (uint32_t)strlen(I->guid), phase = (uint32_t)st->phase, zero = 0;
    uint64_t plen = (uint64_t)n, sum = fnv1a((const unsigned char *)data, n);
    *total = SER_FIXED + glen + n;
    char *buf = malloc(*total);
    if (!buf) return NULL;
    char *p = buf;
    memcpy(p, SER_MAGIC, 8); p += 8;
    memcpy(p, &version, 4); p += 4;
    memcpy(p, &glen, 4); p += 4;
    memcpy(p, I->guid, glen); p += glen;
    memcpy(p, &phase, 4); p += 4;
    memcpy(p, &zero, 4); p += 4;
    memcpy(p, &st->last_time, 8); p += 8;
    memcpy(p, &plen, 8); p += 8;
    memcpy(p, &sum, 8); p += 8;
    memcpy(p, data, n);
    return buf;
}

static Status ensure_bytes(Instance *I, State *st, const char *function) {
    if (st->bytes) return ST_OK;
    if (!I->m_to_bytes) {
        logf_(I, ST_ERROR, "%s: %s: the model cannot serialize its state", I->name, function);
        return ST_ERROR;
    }
    PyObj *payload = NULL;
    Status s = call_plain(I, I->m_to_bytes, function, st->value, NULL, NULL, &payload);
    if (s != ST_OK) return s;
    char *data = py.PyBytes_AsString(payload);
    Py_ssz n = data ? py.PyBytes_Size(payload) : -1;
    if (!data || n < 0) {
        py.PyErr_Clear();
        decref(payload);
        logf_(I, ST_ERROR, "%s: %s: _fmu_state_to_bytes did not return bytes", I->name, function);
        return ST_ERROR;
    }
    size_t total = 0;
    char *buf = pack(I, st, data, (size_t)n, &total);
    decref(payload);
    if (!buf) {
        logf_(I, ST_ERROR, "%s: %s: out of memory", I->name, function);
        return ST_ERROR;
    }
    st->bytes = py.PyBytes_FromStringAndSize(buf, (Py_ssz)total);
    free(buf);
    if (!st->bytes) return python_result(I, NULL, function);
    return ST_OK;
}

Status state_serialized_size(Instance *I, const char *function, void *state, size_t *size) {
    State *st = live_state(I, function, state);
    if (!st) return ST_ERROR;
    if (!size) {
        logf_(I, ST_ERROR, "%s: %s: size is NULL", I->name, function);
        return ST_ERROR;
    }
    PyGILState g = gil_take();
    Status s = ensure_bytes(I, st, function);
    if (s == ST_OK) *size = (size_t)py.PyBytes_Size(st->bytes);
    gil_give(g);
    return outcome(I, s);
}

Status state_serialize(Instance *I, const char *function, void *state, unsigned char *buffer,
                       size_t size) {
    State *st = live_state(I, function, state);
    if (!st) return ST_ERROR;
    if (!buffer && size) {
        logf_(I, ST_ERROR, "%s: %s: buffer is NULL", I->name, function);
        return ST_ERROR;
    }
    PyGILState g = gil_take();
    Status s = ensure_bytes(I, st, function);
    if (s == ST_OK) {
        size_t n = (size_t)py.PyBytes_Size(st->bytes);
        if (size < n) {
            logf_(I, ST_ERROR, "%s: %s: buffer of %zu bytes, %zu needed (the serialized size)",
                  I->name, function, size, n);
            s = ST_ERROR;
        } else {
            memcpy(buffer, py.PyBytes_AsString(st->bytes), n);
        }
    }
    gil_give(g);
    return outcome(I, s);
}

typedef struct {
    uint32_t glen, phase;
    uint64_t plen;
    double last_time;
} Header;

/* Why the bytes are not a serialized state of this FMU, or NULL (*h filled in). */
static const char *check_header(const Instance *I, const unsigned char *p, size_t size,
                                Header *h) {
    uint32_t version = 0;
    uint64_t sum = 0;
    if (!p || size < SER_FIXED) return "too short to be a serialized FMU state";
    if (memcmp(p, SER_MAGIC, 8) != 0) return "not a serialized state of this FMU's binary";
    memcpy(&version, p + 8, 4);
    memcpy(&h->glen, p + 12, 4);
    if (version != 1) return "unsupported serialization format";
    if ((size_t)h->glen > size - SER_FIXED) return "corrupt serialized state (header)";
    if (h->glen != strlen(I->guid) || memcmp(p + 16, I->guid, h->glen) != 0)
        return "the serialized state belongs to another FMU (GUID differs)";
    memcpy(&h->phase, p + 16 + h->glen, 4);
    memcpy(&h->last_time, p + 24 + h->glen, 8);
    memcpy(&h->plen, p + 32 + h->glen, 8);
    memcpy(&sum, p + 40 + h->glen, 8);
    if (h->plen != size - SER_FIXED - h->glen) return "corrupt serialized state (length)";
    if (fnv1a(p + SER_FIXED + h->glen, (size_t)h->plen) != sum)
        return "corrupt serialized state (checksum)";
    if (h->phase > S_STEP || !isfinite(h->last_time)) return "corrupt serialized state (FMI state)";
    return NULL;
}

Status state_deserialize(Instance *I, const char *function, const unsigned char *buffer,
                         size_t size, void **slot) {
    Header h = {0};
    const char *bad = !slot ? "FMUstate is NULL" : check_header(I, buffer, size, &h);
    if (bad) {
        logf_(I, ST_ERROR, "%s: %s: %s", I->name, function, bad);
        return ST_ERROR;
    }
    if (*slot && !live_state(I, function, *slot)) return ST_ERROR;
    if (!I->m_from_bytes) {
        logf_(I, ST_ERROR, "%s: %s: the model cannot read states", I->name, function);
        return ST_ERROR;
    }
    PyGILState g = gil_take();
    PyObj *payload = py.PyBytes_FromStringAndSize((const char *)buffer + SER_FIXED + h.glen,
                                                  (Py_ssz)h.plen);
    PyObj *value = NULL;
    Status s = payload ? call_plain(I, I->m_from_bytes, function, payload, NULL, NULL, &value)
                       : python_result(I, NULL, function);
    decref(payload);
    if (s == ST_OK) s = store_state(I, function, slot, value, (int)h.phase, h.last_time);
    gil_give(g);
    return outcome(I, s);
}
