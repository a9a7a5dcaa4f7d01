/*
 * deasense native binary: which instance and state pointers are live (see registry.h).
 */
#include "registry.h"

#include <pthread.h>
#include <stdlib.h>

#include "python_runtime.h"

static pthread_mutex_t g_registry_lock = PTHREAD_MUTEX_INITIALIZER;
Registry g_instances, g_states;

int registry_add(Registry *r, void *p) {
    pthread_mutex_lock(&g_registry_lock);
    if (r->n == r->cap) {
        size_t cap = r->cap ? r->cap * 2 : 16;
        void **items = realloc(r->items, cap * sizeof *items);
        if (!items) {
            pthread_mutex_unlock(&g_registry_lock);
            return -1;
        }
        r->items = items;
        r->cap = cap;
    }
    r->items[r->n++] = p;
    pthread_mutex_unlock(&g_registry_lock);
    return 0;
}

int registry_has(Registry *r, const void *p) {
    int found = 0;
    pthread_mutex_lock(&g_registry_lock);
    for (size_t i = r->n; i-- > 0;)
        if (r->items[i] == p) {
            found = 1;
            break;
        }
    pthread_mutex_unlock(&g_registry_lock);
    return found;
}

int registry_remove(Registry *r, const void *p) {
    int found = 0;
    pthread_mutex_lock(&g_registry_lock);
    for (size_t i = 0; i < r->n; i++)
        if (r->items[i] == p) {
            r->items[i] = r->items[--r->n];
            found = 1;
            break;
        }
    pthread_mutex_unlock(&g_registry_lock);
    return found;
}

void *registry_take_if(Registry *r, int (*match)(const void *item, const void *arg),
                       const void *arg) {
    void *found = NULL;
    pthread_mutex_lock(&g_registry_lock);
    for (size_t i = 0; i < r->n; i++)
        if (match(r->items[i], arg)) {
            found = r->items[i];
            r->items[i] = r->items[--r->n];
            break;
        }
    pthread_mutex_unlock(&g_registry_lock);
    return found;
}

/* Unload: C memory only.  Instances the host never freed keep their Python objects
 * (Python may already be finalized when this runs at process exit). */
__attribute__((destructor)) static void on_unload(void) {
    python_runtime_unload();
    pthread_mutex_lock(&g_registry_lock);
    free(g_instances.items);
    free(g_states.items);
    g_instances = (Registry){0};
    g_states = (Registry){0};
    pthread_mutex_unlock(&g_registry_lock);
}

