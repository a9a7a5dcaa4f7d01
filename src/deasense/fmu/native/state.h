/*
 * deasense native binary: FMU states.  A state is what the slave's _get_fmu_state
 * returned plus the FMI state (phase, last successful time): a host may restore a
 * step-mode state into a fresh instance, as fmusim does.  States are registered, so a
 * foreign, freed or corrupt one is refused with an error, never dereferenced; the
 * serialized form carries the FMU's identity (GUID / instantiation token) and a checksum.
 */
#ifndef DEASENSE_STATE_H
#define DEASENSE_STATE_H

#include <stddef.h>

#include "instance.h"

Status state_get(Instance *I, const char *function, void **slot);
Status state_set(Instance *I, const char *function, void *state);
/* slot: the address of the host's state pointer (or the state itself, see state.c). */
Status state_release(Instance *I, const char *function, void **slot);
Status state_serialized_size(Instance *I, const char *function, void *state, size_t *size);
Status state_serialize(Instance *I, const char *function, void *state, unsigned char *buffer,
                       size_t size);
Status state_deserialize(Instance *I, const char *function, const unsigned char *buffer,
                         size_t size, void **slot);
/* States the host did not free go with their instance (GIL held). */
void free_owned_states(const Instance *I);

#endif
