/*
 * deasense native binary: reading and writing variables.  Value references, types and
 * causalities are checked against the variable table before Python is called, so a bad
 * call is an error that changes nothing.
 */
#ifndef DEASENSE_VALUES_H
#define DEASENSE_VALUES_H

#include <stdint.h>

#include "instance.h"

/* values: an array of the C type of `type` in the front end's version (fmi2Real, ...);
 * strings read stay valid until the next string read or the instance is freed. */
Status get_values(Instance *I, int type, const char *function, const uint32_t vr[],
                  size_t nvr, void *values);
Status set_values(Instance *I, int type, const char *function, const uint32_t vr[],
                  size_t nvr, const void *values);

#endif
