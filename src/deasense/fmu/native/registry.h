/*
 * deasense native binary: the registries of live pointers (instances, states), under one
 * lock, so that a NULL, freed or foreign pointer a host passes is refused with an error
 * instead of being dereferenced.
 */
#ifndef DEASENSE_REGISTRY_H
#define DEASENSE_REGISTRY_H

#include <stddef.h>

typedef struct {
    void **items;
    size_t n, cap;
} Registry;
extern Registry g_instances, g_states;
int registry_add(Registry *r, void *p);
int registry_has(Registry *r, const void *p);
int registry_remove(Registry *r, const void *p);
/* Removes and returns one item for which match(item, arg) is true, or NULL. */
void *registry_take_if(Registry *r, int (*match)(const void *item, const void *arg),
                       const void *arg);

#endif
