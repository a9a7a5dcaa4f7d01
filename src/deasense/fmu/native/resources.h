/*
 * deasense native binary: where the FMU's resources are, and which Python module the
 * slave class is in.
 */
#ifndef DEASENSE_RESOURCES_H
#define DEASENSE_RESOURCES_H

#include <stddef.h>

/* FMI 2's fmuResourceLocation, an RFC 8089 file URI, as a local path (malloc'd), or NULL
 * with *why set.  Accepts file:///p, file:/p, file://localhost/p (scheme and host
 * case-insensitive), decoding every %XX, and, leniently, a bare absolute path, taken as
 * it is. */
char *uri_to_path(const char *uri, const char **why);
/* FMI 3's resourcePath, a native absolute path taken as it is (a '%' is a '%'); a file
 * URI given instead by a host that mixes up the versions is decoded as in FMI 2. */
char *native_path(const char *path, const char **why);
/* Reads resources/slavemodule.txt (pythonfmu's entry module name) into module; 0, or -1
 * with why (a sentence without the function's name) filled in. */
int read_entry_module(const char *resources, const char *location, const char *location_name,
                      char *module, size_t nmodule, char *why, size_t nwhy);

#endif
